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


def relabel_many(ring, method, count=20000, k=4, discovered=False):
    key = jax.random.PRNGKey(0)
    _, idx, _ = uniform.sample(ring, jax.random.fold_in(key, 9), count)
    batch = uniform.gather(ring, idx)
    reward_fn = lambda o, a, o2, g: jnp.where(jnp.all(o2 == g), 1.0, -1.0)
    out = hindsight.relabel(ring, batch, idx, key, hp(method, her_k=k), jnp.bool_(discovered), reward_fn, T)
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
    out = hindsight.relabel(ring, batch, idx, jax.random.PRNGKey(1), hp("her"), jnp.bool_(False),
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
