"""PPO and A2C (issue 27): GAE and the clipped objective against independent references, the rollout stage,
and a CI-size learning check on gymnax's CartPole-v1."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms.policy_gradient import clipped_surrogate, gae, normalised, obs_norm_add, obs_norm_init, value_loss
from sles_jax import Grid, run_sweep


def gae_numpy(reward, terminal, done, value, next_value, gamma, lam):
    """Schulman et al. 2016's GAE written out step by step, backwards, for one actor."""
    adv = np.zeros_like(reward)
    later = 0.0
    for t in reversed(range(len(reward))):
        delta = reward[t] + gamma * (1 - terminal[t]) * next_value[t] - value[t]
        later = delta + gamma * lam * (1 - done[t]) * later
        adv[t] = later
    return adv, adv + value


def test_gae_matches_numpy_with_terminations_and_truncations():
    rng = np.random.default_rng(3)
    T, E = 12, 3
    reward, value, next_value = (rng.normal(size=(T, E)).astype(np.float32) for _ in range(3))
    terminal = np.zeros((T, E), np.float32)
    done = np.zeros((T, E), np.float32)
    terminal[4, 0] = done[4, 0] = 1  # a termination: no bootstrap, the chain cut
    done[7, 1] = 1  # a truncation: bootstrapped from V(s'), the chain cut
    done[2, 2] = terminal[2, 2] = 1
    done[9, 2] = 1
    adv, ret = gae(jnp.asarray(reward), jnp.asarray(terminal), jnp.asarray(done), jnp.asarray(value),
                   jnp.asarray(next_value), 0.97, 0.9)
    for e in range(E):
        want_adv, want_ret = gae_numpy(reward[:, e], terminal[:, e], done[:, e], value[:, e], next_value[:, e], 0.97,
                                       0.9)
        np.testing.assert_allclose(np.asarray(adv)[:, e], want_adv, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(np.asarray(ret)[:, e], want_ret, rtol=1e-5, atol=1e-5)


def test_gae_by_hand_two_steps():
    # r = (1, 2), V = (0.5, 0.25), V(s') = (0.25, 4.0), gamma 0.5, lambda 0.5, no episode end:
    # delta_1 = 2 + 0.5 * 4 - 0.25 = 3.75; delta_0 = 1 + 0.5 * 0.25 - 0.5 = 0.625
    # A_1 = 3.75; A_0 = 0.625 + 0.25 * 3.75 = 1.5625
    adv, ret = gae(jnp.array([1.0, 2.0]), jnp.zeros(2), jnp.zeros(2), jnp.array([0.5, 0.25]), jnp.array([0.25, 4.0]),
                   0.5, 0.5)
    np.testing.assert_allclose(np.asarray(adv), [1.5625, 3.75], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), [2.0625, 4.0], rtol=1e-6)


def test_clipped_surrogate_and_its_gradient_by_hand():
    # ratios e^0.5 = 1.6487 (A = +1: clipped to 1.2, no gradient), e^-0.5 = 0.6065 (A = +2: unclipped, gradient
    # A rho / n), e^0.1 = 1.1052 (A = -1: inside the range, gradient -rho / n), e^-0.5 (A = -1: clipped at 0.8,
    # min(-0.6065, -0.8) = -0.8, no gradient)
    logp = jnp.array([0.5, -0.5, 0.1, -0.5])
    adv = jnp.array([1.0, 2.0, -1.0, -1.0])
    loss, grad = jax.value_and_grad(clipped_surrogate)(logp, jnp.zeros(4), adv, 0.2)
    r = np.exp([0.5, -0.5, 0.1, -0.5])
    want = -np.mean([1.2 * 1.0, r[1] * 2.0, r[2] * -1.0, 0.8 * -1.0])
    np.testing.assert_allclose(float(loss), want, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(grad), [0.0, -2.0 * r[1] / 4, r[2] / 4, 0.0], rtol=1e-5, atol=1e-7)


def test_a_runaway_ratio_stays_finite_in_the_loss_and_its_gradient():
    """A saturated tanh action whose log-probability moved by 500 nats (A < 0: the unclipped branch binds)."""
    loss, grad = jax.value_and_grad(clipped_surrogate)(jnp.array([500.0, 0.0]), jnp.zeros(2), jnp.array([-1.0, 1.0]),
                                                        0.2)
    assert np.isfinite(float(loss)) and np.isfinite(np.asarray(grad)).all()
    np.testing.assert_allclose(float(loss), np.mean([np.exp(20.0), -1.0]), rtol=1e-5)


def test_value_loss_clips_around_the_rollouts_values():
    # V = 2, old 1, R = 3, eps 0.5: plain (2 - 3)^2 = 1; clipped V = 1.5, (1.5 - 3)^2 = 2.25; 0.5 max = 1.125
    args = jnp.array([2.0]), jnp.array([1.0]), jnp.array([3.0]), 0.5
    assert float(value_loss(*args, True)) == pytest.approx(1.125)
    assert float(value_loss(*args, False)) == pytest.approx(0.5)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm,floor", [("ppo", 150), pytest.param("a2c", 60, marks=pytest.mark.full)])
def test_learns_gymnax_cartpole_and_fails_when_the_update_does_nothing(tmp_path, algorithm, floor):
    pytest.importorskip("gymnax")
    res = run_sweep(Grid(name=algorithm, description="", base={
        "env": "gymnax:CartPole-v1", "algorithm": algorithm, "preset": "none", "episodes": 20, "steps_per_episode": 500,
        "chunk_episodes": 10, "eval_every": 10, "eval_episodes": 4},
        axes={"method": [{}, {"pg_lr": 0.0}]}, seeds=2), out=tmp_path / algorithm, progress=False,
        checkpoint_every=None)
    assert res.compile_count == 1  # the agents x actors of both methods in one graph
    final = np.array([r["final_return"] for r in res.summary])
    learned, frozen = final[:2], final[2:]
    # frozen: the initial random policy's greedy test (about 10 steps); learned after 80 000 (PPO: 8 actors)
    # or 160 000 (A2C: 16) steps (seen: PPO about 400, A2C 78 and 118)
    assert learned.min() >= floor and learned.min() > 3 * frozen.max(), (learned, frozen)


