"""Live progress on disk: progress.csv per chunk (per agent, or per method), and TensorBoard event files."""
import struct

import numpy as np
import pytest

from sles_jax import Grid, run_sweep
from sles_jax.engine import progress
from sles_jax.engine.results import read_csv

TINY = {"n": 4, "episodes": 4, "steps_per_episode": 20, "warmup_steps": 8, "hidden": (16, 16), "eval_every": 2,
        "chunk_episodes": 2}


def sweep(tmp_path, **kw):
    grid = Grid(name="p", description="", base=TINY, axes={"batch_size": [8, 16]}, seeds=2)
    return run_sweep(grid, out=tmp_path / "p", progress=False, checkpoint_every=None, **kw)


@pytest.fixture(scope="module")
def res(tmp_path_factory):
    pytest.importorskip("tensorboardX")
    return sweep(tmp_path_factory.mktemp("progress"), tensorboard=True)


def number(cell: str) -> float:
    return float(cell) if cell != "" else np.nan


@pytest.mark.slow
def test_progress_rows_per_agent_match_the_curves(res):
    rows = read_csv(res.run_dir / "progress.csv")
    assert len(rows) == 4 * 4 and list(rows[0])[:8] == ["chunk", "graph", "episode", "agent", "batch_size", "seed",
                                                         "agents", "diverged"]
    for r in rows:
        i, e = int(r["agent"]), int(r["episode"])
        assert int(r["chunk"]) == (e + 1) // 2  # two episodes per chunk
        assert number(r["train_return"]) == pytest.approx(res.curves["train_return"][i, e - 1], rel=1e-5)
        if e % 2:
            assert r["eval_return"] == "" and r["eval_solved"] == ""  # no greedy test after odd episodes
        else:
            k = list(res.curves["eval_episode"][i]).index(e)
            assert number(r["eval_return"]) == pytest.approx(res.curves["eval_return"][i, k].mean(), rel=1e-5)
            assert number(r["eval_solved"]) == res.curves["eval_solved"][i, k].mean()


def test_many_agents_are_logged_per_method(tmp_path, monkeypatch):
    """Past PER_AGENT agents a row is a grid point: its seeds' mean (NaN-free), their count, diverged ones."""
    from types import SimpleNamespace

    from sles_jax.engine.config import Config

    monkeypatch.setattr(progress, "PER_AGENT", 3)
    configs = [Config(batch_size=b, seed=s, updates_per_step=1 + s) for b in (8, 16, 32) for s in range(2)]
    static = SimpleNamespace(eval_every=1, steps_per_episode=10, warmup_steps=4, train_every=3, actors=2)
    graph = SimpleNamespace(index=0, agents=list(range(6)), static=static)
    log = progress.ProgressLog(tmp_path, ["batch_size", "seed"], configs, [graph])
    rng = np.random.default_rng(0)
    metrics = {"train_return": rng.normal(size=(2, 8)), "loss": rng.random((2, 8)),
               "eval_return": rng.normal(size=(2, 8, 3)), "eval_solved": rng.random((2, 8, 3)) < 0.5,
               "diverged": np.zeros((2, 8), bool)}  # two episodes, 6 agents padded to 8
    metrics["train_return"][1, 1] = np.nan  # agent 1 diverged in episode 2
    metrics["diverged"][1, 1] = True
    log.chunk(graph, 1, 1, metrics)
    rows = read_csv(tmp_path / "progress.csv")
    assert "agent" not in rows[0] and "seed" not in rows[0] and len(rows) == 2 * 3
    for r in rows:
        e, first = int(r["episode"]) - 1, [8, 16, 32].index(int(r["batch_size"])) * 2
        seeds = [first, first + 1]
        finite = [x for x in metrics["train_return"][e, seeds] if np.isfinite(x)]
        assert r["agents"] == "2" and int(r["diverged"]) == int(metrics["diverged"][e, seeds].sum())
        assert number(r["train_return"]) == pytest.approx(sum(finite) / len(finite), rel=1e-5)
        assert number(r["eval_solved"]) == pytest.approx(metrics["eval_solved"][e, seeds].mean(), rel=1e-5)
        # through episode e + 1: 10 (e + 1) vector steps of 2 actors; learning at steps 4, 7, 10, ... (warm-up 4,
        # every 3rd), 1 and 2 gradient steps each for seeds 0 and 1: 1.5 on average
        assert int(r["env_steps"]) == 20 * (e + 1)
        assert number(r["learner_steps"]) == pytest.approx(1.5 * len(range(4, 10 * (e + 1), 3)))


def read_events(path):
    """Scalars of a TensorBoard event file: {tag: [(step, value)]} (TFRecord framing read by hand)."""
    from tensorboardX.proto import event_pb2

    data, out, at = path.read_bytes(), {}, 0
    while at < len(data):
        (length,) = struct.unpack_from("<Q", data, at)
        event = event_pb2.Event.FromString(data[at + 12: at + 12 + length])
        at += 12 + length + 4  # length, its CRC, the record, its CRC
        for v in event.summary.value:
            out.setdefault(v.tag, []).append((event.step, v.simple_value))
    return out


@pytest.mark.slow
def test_tensorboard_has_the_progress_rows(res):
    rows = read_csv(res.run_dir / "progress.csv")
    runs = sorted(p.name for p in (res.run_dir / "tensorboard").iterdir())
    assert runs == sorted(f"agent={i},batch_size={c.batch_size},seed={c.seed}" for i, c in enumerate(res.configs))
    for i, c in enumerate(res.configs):
        [events] = list((res.run_dir / "tensorboard" / f"agent={i},batch_size={c.batch_size},seed={c.seed}").iterdir())
        scalars = read_events(events)
        mine = [r for r in rows if r["agent"] == str(i)]
        assert scalars["train_return"] == [(int(r["episode"]), pytest.approx(number(r["train_return"]), rel=1e-5))
                                           for r in mine]
        assert [s for s, _ in scalars["eval_return"]] == [2, 4]


def test_tensorboard_without_tensorboardx_is_refused_before_writing(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_tensorboardx(name, *args, **kw):
        if name.startswith("tensorboardX"):
            raise ImportError(name)
        return real(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_tensorboardx)
    from sles_jax import ConfigError

    with pytest.raises(ConfigError, match=r"--tensorboard needs tensorboardX: pip install 'sles-jax\[tensorboard\]'"):
        sweep(tmp_path, tensorboard=True)
    assert not (tmp_path / "p").exists()
