"""HER relabelling (strategy future) and HERGD's goal discovery."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms.replay import Transition, hindsight, uniform
from envs_mjx import bitflip
from sles_jax.engine.config import Config, hparams

T = 10  # steps per episode


def hp(method, **kw):
    return jax.tree.map(jnp.asarray, hparams(Config(hindsight=method, **kw)))


def ring_of_episodes(episodes=3, capacity=64):
    """A ring holding consecutive episodes; next_obs of (episode e, step t) encodes 100 e + t."""
    ring = uniform.init(Transition(jnp.zeros(1), jnp.int32(0), jnp.float32(0), jnp.zeros(1), jnp.bool_(False),
                                   jnp.zeros(1), jnp.int32(0)), capacity)
    for e in range(episodes):
        for t in range(T):
            ring = uniform.add(ring, Transition(jnp.array([100.0 * e + t - 1]), jnp.int32(0), jnp.float32(-1),
                                                jnp.array([100.0 * e + t]), jnp.bool_(False), jnp.array([-7.0]),
                                                jnp.int32(t)))
    return ring


def goal_shown(batch, method):
    """The goal input an unrelabelled sample of ``method`` is fed (undiscovered)."""
    return hindsight.goal_input(batch.goal, hp(method), jnp.bool_(False))[:, 0]


def relabel_many(ring, method, count=20000, k=4, discovered=False):
    key = jax.random.PRNGKey(0)
    _, idx, _ = uniform.sample(ring, jax.random.fold_in(key, 9), count)
    batch = uniform.gather(ring, idx)
    reward_fn = lambda o, a, o2, g: jnp.where(jnp.all(o2 == g), 1.0, -1.0)
    out, relabelled = hindsight.relabel(ring, batch, idx, key, hp(method, her_k=k), jnp.bool_(discovered), reward_fn, T)
    np.testing.assert_array_equal(relabelled, np.asarray(out.goal[:, 0]) != np.asarray(goal_shown(batch, method)))
    return batch, out


def test_future_goals_come_from_the_same_episode_at_or_after():
    ring = ring_of_episodes()
    batch, out = relabel_many(ring, "her")
    relabelled = np.asarray(out.goal[:, 0]) != -7.0
    own = np.asarray(batch.next_obs[:, 0])
    goal = np.asarray(out.goal[:, 0])[relabelled]
    assert (goal // 100 == own[relabelled] // 100).all()  # same episode
    assert (goal >= own[relabelled]).all()  # this step or later
    assert relabelled.mean() == pytest.approx(4 / 5, abs=0.01)  # k = 4 relabelled per real goal
    # rewards recomputed for the relabelled goal: exactly the samples whose goal is their own next state
    hit = np.asarray(out.reward)[relabelled] == 1.0
    np.testing.assert_array_equal(hit, goal == own[relabelled])
    np.testing.assert_array_equal(np.asarray(out.reward)[~relabelled], -1.0)  # stored rewards kept
    # future offsets are uniform over the rest of the episode: step t=0 sees all 10 later states
    first = (np.asarray(batch.step) == 0) & relabelled
    offsets = np.asarray(out.goal[:, 0])[first] - own[first]
    assert set(offsets.astype(int)) == set(range(T))


def test_the_episode_in_progress_offers_only_what_was_stored():
    ring = ring_of_episodes(episodes=1)
    ring = uniform.add(ring, Transition(jnp.array([99.0]), jnp.int32(0), jnp.float32(-1), jnp.array([100.0]),
                                        jnp.bool_(False), jnp.array([-7.0]), jnp.int32(0)))
    idx = jnp.full((2000,), ring.pos - 1)  # the newest slot, step 0 of an unfinished episode
    batch = uniform.gather(ring, idx)
    out, _ = hindsight.relabel(ring, batch, idx, jax.random.PRNGKey(1), hp("her"), jnp.bool_(False),
                               lambda o, a, o2, g: 0.0, T)
    assert set(np.asarray(out.goal[:, 0]).tolist()) == {100.0, -7.0}  # itself, or the stored goal


def test_goal_inputs_by_method_and_hergd_discovery():
    goal = jnp.array([1, 0, 1], jnp.uint8)
    placeholder = [-1.0, -1.0, -1.0]
    for method, before, after in [("none", placeholder, placeholder), ("goal", [1, 0, 1], [1, 0, 1]),
                                  ("her", [1, 0, 1], [1, 0, 1]), ("hergd", placeholder, [1, 0, 1])]:
        np.testing.assert_array_equal(hindsight.goal_input(goal, hp(method), jnp.bool_(False)), before)
        np.testing.assert_array_equal(hindsight.goal_input(goal, hp(method), jnp.bool_(True)), after)
    # before discovery HERGD still relabels with virtual goals, and its real goal input is the placeholder
    _, out = relabel_many(ring_of_episodes(), "hergd")
    g = np.asarray(out.goal[:, 0])
    assert set(np.unique(g[g < 0])) == {-1.0} and (g >= 0).mean() == pytest.approx(0.8, abs=0.01)
    # without HER nothing is relabelled
    _, out = relabel_many(ring_of_episodes(), "goal")
    np.testing.assert_array_equal(out.goal[:, 0], -7.0)


@pytest.mark.full
@pytest.mark.slow
def test_hergd_discovers_the_goal_in_training(tmp_path):
    """The training loop flips ``discovered`` once the agent reaches the target (tiny n: found quickly)."""
    from sles_jax import Grid, run_sweep

    grid = Grid(name="gd", description="", base={"n": 2, "episodes": 2, "steps_per_episode": 30,
                                                 "reward": "nonshaped", "hidden": (16, 16), "batch_size": 16},
                axes={"hindsight": ["hergd", "none"]}, seeds=1)
    res = run_sweep(grid, out=tmp_path / "gd", progress=False)
    assert res.curves["goal_discovered"].tolist() == [True, True]  # tracked for every agent, used by HERGD
    # target 11 (table seed 4) and one flip per episode from 00: the goal can never be reached
    assert bitflip.target_bits(2, 4, 2).tolist() == [1, 1]
    never = run_sweep(Grid(name="gd0", description="", base={**grid.base, "target_seed": 4, "steps_per_episode": 1,
                                                              "warmup_steps": 0, "batch_size": 2}, axes={"hindsight": ["hergd"]},
                           seeds=1), out=tmp_path / "gd0", progress=False)
    assert never.curves["goal_discovered"].tolist() == [False]


@pytest.mark.full
@pytest.mark.slow
def test_her_learns_random_goals_where_the_same_agent_without_relabelling_does_not(tmp_path):
    """The learning check of ``benchmarks/learning_her.py`` at CI size: 12 random bits, 1 000 episodes.

    The same agents (DDQN, goal input) with and without HER in one graph; HER must reach most random
    goals within n flips, the agent that only sees the goal must stay near zero (the HER paper's fig. 1).
    """
    from benchmarks.learning_her import METHODS, her_grid
    from sles_jax import run_sweep

    res = run_sweep(her_grid(12, 1000, 1, settings=[{"train_every": 4}]), out=tmp_path / "her", progress=False)
    final = res.curves["eval_solved"][:, -2:].mean(axis=(1, 2))  # last two tests, 100 random goals each
    her, plain = (final[[c.hindsight == m for c in res.configs]][0] for m in METHODS)
    assert her >= 0.8 and plain <= 0.1, (her, plain)


def ring_of_actors(actors=2, episodes=2, capacity=80):
    """A ring of ``episodes`` episodes of ``actors`` actors, step-major; next_obs of (episode e, step t, actor a)
    encodes 1000 a + 100 e + t."""
    ring = uniform.init(Transition(jnp.zeros(1), jnp.int32(0), jnp.float32(0), jnp.zeros(1), jnp.bool_(False),
                                   jnp.zeros(1), jnp.int32(0), virtual=jnp.bool_(False)), capacity)
    for e in range(episodes):
        for t in range(T):
            code = jnp.array([[1000.0 * a + 100 * e + t] for a in range(actors)])
            ring = uniform.add_many(ring, Transition(code - 1, jnp.zeros(actors, jnp.int32), jnp.full(actors, -1.0),
                                                     code, jnp.zeros(actors, bool), jnp.full((actors, 1), -7.0),
                                                     jnp.full(actors, t, jnp.int32), virtual=jnp.zeros(actors, bool)))
    return ring


@pytest.mark.slow
@pytest.mark.parametrize("actors", [1, 2])
def test_store_time_copies_take_future_goals_of_the_same_actor_and_episode(actors):
    k, ring = 4, ring_of_actors(actors)
    reward_fn = lambda o, a, o2, g: jnp.where(jnp.all(o2 == g), 1.0, -1.0)
    draws = []
    for seed in range(60):  # many episodes' worth of copies: the offsets' distribution
        c = hindsight.store_copies(ring, jax.random.PRNGKey(seed), k, T, actors, reward_fn)
        draws.append(c)
    c = jax.tree.map(lambda *x: np.concatenate([np.asarray(v) for v in x]), *draws)
    assert c.obs.shape == (60 * k * T * actors, 1) and c.virtual.all()
    own, goal = c.next_obs[:, 0], c.goal[:, 0]
    assert (own // 100 % 10 == 1).all()  # every copy is of the episode the ring ended with (episode 1)
    per = np.unique(own[: k * T * actors], return_counts=True)[1]
    assert (per == k).all()  # each of its transitions exactly k times
    assert (goal // 1000 == own // 1000).all() and (goal // 100 == own // 100).all()  # same actor, same episode
    assert (goal >= own).all()  # at or after
    offsets = (goal - own).astype(int)
    step = (own % 100).astype(int)
    assert (offsets <= T - 1 - step).all()
    # uniform over the rest of the episode: step 0's offsets against 1 / T each, a chi-square bound at 1e-4
    first = offsets[step == 0]
    counts = np.bincount(first, minlength=T)
    expected = len(first) / T
    assert ((counts - expected) ** 2 / expected).sum() < 33.7  # chi2(9) 0.9999 quantile
    np.testing.assert_array_equal(c.reward == 1.0, goal == own)  # rewards recomputed for the virtual goal
    # the goal shown: a virtual copy's own, a real transition's as goal_input (HERGD undiscovered: placeholder)
    batch = uniform.gather(ring, jnp.arange(3))._replace(virtual=jnp.array([True, False, False]),
                                                        goal=jnp.array([[5.0], [6.0], [7.0]]))
    np.testing.assert_array_equal(hindsight.shown_goal(batch, hp("hergd"), jnp.bool_(False))[:, 0], [5.0, -1, -1])


@pytest.mark.parametrize("prioritized", [False, True])
def test_blocks_of_copies_wrap_where_the_slots_end(prioritized):
    """An episode's steps, then its copies: in 40 slots, episodes of 10 steps and 20 copies -- the third
    episode's copies start at slot 30 and wrap to 0..9 -- against a NumPy ring."""
    from algorithms.replay import prioritized as per

    capacity, steps, copies = 40, 10, 20
    example = Transition(jnp.zeros(1), jnp.int32(0), jnp.float32(0), jnp.zeros(1), jnp.bool_(False))
    memory = per if prioritized else uniform
    state = memory.init(example, capacity)
    expected, pos, value = np.zeros(capacity), 0, 0.0

    def block(count):
        return Transition(jnp.arange(value + 1, value + 1 + count, dtype=jnp.float32)[:, None],
                          jnp.zeros(count, jnp.int32), jnp.zeros(count), jnp.zeros((count, 1)), jnp.zeros(count, bool))

    cfg = hp("none", replay="pprop") if prioritized else None
    for _ in range(4):
        for count, aligned in ((1, True),) * steps + ((copies, False),):
            state = memory.add_many(state, block(count), cfg, aligned=aligned)
            expected[(pos + np.arange(count)) % capacity] = value + 1 + np.arange(count)
            pos, value = (pos + count) % capacity, value + count
    ring = state.ring if prioritized else state
    np.testing.assert_array_equal(ring.data.obs[:, 0], expected)
    assert int(ring.pos) == pos and int(ring.size) == capacity
    if prioritized:  # every slot holds a priority, and the sum tree their weights (all at the max priority, 1)
        from algorithms.replay import sumtree

        np.testing.assert_allclose(float(sumtree.total(state.trees)), capacity)


@pytest.mark.full
def test_store_time_hergd_over_pprop_writes_k_copies_per_episode_in_the_loop():
    """Two training episodes of HERGD(PPROP) with her_store_k = 4: the memory holds each step five times, the
    copies' goals are achieved states of their episode, each copy has its own priority, and the losses are finite."""
    from sles_jax.engine import train
    from sles_jax.engine.config import group_configs, stack_hparams

    k, steps = 4, 20
    cfg = Config(n=3, episodes=2, steps_per_episode=steps, reward="nonshaped", hidden=(16, 16), batch_size=16,
                 warmup_steps=8, replay="pprop", hindsight="hergd", her_store_k=k)
    (static, _, configs), = group_configs([cfg])
    assert static.slots == 2 * steps * (k + 1)
    run = train.make_train(static)
    hp = jax.tree.map(jnp.asarray, stack_hparams(configs))
    carry = run.init(hp, jax.vmap(jax.random.PRNGKey)(hp.seed))
    for _ in range(2):
        carry, metrics = run.chunk(carry, hp)
        assert np.isfinite(np.asarray(metrics["loss"])).all()
    state = jax.tree.map(lambda x: np.asarray(x[0]), carry.agents.replay.ring)
    ring = state.data
    assert int(state.size) == 2 * steps * (k + 1) and ring.virtual.sum() == 2 * steps * k
    episode_two = slice(steps * (k + 1), steps * (k + 2))  # the second episode's own steps, then its copies
    assert not ring.virtual[episode_two].any()
    achieved = {tuple(o) for o in ring.next_obs[episode_two]}
    copies = ring.virtual & (np.arange(len(ring.virtual)) >= steps * (k + 2))
    assert copies.sum() == steps * k and all(tuple(g) in achieved for g in ring.goal[copies])
    assert (np.asarray(carry.agents.replay.priority[0]) > 0).all()  # every slot, copies too, its own priority


def test_store_time_relabelling_needs_her_and_room():
    from sles_jax.engine.config import ConfigError, group_configs

    with pytest.raises(ConfigError, match="invalid her_store_k 4: it relabels at store time, so it needs hindsight"):
        group_configs([Config(hindsight="none", her_store_k=4)])
    with pytest.raises(ConfigError, match=r"invalid her_store_k 4: an episode and its copies, .* must fit"):
        group_configs([Config(hindsight="her", her_store_k=4, capacity=500, steps_per_episode=200)])
