"""TD3: DDPG's update when its tricks are off, the clipped double-Q target by hand, delayed actor updates."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms import td3
from sles_jax.engine.config import Config, hparams
from test_ddpg import np_actor, np_critic, setup

MASK = jnp.arange(5) < 3


def td3_setup(critic_action_layer=0, **kw):
    """A TD3 learner on DDPG's test batch, with hyperparameters ``kw``."""
    hp = hparams(Config(algorithm="td3", gamma=0.9, tau=0.2, actor_lr=1e-2, critic_lr=1e-2, batch_size=3, **kw))
    learner = td3.make((4, 3), 2, critic_action_layer=critic_action_layer)
    state = learner.init(jax.random.PRNGKey(5), jnp.zeros(3), hp)
    return hp, learner, state, setup()[3]


def critic(twins, i):
    return jax.tree.map(lambda x: x[i], twins)


@pytest.mark.slow
def test_with_its_tricks_off_td3_is_ddpg():
    """policy_delay 1, no smoothing noise, one critic's target, the action joining the critic at DDPG's layer:
    the actor, critic 1, the targets and the TD errors move exactly as DDPG's update moves them from the same
    networks."""
    ddpg_hp, ddpg_learner, ddpg_state, batch = setup()
    hp, learner, state, _ = td3_setup(critic_action_layer=1, policy_delay=1, target_noise=0.0, twin_q=False)
    twins = jax.tree.map(lambda d, t: t.at[0].set(d), ddpg_state.params["critic"], state.params["critic"])
    target = jax.tree.map(lambda d, t: t.at[0].set(d), ddpg_state.target["critic"], state.target["critic"])
    state = state._replace(params={"actor": ddpg_state.params["actor"], "critic": twins},
                           target={"actor": ddpg_state.target["actor"], "critic": target})
    want, want_td, _ = jax.jit(ddpg_learner.update)(ddpg_state, batch, jnp.ones(5), MASK, None, ddpg_hp,
                                                    jax.random.PRNGKey(1))
    got, got_td, _ = jax.jit(learner.update)(state, batch, jnp.ones(5), MASK, None, hp, jax.random.PRNGKey(1))
    close = lambda a, b: jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6), a, b)
    close(got.params["actor"], want.params["actor"])
    close(critic(got.params["critic"], 0), want.params["critic"])
    close(got.target["actor"], want.target["actor"])
    close(critic(got.target["critic"], 0), want.target["critic"])
    np.testing.assert_allclose(got_td, want_td, rtol=1e-5, atol=1e-6)


def test_clipped_double_q_target_with_smoothing_by_hand():
    """y = r + gamma (1 - done) min_i Qi'(s', clip(mu'(s') + clip(0.3 eps, -0.1, 0.1), -1, 1))."""
    hp, learner, state, batch = td3_setup(target_noise=0.3, noise_clip=0.1)
    key = jax.random.PRNGKey(7)
    _, td, _ = jax.jit(learner.update)(state, batch, jnp.ones(5), MASK, None, hp, key)
    f64 = lambda x: np.asarray(x, np.float64)
    s, a, r, s2 = (f64(x) for x in (batch.obs, batch.action, batch.reward, batch.next_obs))
    eps = np.clip(0.3 * f64(jax.random.normal(key, batch.action.shape)), -0.1, 0.1)
    a2 = np.clip(np_actor(state.target["actor"], s2) + eps, -1, 1)
    q2 = [np_critic(critic(state.target["critic"], i), s2, a2, action_layer=0) for i in range(2)]
    assert not np.allclose(q2[0], q2[1])  # the twins differ, so the min matters
    y = r + 0.9 * np.where(np.asarray(batch.terminal), 0.0, np.minimum(*q2))
    np.testing.assert_allclose(f64(td), y - np_critic(critic(state.params["critic"], 0), s, a, action_layer=0),
                               rtol=1e-4, atol=1e-5)


