"""A sweep's graphs fused into one executable give every agent exactly what its graph alone gives."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sles_jax.engine.config import Config, group_configs, stack_hparams
from sles_jax.engine.fuse import TRACE_COUNT, fuse
from sles_jax.engine.train import make_train

SMALL = {"warmup_steps": 8, "batch_size": 16, "hidden": (16, 16)}


def mixed_graphs():
    """DDQN on bit-flip for 3 episodes of 20 steps, DDPG on the pendulum for 2 of 30 (other schedules)."""
    cfgs = [Config(env="bitflip", algorithm="ddqn", n=5, episodes=3, steps_per_episode=20, seed=s, **SMALL)
            for s in range(2)]
    cfgs += [Config(env="pendulum", algorithm="ddpg", episodes=2, steps_per_episode=30, eval_every=2, seed=s, **SMALL)
             for s in range(2)]
    groups = group_configs(cfgs)
    assert [len(idx) for _, idx, _ in groups] == [2, 2]
    trains = [make_train(static) for static, _, _ in groups]
    hps = tuple(stack_hparams(configs) for _, _, configs in groups)
    keys = [jax.vmap(jax.random.PRNGKey)(jnp.array([c.seed for c in configs], jnp.uint32)) for _, _, configs in groups]
    return groups, trains, hps, keys


def same(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def test_fused_graphs_equal_separate_graphs_bitwise():
    groups, trains, hps, keys = mixed_graphs()
    alone = []
    for train, (static, _, _), hp, key in zip(trains, groups, hps, keys):
        carry, metrics = train.init(hp, key), []
        for _ in range(static.num_chunks):
            carry, m = train.chunk(carry, hp)
            metrics.append(m)
        alone.append((carry, metrics))
    traces = TRACE_COUNT["fused"]
    fused = fuse(trains, [static.num_chunks for static, _, _ in groups])
    assert fused.num_chunks == (3, 2)
    carries = tuple(train.init(hp, key) for train, hp, key in zip(trains, hps, keys))
    metrics = [[], []]
    for c in range(max(fused.num_chunks)):
        carries, out = fused.chunk(carries, hps, jnp.int32(c))
        for g, m in enumerate(out):
            if c < fused.num_chunks[g]:
                metrics[g].append(m)
            else:  # a finished graph idles: nothing computed, its carry passes through
                assert bool(jnp.all(jnp.isnan(m["train_return"])))
    assert TRACE_COUNT["fused"] - traces == 1  # one executable for both graphs
    for g in range(2):
        assert same(carries[g], alone[g][0])
        assert len(metrics[g]) == len(alone[g][1]) and all(same(a, b) for a, b in zip(metrics[g], alone[g][1]))


@pytest.mark.full
@pytest.mark.slow
def test_every_named_grid_fuses_into_one_executable_on_an_80_gib_card(monkeypatch):
    """The thesis's grids at full size: their graphs fit one 80 GiB accelerator together, so each runs as one
    executable; on a card with room for either rover graph but not both, they run apart, saying why."""
    import sweeps
    from sles_jax.engine import memory, runner, tasks
    from sles_jax.engine.grid import expand
    from sles_jax.engine.placement import Placement

    placement = Placement()

    def estimates(name):
        grid = sweeps.get(name)
        task = tasks.get(grid.task)
        grid = task.prepare(grid, {}) if task.prepare else grid
        graphs = [runner.prepare(g, static, idx, cs, placement)
                  for g, (static, idx, cs) in enumerate(group_configs(expand(grid)))]
        return [runner.estimate(g) for g in graphs]

    def plan(name):
        return memory.plan(estimates(name), placement.devices, 1, 1)

    import sles_jax.thesis  # noqa: F401  (the protocol task's n axis)

    monkeypatch.setattr(memory, "available", lambda device: (80 * memory.GiB, "an 80 GiB card"))
    trained = [n for n in sweeps.names() if not tasks.get(sweeps.get(n).task).run]
    assert {"pendulum_shaped", "bitflip_nonshaped", "rover"} <= set(trained)
    for name in trained:
        batches, _ = plan(name)
        assert len(batches) == 1, name
    need = [e.total for e in estimates("rover_quick")]
    between = (max(need) + sum(need)) // 2  # room for either graph, not for both
    monkeypatch.setattr(memory, "available", lambda device: (between, "a small card"))
    batches, line = plan("rover_quick")
    assert batches == [[0], [1]] and "run one after another: together they need" in line


def test_fusing_is_the_cpus_default_and_not_a_gpus():
    """The rule (engine/sweep.py: fuse_by_default): one executable on the CPU, where it saves compilations at
    the same training time; graphs apart on a GPU, where the one measurement compiled slower fused."""
    from types import SimpleNamespace

    from sles_jax.engine.sweep import fuse_by_default

    assert fuse_by_default([SimpleNamespace(platform="cpu")]) is True
    assert fuse_by_default([SimpleNamespace(platform="gpu")]) is False
