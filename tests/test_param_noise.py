"""Parameter-space noise (``algorithms/param_noise.py``, Plappert et al. 2017): the perturbation's
distribution, the adaptive scale against its definition, the distance against NumPy, and the loop's use."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms import param_noise
from sles_jax.engine.config import Config, hparams


def hp(**kw):
    return jax.tree.map(jnp.asarray, hparams(Config(algorithm="ddpg", env="pendulum", exploration="param", **kw)))


def test_the_perturbation_is_sigma_times_a_standard_normal_fresh_each_episode():
    params = {"a": jnp.ones((100, 50)), "b": {"c": jnp.zeros((5000,))}}
    state = param_noise.State(jax.random.PRNGKey(0), jnp.float32(0.3))
    noisy = param_noise.perturbed(params, state)
    eps = np.concatenate([(np.asarray(noisy["a"]) - 1.0).ravel(), np.asarray(noisy["b"]["c"])]) / 0.3
    # 10 000 draws: the mean within 5 standard errors of 0, the std within 5 of its own standard error of 1
    assert abs(eps.mean()) < 5 / 100 and abs(eps.std() - 1.0) < 5 * np.sqrt(0.5) / 100
    again = param_noise.perturbed(params, state)
    np.testing.assert_array_equal(again["a"], noisy["a"])  # the same episode, the same direction
    fresh = param_noise.perturbed(params, param_noise.next_episode(state))
    other = (np.asarray(fresh["a"]) - 1.0).ravel() / 0.3
    assert abs(np.corrcoef(other, eps[:5000])[0, 1]) < 5 / np.sqrt(5000)  # a new direction, uncorrelated


def test_the_scale_adapts_by_alpha_towards_the_target_distance():
    state = param_noise.State(jax.random.PRNGKey(0), jnp.float32(0.1))
    h = hp(param_alpha=1.01)
    assert float(param_noise.adapt(state, 0.1, 0.2, h).sigma) == pytest.approx(0.1 * 1.01)  # too close: more noise
    assert float(param_noise.adapt(state, 0.3, 0.2, h).sigma) == pytest.approx(0.1 / 1.01)  # too far: less
    assert float(param_noise.adapt(state, 0.2, 0.2, h).sigma) == pytest.approx(0.1 / 1.01)
    # targets: continuous param_delta; discrete, epsilon-greedy's share of non-greedy actions eps (1 - 1/|A|)
    assert float(param_noise.target(h, 0.5, 4, discrete=False)) == pytest.approx(0.2)
    assert float(param_noise.target(h, 0.5, 4, discrete=True)) == pytest.approx(0.375)


def test_the_distance_equals_numpy():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 3)).astype(np.float32)
    w, v = rng.normal(size=(3, 2)).astype(np.float32), rng.normal(size=(3, 2)).astype(np.float32)
    greedy_c = lambda p, o, m: jnp.tanh(o @ p)  # noqa: E731
    d = param_noise.distance(greedy_c, w, v, obs, None, discrete=False)
    np.testing.assert_allclose(d, np.sqrt(np.mean((np.tanh(obs @ w) - np.tanh(obs @ v)) ** 2)), rtol=1e-5)
    greedy_d = lambda p, o, m: jnp.argmax(o @ p, axis=-1)  # noqa: E731
    d = param_noise.distance(greedy_d, w, v, obs, None, discrete=True)
    np.testing.assert_allclose(d, np.mean(np.argmax(obs @ w, 1) != np.argmax(obs @ v, 1)))


@pytest.mark.slow
@pytest.mark.parametrize("algorithm, env", [pytest.param("ddpg", "pendulum", marks=pytest.mark.full), ("dqn", "bitflip")])
def test_the_loop_acts_with_perturbed_parameters_and_adapts_once_per_episode(algorithm, env):
    from sles_jax.engine import acting, agent_state, train
    from sles_jax.engine.config import group_configs, stack_hparams

    kw = {"n": 4} if env == "bitflip" else {}
    base = dict(algorithm=algorithm, env=env, hidden=(8, 8), episodes=3, steps_per_episode=20, batch_size=8,
                warmup_steps=8, param_alpha=1.5, **kw)
    (static, _, configs), = group_configs([Config(exploration="param", **base), Config(**base)])
    assert static.param_noise
    loop = train.loop_of(static)
    run = train.make_train(static)
    hps = jax.tree.map(jnp.asarray, stack_hparams(configs))
    carry = run.init(hps, jax.vmap(jax.random.PRNGKey)(hps.seed))
    for episodes in (1, 2, 3):
        carry, metrics = run.chunk(carry, hps)
        assert np.isfinite(np.asarray(metrics["loss"])).all()
        # sigma = sigma0 alpha^j after k episodes, j in -k..k of k's parity: one adaptation an episode
        j = np.log(np.asarray(carry.agents.param_noise.sigma) / 0.1) / np.log(1.5)
        np.testing.assert_allclose(j, np.round(j), atol=1e-4)
        j = np.round(j)
        assert (np.abs(j) <= episodes).all() and ((j - episodes) % 2 == 0).all()
    agents = carry.agents
    for i, uses in ((0, True), (1, False)):  # only the agent exploring in parameter space acts perturbed
        agent = jax.tree.map(lambda x: x[i], agents)
        h = jax.tree.map(lambda x: x[i], hps)
        params = acting.acting_params(loop, agent.learner.params, agent_state.actor_of(agent), h)
        same = all(bool(jnp.array_equal(a, b)) for a, b in zip(jax.tree.leaves(params),
                                                                jax.tree.leaves(agent.learner.params)))
        assert same != uses