def test_actor_and_targets_move_every_policy_delay_th_update():
    hp, learner, state, batch = td3_setup(policy_delay=3)
    moved = []
    for i in range(7):
        new, _, _ = jax.jit(learner.update)(state, batch, jnp.ones(5), MASK, None, hp, jax.random.PRNGKey(i))
        change = lambda a, b: any(not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
        moved.append((change(new.params["actor"], state.params["actor"]), change(new.target, state.target),
                      change(new.params["critic"], state.params["critic"])))
        state = new
    assert moved == [(i % 3 == 0, i % 3 == 0, True) for i in range(7)]


@pytest.mark.slow
def test_policy_delay_is_per_agent_data_in_one_vmapped_update():
    """Two agents in one vmapped call, policy_delay 1 and 2: after two updates from the same networks the
    first agent's actor has moved twice, the second's once (its second update leaves the actor alone)."""
    hps = [td3_setup(policy_delay=d)[0] for d in (1, 2)]
    _, learner, state, batch = td3_setup()
    hp = jax.tree.map(lambda *x: jnp.stack(x), *hps)
    states = jax.tree.map(lambda x: jnp.stack([x, x]), state)
    update = jax.jit(jax.vmap(lambda s, h: learner.update(s, batch, jnp.ones(5), MASK, None, h,
                                                          jax.random.PRNGKey(0))[0]))
    once = update(states, hp)
    twice = update(once, hp)
    actor = lambda s, i: jax.tree.map(lambda x: np.asarray(x[i]), s.params["actor"])
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    assert same(actor(once, 0), actor(once, 1))  # both moved at update 0
    assert not same(actor(twice, 0), actor(once, 0)) and same(actor(twice, 1), actor(once, 1))


@pytest.mark.full
@pytest.mark.slow
def test_td3_everywhere_ddpg_goes(tmp_path):
    """A TD3 grid (policy_delay and twin_q as data: one graph), its saved policies, the export and the server."""
    from sles_jax import Grid, load_policy, run_sweep
    from sles_jax.robot.export import exported, numpy_act
    from sles_jax.robot.serve import PolicyServer
    from sles_jax.robot import wire

    res = run_sweep(Grid(name="td3", description="", base={
        "env": "pendulum", "algorithm": "td3", "max_torque": 2.0, "episodes": 2, "steps_per_episode": 30,
        "warmup_steps": 8, "batch_size": 16, "hidden": (8, 8)},
        axes={"policy_delay": [1, 3], "twin_q": [True, False]}, seeds=1), out=tmp_path / "td3", progress=False)
    assert res.compile_count == 1 and len(res.summary) == 4
    obs = np.random.default_rng(0).uniform(-1, 1, (32, 3)).astype(np.float32)
    policy = load_policy(res.run_dir, 3)
    np.testing.assert_allclose(numpy_act(exported(res.run_dir, 3), obs), policy(obs), rtol=1e-4, atol=1e-4)
    server = PolicyServer(policy)
    request = wire.encode(wire.STATE, 7, obs[0], run=policy.run, agent=policy.index)
    reply, _ = wire.decode(server.handle(request))
    np.testing.assert_allclose(reply.values, policy(obs[0]), atol=1e-4)
    server.close()


@pytest.mark.full
@pytest.mark.slow
def test_td3_learns_the_pendulum_with_its_own_defaults(tmp_path):
    """TD3's paper defaults (hidden 64/64 for CI).  Measured on the 2-core AMD EPYC: learning -320/-283/-132,
    frozen -737/-691/-704 (100-step test episodes); with the DDPG-inherited tau 0.001 (the regression this
    guards against) -692/-694/-533, with tau 0.001, EGC and no uniform warm-up -650/-683/-422."""
    from learning_check import learned_vs_frozen

    learned, frozen = learned_vs_frozen(tmp_path, "td3")
    assert learned.mean() >= -400 and learned.min() > frozen.max(), (learned, frozen)


def test_a_phase_fixed_at_trace_time_is_the_counters_update():
    """``update(phase=k)`` (the engine's, where the graph shares the delay) moves everything as the update that
    reads ``updates % policy_delay`` = k from the learner's counter."""
    hp, learner, state, batch = td3_setup(policy_delay=3)
    for i in range(4):
        state = state._replace(updates=jnp.int32(i))
        args = (state, batch, jnp.ones(5), MASK, None, hp, jax.random.PRNGKey(i))
        counted = jax.jit(learner.update)(*args)
        fixed = jax.jit(lambda *a: learner.update(*a, phase=i % 3))(*args)
        for x, y in zip(jax.tree.leaves(counted), jax.tree.leaves(fixed)):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-6, atol=1e-7)
