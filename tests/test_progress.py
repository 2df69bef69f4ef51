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


def offline_wandb(monkeypatch, home):
    """W&B offline, its own files (settings, caches) under ``home``."""
    for var in ("WANDB_DIR", "WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR", "WANDB_ARTIFACT_DIR"):
        monkeypatch.setenv(var, str(home / var))
    monkeypatch.setenv("WANDB_MODE", "offline")


@pytest.fixture(scope="module")
def res(tmp_path_factory):
    """A tiny sweep logged to TensorBoard and (where wandb is installed) W&B offline too."""
    import importlib.util

    pytest.importorskip("tensorboardX")
    wandb = "sles-test" if importlib.util.find_spec("wandb") else None
    with pytest.MonkeyPatch.context() as monkeypatch:
        offline_wandb(monkeypatch, tmp_path_factory.mktemp("wandb-home"))
        return sweep(tmp_path_factory.mktemp("progress"), tensorboard=True, wandb=wandb)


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


def test_tensorboard_without_tensorboardx_is_refused_before_writing(tmp_path, hide_module):
    hide_module("tensorboardX")
    from sles_jax import ConfigError

    with pytest.raises(ConfigError, match=r"--tensorboard needs tensorboardX: pip install 'sles-jax\[tensorboard\]'"):
        sweep(tmp_path, tensorboard=True)
    assert not (tmp_path / "p").exists()


def read_wandb(path):
    """The records of an offline W&B run's ``.wandb`` file (its LevelDB-log framing read by hand: a 7-byte file
    header, then records of a 7-byte header, CRC, length and kind, in blocks of 32 KiB)."""
    from wandb.proto import wandb_internal_pb2

    data, records, pending, at = path.read_bytes(), [], b"", 7
    assert data[:4] == b":W&B", data[:7]
    while at + 7 <= len(data):
        if 32768 - at % 32768 < 7:  # a block's tail too short for a header is padding
            at += 32768 - at % 32768
            continue
        _, length, kind = struct.unpack_from("<IHB", data, at)
        pending += data[at + 7: at + 7 + length]
        at += 7 + length
        if kind in (1, 4):  # a record whole, or its last fragment
            records.append(wandb_internal_pb2.Record.FromString(pending))
            pending = b""
    return records


def wandb_run(directory):
    """An offline run's run record and its history: {step: {metric: value}}."""
    import json

    [path] = directory.glob("run-*.wandb")
    records = read_wandb(path)
    [run] = [r.run for r in records if r.WhichOneof("record_type") == "run"]
    history = {}
    for r in records:
        if r.WhichOneof("record_type") == "history":
            items = {"/".join(i.nested_key) or i.key: json.loads(i.value_json) for i in r.history.item}
            history[r.history.step.num] = {k: v for k, v in items.items() if not k.startswith("_")}
    return run, history


def wandb_runs(run_dir):
    """Each offline run under ``run_dir/wandb/`` by its name: (run record, history)."""
    runs = {}
    for directory in sorted((run_dir / "wandb").glob("offline-run-*")):
        run, history = wandb_run(directory)
        assert run.display_name not in runs, f"two runs named {run.display_name}"
        runs[run.display_name] = (run, history)
    return runs


@pytest.mark.slow
def test_wandb_offline_has_a_run_per_agent_with_its_progress_rows(res):
    """--wandb PROJECT without network: an offline W&B run per series under RUN_DIR/wandb/, named and
    configured as its agent, its history the agent's progress.csv rows (and curves), steps = episodes."""
    import json

    pytest.importorskip("wandb")
    rows = read_csv(res.run_dir / "progress.csv")
    runs = wandb_runs(res.run_dir)
    names = {f"agent={i},batch_size={c.batch_size},seed={c.seed}": i for i, c in enumerate(res.configs)}
    assert sorted(runs) == sorted(names)  # one run per agent, no more
    started = json.loads((res.run_dir / "config.json").read_text())["started"]
    for name, i in names.items():
        run, history = runs[name]
        config = {u.key: json.loads(u.value_json) for u in run.config.update}
        assert (run.project, run.run_group, run.run_id) == ("sles-test", res.run_dir.name,
                                                            progress.wandb_run_id(res.run_dir, started, name))
        assert (config["agent"], config["batch_size"], config["seed"]) == (i, res.configs[i].batch_size,
                                                                           res.configs[i].seed)
        assert config["lr"] == res.configs[i].lr and config["grid"] == "p"
        mine = [r for r in rows if r["agent"] == str(i)]
        assert sorted(history) == [int(r["episode"]) for r in mine] == [1, 2, 3, 4]
        for r in mine:
            e, logged = int(r["episode"]), history[int(r["episode"])]
            assert set(logged) == ({"train_return", "loss", "eval_return", "eval_solved"} if e % 2 == 0
                                   else {"train_return", "loss"})  # the greedy test after even episodes only
            for k, v in logged.items():
                assert v == pytest.approx(number(r[k]), rel=1e-5, abs=1e-12)  # the csv keeps 6 digits
            assert logged["train_return"] == pytest.approx(res.curves["train_return"][i, e - 1], rel=1e-6)
    # the agents' histories differ, so a run logged under another's name would fail the comparison above
    assert len({tuple(h[1].values()) for _, h in runs.values()}) == len(runs)


