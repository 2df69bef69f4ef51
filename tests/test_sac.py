"""SAC: the squashed Gaussian against NumPy and its sampling distribution, the soft target by hand,
the temperature's step direction, and the greedy/exported mean head."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms import sac
from algorithms.networks import MLP
from sles_jax.engine.config import Config, hparams
from test_ddpg import np_critic, np_dense, setup

MASK = jnp.arange(5) < 3


def sac_setup(**kw):
    hp = hparams(Config(algorithm="sac", gamma=0.9, tau=0.2, actor_lr=1e-2, critic_lr=1e-2, alpha_lr=1e-2,
                        init_alpha=0.5, batch_size=3, **kw))
    learner = sac.make((4, 3), 2)
    state = learner.init(jax.random.PRNGKey(5), jnp.zeros(3), hp)
    return hp, learner, state, setup()[3]


def np_actor_out(params, s):
    p = params["params"]
    h = np.maximum(np_dense(p["Dense_0"], s), 0)
    h = np.maximum(np_dense(p["Dense_1"], h), 0)
    return np_dense(p["Dense_2"], h)


def np_squashed(out, eps):
    """a = tanh(mean + std eps) and log pi(a) by the change of variables, written the plain way."""
    mean, log_std = np.split(out, 2, axis=-1)
    std = np.exp(np.clip(log_std, -20, 2))
    u = mean + std * eps
    log_normal = -0.5 * ((u - mean) / std) ** 2 - np.log(std * np.sqrt(2 * np.pi))
    return np.tanh(u), np.sum(log_normal - np.log(1 - np.tanh(u) ** 2), axis=-1)


def test_squashed_gaussian_log_prob_and_samples():
    out = jnp.array([[0.3, -1.2, -0.5, 0.1], [2.0, 0.0, -3.0, 1.5]])
    key = jax.random.PRNGKey(3)
    a, logp = sac.squashed_gaussian(out, key)
    want_a, want_logp = np_squashed(np.asarray(out, np.float64), np.asarray(jax.random.normal(key, (2, 2)), np.float64))
    np.testing.assert_allclose(a, want_a, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(logp, want_logp, rtol=1e-4, atol=1e-4)
    # the sampler: atanh of the samples is N(mean, std^2) per dimension
    draws = jax.vmap(lambda k: sac.squashed_gaussian(out[0], k)[0])(jax.random.split(key, 20000))
    u = np.arctanh(np.clip(np.asarray(draws, np.float64), -1 + 1e-7, 1 - 1e-7))
    np.testing.assert_allclose(u.mean(0), [0.3, -1.2], atol=0.03)
    np.testing.assert_allclose(u.std(0), np.exp([-0.5, 0.1]), rtol=0.03)


@pytest.mark.slow
def test_soft_target_by_hand():
    """y = r + gamma (1 - done) (min_i Qi'(s', a') - alpha log pi(a'|s')), a' ~ pi(s') from the update's key."""
    hp, learner, state, batch = sac_setup()
    key = jax.random.PRNGKey(11)
    _, td, _ = jax.jit(learner.update)(state, batch, jnp.ones(5), MASK, None, hp, key)
    f64 = lambda x: np.asarray(x, np.float64)
    s, a, r, s2 = (f64(x) for x in (batch.obs, batch.action, batch.reward, batch.next_obs))
    k_next = jax.random.split(key)[0]
    a2, logp2 = np_squashed(np_actor_out(state.params["actor"], s2), f64(jax.random.normal(k_next, (5, 2))))
    twin = lambda i: jax.tree.map(lambda x: x[i], state.target["critic"])
    soft = np.minimum(np_critic(twin(0), s2, a2, 0), np_critic(twin(1), s2, a2, 0)) - 0.5 * logp2
    y = r + 0.9 * np.where(np.asarray(batch.terminal), 0.0, soft)
    q1 = np_critic(jax.tree.map(lambda x: x[0], state.params["critic"]), s, a, 0)
    np.testing.assert_allclose(f64(td), y - q1, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("entropy_scale", [-50.0, 50.0])
def test_temperature_steps_towards_the_target_entropy(entropy_scale):
    """Entropy below the target (a very high target, scale -50: H = +100) raises alpha; far above it lowers it;
    Adam's first step moves log alpha by about alpha_lr.  With autotune off alpha stays."""
    hp, learner, state, batch = sac_setup(entropy_scale=entropy_scale)
    new, _, _ = jax.jit(learner.update)(state, batch, jnp.ones(5), MASK, None, hp, jax.random.PRNGKey(2))
    step = float(new.log_alpha - state.log_alpha)
    assert step == pytest.approx(1e-2 if entropy_scale < 0 else -1e-2, rel=1e-3)
    hp_fixed = sac_setup(entropy_scale=entropy_scale, autotune=False)[0]
    fixed, _, _ = jax.jit(learner.update)(state, batch, jnp.ones(5), MASK, None, hp_fixed, jax.random.PRNGKey(2))
    assert float(fixed.log_alpha) == float(state.log_alpha) == pytest.approx(np.log(0.5))


def test_greedy_is_tanh_of_the_mean_and_the_export_head_gives_it():
    _, learner, state, batch = sac_setup()
    greedy = learner.greedy(state.params, batch.obs, None)
    mean = np.split(np_actor_out(state.params["actor"], np.asarray(batch.obs, np.float64)), 2, axis=-1)[0]
    np.testing.assert_allclose(greedy, np.tanh(mean), rtol=1e-5, atol=1e-6)
    head = sac.acting_network(state.params)
    np.testing.assert_allclose(MLP(hidden=(4, 3), out=2, tanh_output=True).apply(head, batch.obs), greedy,
                               rtol=1e-6, atol=1e-7)
    sampled = learner.act(state.params, batch.obs, None, jax.random.PRNGKey(0))
    assert sampled.shape == greedy.shape and not np.allclose(sampled, greedy)  # behaviour samples the policy


@pytest.mark.full
@pytest.mark.slow
def test_sac_everywhere_ddpg_goes(tmp_path):
    """A SAC grid (autotune and entropy_scale as data: one graph), its saved policies and the export."""
    from sles_jax import Grid, load_policy, run_sweep
    from sles_jax.robot.export import exported, numpy_act

    res = run_sweep(Grid(name="sac", description="", base={
        "env": "pendulum", "algorithm": "sac", "max_torque": 2.0, "episodes": 2, "steps_per_episode": 30,
        "warmup_steps": 8, "batch_size": 16, "hidden": (8, 8)},
        axes={"autotune": [True, False], "exploration": ["none", "egc"]}, seeds=1), out=tmp_path / "sac",
        progress=False)
    assert res.compile_count == 1 and len(res.summary) == 4
    obs = np.random.default_rng(0).uniform(-1, 1, (32, 3)).astype(np.float32)
    for i in range(4):
        policy = load_policy(res.run_dir, i)
        np.testing.assert_allclose(numpy_act(exported(res.run_dir, i), obs), policy(obs), rtol=1e-4, atol=1e-4)


@pytest.mark.full
@pytest.mark.slow
def test_sac_learns_the_pendulum_with_its_own_defaults(tmp_path):
    """SAC's paper defaults (hidden 64/64 for CI).  Measured on the 2-core AMD EPYC: learning -207/-265/-105,
    frozen -692/-605/-650 (100-step test episodes); with tau 0.001 -692/-687/-528, with learning rates 3e-5
    -820/-853/-733."""
    from learning_check import learned_vs_frozen

    learned, frozen = learned_vs_frozen(tmp_path, "sac")
    assert learned.mean() >= -400 and learned.min() > frozen.max(), (learned, frozen)
