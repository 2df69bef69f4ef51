"""epsilon-greedy (eq. 2.20) with linear annealing 1.0 -> 0.1 over episodes x steps (thesis 3.3)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms import exploration
from sles_jax.engine.config import Config, hparams


def hp(**kw):
    return hparams(Config(**{"explore_steps": 1000, **kw}))


@pytest.mark.parametrize("t, eps", [(0, 1.0), (250, 0.775), (500, 0.55), (1000, 0.1), (5000, 0.1)])
def test_linear_schedule(t, eps):
    assert float(exploration.epsilon(hp(), t)) == pytest.approx(eps, abs=1e-6)


def test_auto_horizon_is_episodes_times_steps():
    from sles_jax.engine.config import resolve_group

    _, [cfg] = resolve_group([Config(episodes=7, steps_per_episode=30)])
    assert cfg.explore_steps == 210


def act_many(eps, mask, greedy=2, count=20000):
    p = hp(eps_start=eps, eps_end=eps)
    keys = jax.random.split(jax.random.PRNGKey(0), count)
    act = jax.vmap(lambda k: exploration.EPSILON_GREEDY.act((), k, jnp.int32(greedy), mask, p, 0)[0])
    return np.asarray(act(keys))


def test_full_exploration_is_uniform_over_valid_actions_only():
    mask = jnp.arange(8) < 5
    a = act_many(1.0, mask)
    assert a.max() <= 4
    counts = np.bincount(a, minlength=5)
    chi2 = ((counts - 4000) ** 2 / 4000).sum()
    assert chi2 < 18.5  # 4 degrees of freedom, p = 0.001


def test_no_exploration_is_greedy():
    np.testing.assert_array_equal(act_many(0.0, jnp.ones(6, bool)), 2)


def test_random_fraction_matches_epsilon():
    # a random action equals the greedy one with probability 1/5, so P(not greedy) = 0.3 * 4/5
    a = act_many(0.3, jnp.arange(8) < 5)
    assert np.mean(a != 2) == pytest.approx(0.24, abs=0.015)


def continuous_hp(method, **kw):
    return hparams(Config(algorithm="ddpg", exploration=method, explore_steps=1000, **kw))


def test_ou_stationary_variance_and_mean_reversion():
    """Discrete OU x' = x + theta (mu - x) + sigma N: Var -> sigma^2 / (2 theta - theta^2), E[x_t] = mu + (x0 - mu)(1 - theta)^t."""
    theta, sigma, mu = 0.15, 0.2, 0.5
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)

    def chain(key):
        def step(x, k):
            x = exploration.ou_step(x, k, theta, mu, sigma)
            return x, x
        return jax.lax.scan(step, jnp.float32(1.5), jax.random.split(key, 400))[1]

    xs = np.asarray(jax.jit(jax.vmap(chain))(keys))  # 4000 chains x 400 steps, x0 = 1.5
    for t in (1, 5, 20):
        assert xs[:, t - 1].mean() == pytest.approx(mu + (1.5 - mu) * (1 - theta) ** t, abs=0.02)
    assert xs[:, -1].var() == pytest.approx(sigma**2 / (2 * theta - theta**2), rel=0.06)
    assert xs[:, -1].mean() == pytest.approx(mu, abs=0.03)


def run_noise(method, steps=1000, chains=2000, **kw):
    """Actions of a continuous exploration method on a zero greedy action, [chains, steps]."""
    p = continuous_hp(method, **kw)

    def chain(key):
        def step(x, t):
            a, x = exploration.CONTINUOUS_NOISE.act(x, jax.random.fold_in(key, t), jnp.zeros(1), None, p, t)
            return x, a[0]
        return jax.lax.scan(step, exploration.CONTINUOUS_NOISE.init(1), jnp.arange(steps))[1]

    return np.asarray(jax.jit(jax.vmap(chain))(jax.random.split(jax.random.PRNGKey(1), chains)))


def test_oua_is_ou_scaled_by_linear_decay():
    ou = run_noise("ou", ou_theta=0.3, ou_sigma=0.1)
    oua = run_noise("oua", ou_theta=0.3, ou_sigma=0.1)  # same keys, so same underlying OU path
    t = np.arange(1000)
    np.testing.assert_allclose(oua, ou * (1 - t / 1000), atol=1e-5)  # sigma small: no clipping
    assert np.abs(oua[:, -1]).max() < 1e-2 and oua[:, 500].std() == pytest.approx(0.5 * ou[:, 500].std(), rel=0.05)


def test_ou_output_is_clipped_to_action_range():
    a = run_noise("ou", ou_theta=0.15, ou_sigma=0.5)
    assert a.min() == -1.0 and a.max() == 1.0


def test_egc_replaces_every_dimension_uniformly_with_probability_epsilon():
    p = continuous_hp("egc", eps_start=0.4, eps_end=0.4)
    greedy = jnp.full(3, 0.25)
    keys = jax.random.split(jax.random.PRNGKey(2), 20000)
    act = jax.vmap(lambda k: exploration.CONTINUOUS_NOISE.act(jnp.zeros(3), k, greedy, None, p, 0)[0])
    a = np.asarray(act(keys))
    replaced = (a != 0.25).any(1)
    assert replaced.mean() == pytest.approx(0.4, abs=0.015)
    assert (a[replaced] != 0.25).all()  # all dimensions at once, never some
    r = a[replaced].ravel()
    assert r.min() >= -1 and r.max() <= 1 and r.mean() == pytest.approx(0, abs=0.02)
    assert r.var() == pytest.approx(1 / 3, rel=0.05)


def test_exploration_method_is_data_in_one_vmapped_call():
    rows = [continuous_hp(m, ou_sigma=0.3, eps_start=1.0, eps_end=1.0) for m in ("egc", "ou", "oua")]
    hp_ = jax.tree.map(lambda *x: jnp.stack(x), *rows)
    act = jax.vmap(lambda h, k: exploration.CONTINUOUS_NOISE.act(jnp.zeros(1), k, jnp.zeros(1), None, h, 1000)[0])
    a = np.asarray(act(hp_, jax.random.split(jax.random.PRNGKey(3), 3)))[:, 0]
    assert a[0] != 0 and a[1] != 0  # EGC at eps = 1 replaces; OU adds noise
    assert a[2] == 0  # OUA is fully annealed at t = explore_steps
    np.testing.assert_array_equal(exploration.CONTINUOUS_NOISE.reset(jnp.ones(2)), 0)