def test_wandb_offline_has_a_run_per_method_past_per_agent(tmp_path, monkeypatch):
    """Past PER_AGENT agents a W&B run is a grid point (its seeds' means), as a progress.csv row is."""
    from types import SimpleNamespace

    from sles_jax.engine.config import Config

    pytest.importorskip("wandb")
    offline_wandb(monkeypatch, tmp_path / "wandb-home")
    monkeypatch.setattr(progress, "PER_AGENT", 3)
    configs = [Config(batch_size=b, seed=s) for b in (8, 16) for s in range(2)]
    static = SimpleNamespace(eval_every=2, steps_per_episode=10, warmup_steps=4, train_every=3, actors=1)
    graph = SimpleNamespace(index=0, agents=list(range(4)), static=static)
    log = progress.ProgressLog(tmp_path, ["batch_size", "seed"], configs, [graph],
                               progress.sinks(tmp_path, {"grid": "g", "started": "now"}, wandb="sles-test"))
    rng = np.random.default_rng(0)
    for chunk in (1, 2):
        log.chunk(graph, chunk, 2 * chunk - 1, {
            "train_return": rng.normal(size=(2, 4)), "loss": rng.random((2, 4)),
            "eval_return": rng.normal(size=(2, 4, 3)), "eval_solved": rng.random((2, 4, 3)) < 0.5,
            "diverged": np.zeros((2, 4), bool)})
    log.close()
    rows, runs = read_csv(tmp_path / "progress.csv"), wandb_runs(tmp_path)
    assert sorted(runs) == ["batch_size=16", "batch_size=8"]
    for name, (run, history) in runs.items():
        mine = [r for r in rows if f"batch_size={r['batch_size']}" == name]
        assert sorted(history) == [int(r["episode"]) for r in mine] == [1, 2, 3, 4]
        for r in mine:
            logged = history[int(r["episode"])]
            assert set(logged) == {k for k in progress.METRICS if r[k] != ""}
            assert all(v == pytest.approx(number(r[k]), rel=1e-5) for k, v in logged.items())
        config = {u.key: u.value_json for u in run.config.update}
        assert "seed" not in config and config["batch_size"] == name.split("=")[1]  # the seeds differ


def test_wandb_sink_mode_resume_and_failure(tmp_path, monkeypatch, capsys):
    """Offline without an API key (one line says how to sync), a resumed W&B run skips the steps it has, a
    failed sweep finishes its runs with exit code 1, and only process 0 logs."""
    from types import SimpleNamespace

    logged, finished, inits = [], [], []

    class Run:
        def __init__(self, **kw):
            self.name, self.resumed, self.step, self.url = kw["name"], kw["name"] == "agent=1", 3, "url"
            inits.append(kw)

        def log(self, values, step):
            logged.append((self.name, step, values))

        def finish(self, exit_code=0):
            finished.append((self.name, exit_code))

    fake = SimpleNamespace(init=lambda **kw: Run(**kw), Settings=lambda **kw: kw,
                           errors=SimpleNamespace(Error=type("Error", (Exception,), {})))
    monkeypatch.setattr(progress, "wandb_module", lambda: fake)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("NETRC", str(tmp_path / "no-netrc"))
    sink = progress.WandbSink(tmp_path, "proj", {"grid": "g", "started": "2026-01-01T00:00:00"})
    assert sink.mode == "offline"
    assert capsys.readouterr().err == (f"wandb: logging offline to {tmp_path / 'wandb'} (no network or no API key; "
                                       f"WANDB_MODE overrides); upload with: wandb sync "
                                       f"{tmp_path / 'wandb' / 'offline-run-*'}\n")
    a0, a1 = (progress.Series(f"agent={i}", 0, {"agent": i}, {"lr": 0.1}) for i in (0, 1))
    for e in (1, 2, 3, 4):
        for s in (a0, a1):
            sink.log(s, e, {"loss": float(e)})
    assert [(n, e) for n, e, _ in logged] == [("agent=0", 1), ("agent=0", 2), ("agent=0", 3), ("agent=1", 3),
                                             ("agent=0", 4), ("agent=1", 4)]  # agent=1 resumed with steps 1, 2
    assert [kw["id"] for kw in inits] == [progress.wandb_run_id(tmp_path, "2026-01-01T00:00:00", n)
                                          for n in ("agent=0", "agent=1")]
    assert len(set(kw["id"] for kw in inits)) == 2 and inits[0]["config"]["lr"] == 0.1
    assert [kw["settings"]["x_disable_stats"] for kw in inits] == [False, True]  # system metrics once
    log = progress.ProgressLog(tmp_path, [], [], [], [sink])
    log.close(failed=True)
    log.close()
    assert finished == [("agent=0", 1), ("agent=1", 1)]
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert progress.wandb_mode() == "disabled"
    monkeypatch.setattr(progress.jax, "process_index", lambda: 1)
    assert progress.sinks(tmp_path, {}, wandb="proj") == []


def test_wandb_without_wandb_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    import builtins

    from one_line import assert_one_line_error
    from sles_jax.sweep import main

    real = builtins.__import__

    def no_wandb(name, *args, **kw):
        if name == "wandb" or name.startswith("wandb."):
            raise ImportError(name)
        return real(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_wandb)
    out = tmp_path / "run"
    assert main(["--grid", "batch_sizes", "--wandb", "proj", "--out", str(out), "--no-progress"]) == 2
    assert_one_line_error(capsys.readouterr().err, "--wandb needs wandb: pip install 'sles-jax[wandb]'")
    assert not out.exists()
