"""``pipeline`` K: an agent's actors on one device and its learner on another, exchanging every K steps
(``engine/pipeline.py``).  Checked against the one-device loop where the two must agree (no learning: the same
actors, keys and memory), and on what the pipeline changes: every transition stored once, in step order, the
learner's gradient steps all taken, the guard's freeze reaching the actors, bad configurations refused."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sles_jax.engine import pipeline, placement, runner, train
from sles_jax.engine.config import Config, ConfigError, group_configs, stack_hparams

pytestmark = pytest.mark.skipif(len(jax.devices()) < 2, reason="the pipeline needs two devices (one per core)")


def graph(n_agents=1, **kw):
    """A small pendulum TD3 graph of ``n_agents`` seeds: (Train, static, stacked hparams, keys)."""
    cfg = Config(**{"env": "pendulum", "algorithm": "td3", "max_torque": 2.0, "episodes": 3, "steps_per_episode": 12,
                    "warmup_steps": 8, "hidden": (8, 8), "batch_size": 4, **kw})
    (static, _, configs), = group_configs([cfg.replace(seed=s) for s in range(n_agents)])
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(n_agents, dtype=jnp.uint32))
    return train.make_train(static), static, stack_hparams(configs), keys


def run(n_agents=1, chunks=3, **kw):
    t, static, hp, keys = graph(n_agents, **kw)
    carry, metrics = t.init(hp, keys), []
    for _ in range(chunks):
        carry, m = t.chunk(carry, hp)
        metrics.append(m)
    return jax.tree.map(np.asarray, carry), jax.tree.map(lambda *x: np.concatenate(x), *metrics), static


def test_exchange_is_exact_for_every_dtype_both_ways():
    mesh = placement.pair_mesh(jax.devices()[:2])
    actors = (jnp.array([np.nan, -0.0, 1e-40, -3.5], jnp.float32), jnp.array([-7, 2**31 - 1], jnp.int32),
              jnp.array([True, False, True]), jnp.array([2**32 - 1], jnp.uint32), jnp.array([-128, 5], jnp.int8))
    learner = {"w": jnp.arange(6, dtype=jnp.float32).reshape(2, 3) - 2.5, "half": jnp.array([0.1, -2.0], jnp.float16)}

    def local(a, l):
        role = jax.lax.axis_index("stage")
        wrong = jax.tree.map(lambda x: jnp.zeros_like(x), (a, l))  # what each device holds of the other's part
        mine_a = jax.tree.map(lambda x, z: jnp.where(role == pipeline.ACTORS, x, z), a, wrong[0])
        mine_l = jax.tree.map(lambda x, z: jnp.where(role == pipeline.LEARNER, x, z), l, wrong[1])
        return jax.tree.map(lambda x: x[None], pipeline.exchange(role, mine_a, mine_l))

    spec = jax.sharding.PartitionSpec
    out = jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(spec(), spec()), out_specs=spec("stage"),
                                check_vma=False))(actors, learner)
    for device in range(2):
        for got, want in zip(jax.tree.leaves(out), jax.tree.leaves((actors, learner))):
            got, want = np.asarray(got)[device], np.asarray(want)
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got.view(np.uint8), want.view(np.uint8))  # bit for bit: NaN, -0.0


@pytest.mark.parametrize("kw", [
    dict(actors=3), dict(actors=1, replay="pprop", random_warmup=False),
    pytest.param(dict(actors=2, n_step=3), marks=pytest.mark.slow),
    pytest.param(dict(actors=2, replay_adapt=True, replay_min=8, replay_step=8, replay_old=4), marks=pytest.mark.slow),
    pytest.param(dict(env="bitflip", algorithm="ddqn", hindsight="her", actors=2), marks=pytest.mark.slow),
], ids=["actors", "one-actor-pprop", "n-step", "adaptive-replay", "bitflip-her"])
@pytest.mark.full
def test_without_learning_it_is_the_one_device_loop(kw):
    """No gradient step in the run (warm-up longer than it): the actors' stage alone decides everything, so the
    pipelined graph's environments, exploration, memory and returns are the one-device graph's -- also with the
    stages' hooks: n-step returns, the adaptive memory, HER's relabelling at the episode's end (exactly on one
    machine; within float32 rounding were XLA to fuse the two programs' ops differently)."""
    plain, m_plain, _ = run(warmup_steps=10_000, **kw)
    piped, m_piped, _ = run(warmup_steps=10_000, pipeline=4, **kw)
    for field in ("env_state", "obs", "explore", "step", "key", "replay", "discovered"):
        for a, b in zip(jax.tree.leaves(getattr(plain.agents, field)), jax.tree.leaves(getattr(piped.agents, field))):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5, err_msg=field)
    np.testing.assert_allclose(m_plain["train_return"], m_piped["train_return"], rtol=1e-5)
    for a, b in zip(jax.tree.leaves(plain.agents.learner), jax.tree.leaves(piped.agents.learner)):
        np.testing.assert_array_equal(a, b)  # neither took a gradient step


