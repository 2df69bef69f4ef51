"""Starting a sweep from another run's trained networks (``--init-from RUN_DIR``, ``engine/warm.py``)."""
import json

import jax
import numpy as np
import pytest

from algorithms.learner import warm_start
from sles_jax import Grid, run_sweep
from sles_jax.engine import train, warm
from sles_jax.engine.config import Config, ConfigError, group_configs, stack_hparams

TINY = {"n": 4, "episodes": 3, "steps_per_episode": 20, "warmup_steps": 8, "hidden": (16, 16), "batch_size": 16}


def sweep(tmp_path, name, seeds=2, **base):
    return run_sweep(Grid(name=name, description="test", base={**TINY, **base}, seeds=seeds), out=tmp_path / name,
                     progress=False)


def params_of(run_dir, i):
    with np.load(run_dir / "params" / f"agent_{i:05d}.npz") as f:
        return {k: f[k] for k in f.files}


def learner_state(seed, **kw):
    cfg = Config(**{"env": "pendulum", "max_torque": 2.0, "episodes": 1, "steps_per_episode": 5, "hidden": (8, 8), "batch_size": 4,
                    **kw}).replace(seed=seed)
    (static, _, configs), = group_configs([cfg])
    keys = jax.random.PRNGKey(seed)[None]
    return jax.tree.map(lambda x: x[0], train.make_train(static).init(stack_hparams(configs), keys).agents.learner)


