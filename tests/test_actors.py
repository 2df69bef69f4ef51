"""Many robots, one learner (issue 25): E actors per agent step E environments into its one replay memory,
each with its own exploration, resets and expert; HER relabels within each actor's episode; the learner takes
``updates_per_step`` gradient steps per learning step; Ape-X's exploration ladder; resume and search with actors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms.replay import Transition, hindsight, prioritized, uniform
from sles_jax.engine import acting, agent_state, runner, train
from sles_jax.engine.config import Config, group_configs, stack_hparams
from sles_jax.engine.placement import Placement


def graph(n_agents=1, **kw):
    """A small pendulum DDPG graph of ``n_agents`` seeds: (Train, static, stacked hparams, keys)."""
    cfg = Config(**{"env": "pendulum", "algorithm": "ddpg", "max_torque": 2.0, "episodes": 1, "steps_per_episode": 10,
                    "warmup_steps": 1000, "hidden": (8, 8), "batch_size": 4, "exploration": "ou", **kw})
    (static, _, configs), = group_configs([cfg.replace(seed=s) for s in range(n_agents)])
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(n_agents, dtype=jnp.uint32))
    return train.make_train(static), static, stack_hparams(configs), keys


@pytest.mark.slow
def test_e_actors_store_e_transitions_a_step_in_one_memory_each_in_its_own_slots():
    t, static, hp, keys = graph(actors=4)
    carry, metrics = t.chunk(t.init(hp, keys), hp)
    ring = jax.tree.map(lambda x: np.asarray(x[0]), carry.agents.replay)
    assert static.slots == 40 and int(ring.size) == 40 and int(ring.pos) == 0  # 10 steps x 4 actors, full
    np.testing.assert_array_equal(ring.data.step, np.repeat(np.arange(10), 4))
    # actor e's steps are every 4th slot: each transition's next state is the state its next one starts from
    for e in range(4):
        own = np.arange(e, 40, 4)
        np.testing.assert_array_equal(ring.data.next_obs[own[:-1]], ring.data.obs[own[1:]])
    # four independent actors: their own starts, their own OU noise, their own actions
    assert len({tuple(o) for o in ring.data.obs[:4]}) == 4
    assert len({tuple(a) for a in ring.data.action[:4]}) == 4
    assert np.asarray(carry.agents.explore).shape == (1, 4, 1) and len(set(np.asarray(carry.agents.explore)[0, :, 0])) == 4
    assert np.isfinite(np.asarray(metrics["train_return"])).all()


def test_one_actor_is_the_one_environment_loop():
    """actors=1 has no actor axis: the carry's environment state and exploration are the one-environment loop's."""
    t, _, hp, keys = graph(actors=1)
    agents = t.init(hp, keys).agents
    assert agents.obs.shape == (1, 3) and agents.explore.shape == (1, 1) and agents.expert.shape == (1,)


def test_her_relabels_with_a_goal_from_the_same_actors_future():
    """A ring of 2 actors x 6 steps, interleaved (actor 0 in even slots); every sample relabelled (k huge): each
    relabelled goal is the achieved state of a later-or-equal step of the sample's own actor."""
    actors, steps = 2, 6
    e, s = np.tile(np.arange(actors), steps), np.repeat(np.arange(steps), actors)
    next_obs = jnp.asarray(np.stack([e, s], 1), jnp.float32)  # (actor, step) as the achieved state
    data = Transition(next_obs, jnp.zeros(12, jnp.int32), jnp.zeros(12), next_obs, jnp.zeros(12, bool),
                      jnp.zeros((12, 2)), jnp.asarray(s, jnp.int32))
    ring = uniform.State(data, jnp.int32(0), jnp.int32(12))

    class HP:
        hindsight, her_k = jnp.int32(hindsight.HER), jnp.float32(1e9)

    indices = jnp.arange(12)
    batch = jax.tree.map(lambda x: x[indices], data)
    for k in range(20):
        out, relabelled = hindsight.relabel(ring, batch, indices, jax.random.PRNGKey(k), HP, jnp.bool_(True),
                                            lambda o, a, o2, g: jnp.float32(0), steps, actors)
        assert np.asarray(relabelled).all()  # her_k 1e9: every sample
        goal = np.asarray(out.goal)
        np.testing.assert_array_equal(goal[:, 0], e)  # the same actor
        assert (goal[:, 1] >= s).all()  # at or after the sample's step, within the episode


def test_a_step_of_e_actors_enters_prioritized_replay_at_the_largest_priority():
    example = Transition(jnp.zeros(3), jnp.zeros(1), jnp.float32(0), jnp.zeros(3), jnp.bool_(False))
    state = prioritized.init(example, 8)._replace(max_priority=jnp.float32(2.5))

    class HP:
        rank_based, per_alpha = jnp.bool_(False), jnp.float32(0.5)

    four = jax.tree.map(lambda x: jnp.stack([x + i for i in range(4)]), example)
    state = prioritized.add_many(state, four, HP)
    np.testing.assert_allclose(np.asarray(state.priority[:4]), 2.5)
    np.testing.assert_allclose(np.asarray(state.trees[0][:4, 0]), 2.5 ** 0.5, rtol=1e-6)
    assert float(state.trees[0][4, 0]) == 0 and int(state.ring.pos) == 4 and int(state.ring.size) == 4
    np.testing.assert_array_equal(np.asarray(state.ring.data.obs[:4, 0]), [0, 1, 2, 3])