@pytest.mark.full
@pytest.mark.parametrize("k", [1, 4, 12])
def test_every_transition_is_stored_once_in_step_order_and_every_gradient_step_taken(k):
    actors, steps, episodes, upd = 2, 12, 3, 2
    carry, metrics, static = run(chunks=episodes, actors=actors, pipeline=k, updates_per_step=upd,
                                 warmup_steps=max(8, k))
    ring = jax.tree.map(lambda x: x[0], carry.agents.replay)
    assert int(ring.size) == actors * steps * episodes == static.slots
    np.testing.assert_array_equal(ring.data.step, np.tile(np.repeat(np.arange(steps), actors), episodes))
    for e in range(actors):  # each actor's transitions chain: the next one starts where this one ended
        own = np.arange(e, ring.size, actors).reshape(episodes, steps)
        for ep in own:
            np.testing.assert_array_equal(ring.data.next_obs[ep[:-1]], ring.data.obs[ep[1:]])
    learning_steps = steps * episodes - static.warmup_steps
    assert int(carry.agents.learner.updates[0]) == upd * learning_steps
    learnt = metrics["loss"][static.warmup_steps // steps:]  # episodes with a gradient step
    assert np.isfinite(learnt).all() and np.isfinite(metrics["train_return"]).all()
    # the actors act on the learner's parameters: those of the last exchange, the run's last step
    start = graph(actors=actors, pipeline=k, warmup_steps=max(8, k))
    first = start[0].init(start[2], start[3]).agents.learner.params
    moved = jax.tree.map(lambda a, b: np.abs(np.asarray(a) - np.asarray(b)).max(), first, carry.agents.learner.params)
    assert max(jax.tree.leaves(moved)) > 0


@pytest.mark.slow
def test_several_agents_share_the_pair_and_stay_their_own():
    carry, metrics, _ = run(n_agents=3, chunks=1, actors=2, pipeline=4)
    assert carry.agents.obs.shape[0] == 3
    assert len({float(r) for r in metrics["train_return"].ravel()}) == 3  # seeds differ


@pytest.mark.full
def test_a_diverging_learner_freezes_and_its_actors_read_nan():
    carry, metrics, _ = run(actors=2, pipeline=4, critic_lr=1e30, actor_lr=1e30)
    assert int(carry.agents.diverged_at[0]) >= 0
    assert all(np.isfinite(x).all() for x in jax.tree.leaves(carry.agents.learner.params))
    assert np.isnan(metrics["train_return"][-1]).all()


@pytest.mark.parametrize("kw, says", [
    (dict(algorithm="ppo"), "learns on-policy"),
    (dict(exploration="param"), "parameter noise"),
    (dict(steps_per_episode=10), "must divide steps_per_episode (10)"),
    (dict(warmup_steps=3), "warmup_steps (3) must be >= K"),
])
def test_what_it_cannot_pipeline_is_refused_naming_the_value(kw, says):
    with pytest.raises(ConfigError, match=r"invalid pipeline 4: .*" + re.escape(says)):
        group_configs([Config(env="pendulum", algorithm="td3", steps_per_episode=12, pipeline=4).replace(**kw)])


def test_a_block_larger_than_the_memory_is_refused():
    with pytest.raises(ConfigError, match=re.escape("invalid pipeline 12: a block's 12 x 4 transitions exceed the "
                                                    "replay memory's 40 slots")):
        graph(actors=4, pipeline=12, capacity=40, warmup_steps=12)


def test_an_odd_device_count_is_refused():
    with pytest.raises(ConfigError, match="needs an even number of devices, at least 2 .*has 1"):
        placement.pair_mesh(jax.devices()[:1])


def test_the_memory_estimate_counts_both_devices_of_a_pair():
    """A pipelined agent is held whole on both devices: its replay, 2 x (36 steps x 2 actors x 37 bytes + 8)
    (a pendulum transition: obs and next obs 3 floats each, action, reward, step 4 bytes each, terminal 1)."""
    def estimate(**kw):
        cfg = Config(env="pendulum", algorithm="td3", max_torque=2.0, episodes=3, steps_per_episode=12, actors=2,
                     hidden=(8, 8), batch_size=4, **kw)
        (static, idx, configs), = group_configs([cfg])
        stages = placement.stages_for([static])
        place = placement.Placement(jax.devices()[:stages], stages=stages)  # one agent, one place
        return runner.estimate(runner.prepare(0, static, idx, configs, place))

    one, two = estimate(), estimate(pipeline=4)
    assert (one.replay, two.replay) == (72 * 37 + 8, 2 * (72 * 37 + 8))
    assert (two.other_state, two.working) == (2 * one.other_state, 2 * one.working)


@pytest.mark.full
@pytest.mark.slow
def test_a_search_of_pipelined_agents_exchanges_whole_agents(tmp_path):
    """PBT over pipelined agents: the exchanges see each agent whole (its actors' and its learner's parts)."""
    from sles_jax import Grid, LogUniform, Space, run_search

    grid = Grid(name="s", description="", base={"env": "pendulum", "algorithm": "td3", "max_torque": 2.0,
                                                 "episodes": 4, "steps_per_episode": 20, "eval_every": 1,
                                                 "warmup_steps": 16, "hidden": (8, 8), "batch_size": 8, "actors": 2,
                                                 "pipeline": 5})
    res = run_search(grid, Space({"actor_lr": LogUniform(1e-4, 1e-2)}), method="pbt", agents=4, interval=1,
                     out=tmp_path / "s", progress=False)
    assert res.compile_count == 1 and len(res.summary) == 4
    assert any(r["event"] == "copy" for r in res.lineage)
    assert all(np.isfinite(float(r["final_return"])) for r in res.summary)


@pytest.mark.full
def test_the_actors_act_on_the_parameters_of_the_last_exchange():
    """Exchanges every 4 steps, no exploration noise: the actions stored in episode 2's first block are the
    greedy actions of the learner's parameters at the end of episode 1 (what the last exchange handed the
    actors), not of its first ones."""
    t, static, hp, keys = graph(actors=2, pipeline=4, exploration="none", random_warmup=False, warmup_steps=4)
    carry, _ = t.chunk(t.init(hp, keys), hp)
    start = jax.tree.map(lambda x: x[0], t.init(hp, keys).agents.learner.params)
    after_one = jax.tree.map(lambda x: x[0], carry.agents.learner.params)
    carry, _ = t.chunk(carry, hp)
    data = jax.tree.map(lambda x: np.asarray(x[0, 24:32]), carry.agents.replay.data)  # its first 4 steps x 2
    loop = train.loop_of(static)
    greedy = jax.vmap(lambda p, o: loop.learner.greedy(p, o, None), in_axes=(None, 0))
    np.testing.assert_allclose(data.action, np.asarray(greedy(after_one, data.obs)), rtol=1e-5, atol=1e-6)
    assert np.abs(data.action - np.asarray(greedy(start, data.obs))).max() > 1e-3