def leaves_equal(a, b):
    return jax.tree.structure(a) == jax.tree.structure(b) and all(
        np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.parametrize("algorithm", ["ddqn", "ddpg", "td3", "sac", "ppo"])
def test_warm_start_takes_the_networks_copies_them_into_the_targets_and_keeps_fresh_optimisers(algorithm):
    kw = {"algorithm": algorithm, **({"env": "bitflip", "n": 4} if algorithm == "ddqn" else {})}
    fresh, trained = learner_state(0, **kw), learner_state(1, **kw)
    assert not leaves_equal(fresh.params, trained.params)  # two seeds: different networks to tell apart
    warm = warm_start(fresh, trained.params)
    assert leaves_equal(warm.params, trained.params)
    if hasattr(fresh, "target"):  # every target network is a copy of its online one, none left from ``fresh``
        kept = trained.params if algorithm != "sac" else {"critic": trained.params["critic"]}
        assert leaves_equal(warm.target, kept)
    for name in fresh._fields:
        if name not in ("params", "target"):  # optimiser moments, counters, SAC's temperature: as initialised
            assert leaves_equal(getattr(warm, name), getattr(fresh, name)), name


def fake_run(path, seeds):
    """A finished run's files as far as ``Source.of_run`` reads them (no training needed)."""
    path.mkdir()
    (path / "config.json").write_text(json.dumps({"grid": "g", "agents": [{"seed": s} for s in seeds], "graphs": []}))
    (path / "summary.csv").write_text("agent\n")
    return path


def test_each_agent_starts_from_the_source_agent_of_its_index_its_seed_or_the_only_one(tmp_path):
    configs = [Config(seed=s, lr=lr) for lr in (1e-3, 1e-4) for s in (0, 1, 2)]  # a grid over 3 seeds
    assert warm.Source.of_run(fake_run(tmp_path / "one", [7]), configs).of == (0,) * 6
    assert warm.Source.of_run(fake_run(tmp_path / "six", [5] * 6), configs).of == tuple(range(6))
    assert warm.Source.of_run(fake_run(tmp_path / "seeds", [2, 0, 1]), configs).of == (1, 2, 0, 1, 2, 0)
    for name, seeds in (("missing", [0, 1, 3]), ("twice", [0, 0, 1, 2])):
        with pytest.raises(ConfigError, match="it trained .* agents and this sweep has 6: .* or of one agent per seed"):
            warm.Source.of_run(fake_run(tmp_path / name, seeds), configs)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return sweep(tmp_path_factory.mktemp("warm"), "source")


@pytest.mark.slow
def test_init_from_starts_every_agent_from_the_networks_it_names(source, tmp_path):
    # a grid of settings over the source's seeds, no gradient step (warm-up longer than the run): each agent
    # ends with exactly the networks it started from, its seed's in the source
    grid = run_sweep(Grid(name="grid", description="test", base={**TINY, "warmup_steps": 10_000},
                          axes={"lr": [1e-3, 1e-4, 3e-5]}, seeds=2), out=tmp_path / "grid", progress=False,
                     init_from=source.run_dir)
    a, b = params_of(source.run_dir, 0), params_of(source.run_dir, 1)
    assert not all(np.array_equal(a[k], b[k]) for k in a)  # two seeds: different networks to tell apart
    for i, c in enumerate(grid.configs):
        want, got = params_of(source.run_dir, c.seed), params_of(grid.run_dir, i)
        assert want.keys() == got.keys() and all(np.array_equal(want[k], got[k]) for k in want)
    meta = json.loads((grid.run_dir / "config.json").read_text())
    assert meta["init_from"] == {"run": str(source.run_dir), "agents": [c.seed for c in grid.configs]}


@pytest.mark.slow
def test_init_from_refuses_what_cannot_start_the_sweep_before_writing_anything(source, tmp_path):
    cases = {  # (the sweep's base, seeds) -> what the one-line error names
        "shapes": ({"hidden": (16, 8)}, 2, r"agent 0's \S+ is \(16,\) there and \(8,\) in this sweep's learner"),
        "agents": ({}, 3, "it trained 2 agents and this sweep has 3: .* or of one agent per seed of this sweep"),
    }
    for name, (base, seeds, says) in cases.items():
        with pytest.raises(ConfigError, match=r"invalid --init-from .*" + says):
            run_sweep(Grid(name=name, description="test", base={**TINY, **base}, seeds=seeds), out=tmp_path / name,
                      progress=False, init_from=source.run_dir)
        assert not (tmp_path / name).exists()
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    (unfinished / "config.json").write_text((source.run_dir / "config.json").read_text())
    with pytest.raises(ConfigError, match="the run has not finished"):
        run_sweep(Grid(name="u", description="test", base=TINY, seeds=2), out=tmp_path / "u", progress=False,
                  init_from=unfinished)
    with pytest.raises(ConfigError, match="not a run directory"):
        run_sweep(Grid(name="n", description="test", base=TINY, seeds=2), out=tmp_path / "n", progress=False,
                  init_from=tmp_path / "missing")


@pytest.mark.full
@pytest.mark.slow
def test_a_kinematic_rover_policy_starts_an_mjx_sweep_of_two_agents_on_two_devices(tmp_path):
    """The use it is for (sweeps/rover_mjx.py): networks trained on the planar model go on in MJX.  Two agents
    on the 2-core CPU's two devices, several chunks, a checkpoint after each: MJX's empty state arrays come
    back from each call placed as the next call takes them, and checkpoints leave them out (Orbax cannot
    save them)."""
    rover = {"env": "rover", "rover_agent": "simple", "algorithm": "ddpg", "hidden": (8, 8), "batch_size": 4,
             "episodes": 3, "steps_per_episode": 4, "chunk_episodes": 1, "eval_every": 3, "eval_episodes": 1}
    source = run_sweep(Grid(name="kinematic", description="test", base=rover, seeds=2), out=tmp_path / "kinematic",
                       progress=False)
    mjx = run_sweep(Grid(name="mjx", description="test", seeds=2,
                         base={**rover, "rover_backend": "mjx", "warmup_steps": 10_000}),
                    out=tmp_path / "mjx", progress=False, init_from=source.run_dir, checkpoint_every=0)
    assert json.loads((mjx.run_dir / "config.json").read_text())["devices"] == 2
    for i in range(2):
        a, b = params_of(source.run_dir, i), params_of(mjx.run_dir, i)
        assert all(np.array_equal(a[k], b[k]) for k in a)