@pytest.mark.full
def test_updates_per_step_takes_that_many_gradient_steps_per_agent():
    """Two agents in one graph, 1 and 3 gradient steps per learning step: after 12 steps with warm-up 4 (8
    learning steps), their Adam step counts are 8 and 24."""
    cfgs = [Config(env="pendulum", algorithm="ddpg", max_torque=2.0, episodes=1, steps_per_episode=12, warmup_steps=4,
                   hidden=(8, 8), batch_size=4, updates_per_step=u, actors=2, seed=i) for i, u in enumerate((1, 3))]
    (static, _, configs), = group_configs(cfgs)
    assert static.max_updates == 3
    t = train.make_train(static)
    hp = stack_hparams(configs)
    carry, metrics = t.chunk(t.init(hp, jax.vmap(jax.random.PRNGKey)(jnp.arange(2))), hp)
    np.testing.assert_array_equal(np.asarray(carry.agents.learner.critic_opt.count), [8, 24])
    assert np.isfinite(np.asarray(metrics["loss"])).all()


@pytest.mark.slow
def test_ape_x_ladder_gives_each_actor_its_own_epsilon():
    """EG with epsilon 0.4 throughout, alpha 7 over 8 actors (Ape-X): actor i acts at random with probability
    0.4^(1 + 7 i / 7); a random action differs from the greedy one with probability (K - 1) / K."""
    cfg = Config(env="bitflip", algorithm="ddqn", n=8, episodes=1, steps_per_episode=10, hidden=(8, 8), actors=8,
                 actor_noise_alpha=7.0, eps_start=0.4, eps_end=0.4)
    (static, _, (cfg,)), = group_configs([cfg])
    loop = train.loop_of(static)
    hp = jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams([cfg]))
    agent = agent_state.init_agent(loop, hp, jax.random.PRNGKey(0))
    each, axis = agent_state.actor_hparams(loop, hp)
    greedy = jax.vmap(lambda o: loop.learner.greedy(agent.learner.params, agent_state.features(loop, o, None, hp, False),
                                                    loop.actions.mask(loop.env.params_from(static, hp))))(agent.obs)
    draws = jax.vmap(lambda k: jax.vmap(lambda a, h, kk: acting.act(loop, agent.learner.params, a, agent.discovered,
                                                                    h, 0, kk).action, in_axes=(0, axis, 0))(
        agent_state.actor_of(agent), each, jax.random.split(k, 8)))(jax.random.split(jax.random.PRNGKey(1), 4000))
    differ = np.asarray(draws != greedy[None]).mean(0)
    expected = 0.4 ** (1 + np.arange(8)) * 7 / 8
    assert np.all(np.abs(differ - expected) <= 4 * np.sqrt(expected * (1 - expected) / 4000) + 1e-3), differ


def test_the_memory_estimate_counts_the_actors():
    """A pendulum transition holds 37 bytes (obs and next obs 3 floats each, action, reward, step: 4 bytes each,
    terminal 1), the ring's position and size 8: 10 steps of 1 actor, 370 + 8; of 8 actors, 2 960 + 8."""
    def estimate(actors):
        cfg = Config(env="pendulum", algorithm="ddpg", max_torque=2.0, episodes=1, steps_per_episode=10,
                     warmup_steps=1000, hidden=(8, 8), batch_size=4, exploration="ou", actors=actors)
        (static, idx, configs), = group_configs([cfg])
        return runner.estimate(runner.prepare(0, static, idx, configs, Placement(jax.devices()[:1])))

    one, eight = estimate(1), estimate(8)
    assert (one.replay, eight.replay) == (10 * 37 + 8, 80 * 37 + 8)
    assert eight.other_state > one.other_state and eight.working > one.working


@pytest.mark.full
@pytest.mark.slow
def test_demonstrations_drive_some_of_an_agents_actors():
    """demo_prob 0.5 over 16 actors: the expert drives about half of them (each actor's own draw), and their
    transitions are marked so."""
    t, static, hp, keys = graph(actors=16, env="rover", rover_agent="real", reward="docking", demo_prob=0.5,
                                exploration="ou", max_torque=1.0)
    carry, metrics = t.chunk(t.init(hp, keys), hp)
    demo = np.asarray(metrics["demo"])[0, 0]  # [actors]
    assert demo.shape == (16,) and 3 <= demo.sum() <= 13
    ring = jax.tree.map(lambda x: np.asarray(x[0]), carry.agents.replay)
    np.testing.assert_array_equal(ring.data.demo.reshape(10, 16), np.broadcast_to(demo, (10, 16)))


@pytest.mark.full
@pytest.mark.slow
def test_a_search_with_actors_copies_learners_and_keeps_every_actors_environment(tmp_path):
    from sles_jax import Grid, LogUniform, Space, run_search

    grid = Grid(name="s", description="", base={"env": "pendulum", "algorithm": "ddpg", "max_torque": 2.0,
                                                 "episodes": 4, "steps_per_episode": 20, "eval_every": 1,
                                                 "warmup_steps": 16, "hidden": (8, 8), "batch_size": 8, "actors": 3})
    res = run_search(grid, Space({"actor_lr": LogUniform(1e-4, 1e-2)}), method="pbt", agents=4, interval=1,
                     out=tmp_path / "s", progress=False)
    assert res.compile_count == 1 and len(res.summary) == 4
    assert any(r["event"] == "copy" for r in res.lineage)