def test_minibatches_must_divide_the_rollout(tmp_path):
    from sles_jax.engine.config import Config, ConfigError, validate

    with pytest.raises(ConfigError, match="invalid minibatches 3: must divide rollout_steps x actors"):
        validate(Config(algorithm="ppo", env="gymnax:CartPole-v1", reward="env", minibatches=3, actors=1, rollout_steps=128))


@pytest.mark.full
@pytest.mark.slow
def test_pbt_on_ppos_learning_rate_and_entropy_coefficient_compiles_once(tmp_path):
    from sles_jax import LogUniform, Space, Uniform, run_search

    grid = Grid(name="s", description="", base={"env": "gymnax:CartPole-v1", "algorithm": "ppo", "episodes": 4,
                                                 "steps_per_episode": 64, "rollout_steps": 32, "actors": 2,
                                                 "eval_every": 1, "hidden": (8, 8)})
    res = run_search(grid, Space({"pg_lr": LogUniform(1e-4, 1e-2), "ent_coef": Uniform(0.0, 0.05)}), method="pbt",
                     agents=4, interval=1, out=tmp_path / "s", progress=False)
    assert res.compile_count == 1 and len(res.summary) == 4
    assert any(r["event"] == "copy" for r in res.lineage)


def test_running_observation_statistics_match_numpy_over_all_batches():
    rng = np.random.default_rng(5)
    batches = [rng.normal(3.0, 2.0, (n, 4, 3)).astype(np.float32) * [1, 10, 0.1] for n in (7, 1, 30)]
    stats = obs_norm_init(jnp.zeros(3), True)
    for b in batches:
        stats = obs_norm_add(stats, jnp.asarray(b))
    every = np.concatenate([b.reshape(-1, 3) for b in batches])
    np.testing.assert_allclose(stats["mean"], every.mean(0), rtol=1e-4)
    np.testing.assert_allclose(stats["var"], every.var(0), rtol=1e-4)
    x = jnp.asarray(every[:5])
    np.testing.assert_allclose(normalised(stats, x), (every[:5] - every.mean(0)) / every.std(0), rtol=1e-3,
                               atol=1e-4)
    np.testing.assert_array_equal(normalised({**stats, "on": jnp.float32(0)}, x), x)


@pytest.mark.full
def test_a_continuous_ppo_policy_loads_and_exports_as_it_acts(tmp_path):
    """With observation normalisation: the export folds it and clips its inputs (some of these are)."""
    from sles_jax import load_policy
    from sles_jax.robot import export

    res = run_sweep(Grid(name="p", description="", base={
        "env": "pendulum", "algorithm": "ppo", "reward": "shaped", "max_torque": 2.0, "episodes": 2,
        "steps_per_episode": 64, "rollout_steps": 32, "actors": 2, "eval_every": 1, "norm_obs": True},
        seeds=1), out=tmp_path / "p", progress=False, checkpoint_every=None)
    policy = load_policy(res.run_dir, 0)
    stats = policy.params["obs_norm"]
    assert float(stats["count"]) == pytest.approx(4 * 32 * 2, abs=1e-3)  # 4 rollouts of 32 steps x 2 actors
    assert (np.abs(np.asarray(stats["mean"])) > 1e-3).any() and float(stats["on"]) == 1.0
    action = np.asarray(policy(np.zeros(3, np.float32)))
    assert action.shape == (1,) and -2.0 <= float(action[0]) <= 2.0 and np.isfinite(res.curves["loss"]).all()
    exported = export.exported(res.run_dir, 0)
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 3)).astype(np.float32) * np.repeat([[1], [100]], 8, 0)
    assert (obs < exported.bounds[0]).any() and (obs > exported.bounds[1]).any()
    np.testing.assert_allclose(export.numpy_act(exported, obs), policy(obs), rtol=1e-4, atol=1e-5)


@pytest.mark.full
@pytest.mark.slow
def test_a_diverging_ppo_agent_is_frozen_and_the_others_are_untouched(tmp_path):
    base = {"env": "gymnax:CartPole-v1", "algorithm": "ppo", "episodes": 2, "steps_per_episode": 64,
            "rollout_steps": 32, "actors": 2, "hidden": (8, 8), "epochs": 2, "minibatches": 2, "max_grad_norm": 1e30, "norm_adv": False}
    bad = run_sweep(Grid(name="bad", description="", base=base, axes={"pg_lr": [1e-3, 1e38, 3e-4]}, seeds=1),
                    out=tmp_path / "bad", progress=False, checkpoint_every=None)
    good = run_sweep(Grid(name="good", description="", base=base, axes={"pg_lr": [1e-3, 1e-3, 3e-4]}, seeds=1),
                     out=tmp_path / "good", progress=False, checkpoint_every=None)
    assert [r["status"] for r in bad.summary] == ["ok", "diverged", "ok"]
    assert int(bad.summary[1]["diverged_step"]) % 32 == 31  # at a rollout's end, where the parameters change
    for k in bad.curves:
        for i in (0, 2):
            np.testing.assert_array_equal(bad.curves[k][i], good.curves[k][i], err_msg=k)
    with np.load(bad.run_dir / "params" / "agent_00001.npz") as p:
        assert all(np.isfinite(p[k]).all() for k in p.files)
