"""Several processes, one sweep (issue 28): real local processes on the CPU, as the README launches them."""
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sles_jax.engine import distributed
from sles_jax.engine.config import ConfigError
from one_line import assert_one_line_error

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--grid", "defaults", "--set", "env=pendulum", "--set", "algorithm=ddpg", "--set", "episodes=2",
         "--set", "steps_per_episode=40", "--set", "warmup_steps=16", "--set", "hidden=16,16", "--seeds", "4",
         "--no-progress"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(args, devices: int, extra_env=None):
    env = {**os.environ, "SLES_CPU_DEVICES": str(devices), "PYTHONPATH": str(ROOT), **(extra_env or {})}
    return subprocess.Popen([sys.executable, "-m", "sles_jax.sweep", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def saved(run: Path) -> list:
    """The run's finished checkpoints (Orbax's in-progress ones are ``N.orbax-checkpoint-tmp-*``)."""
    return [p for p in (run / "checkpoints").glob("*") if p.name.isdigit()]


def summary(run_dir: Path) -> list[dict]:
    with open(run_dir / "summary.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.full
@pytest.mark.slow
def test_pbt_across_two_processes_exchanges_what_one_process_would(tmp_path):
    """The population's exchange is a collective over the global agent axis: the lineage (every copy and
    perturbation) and the re-tested scores of 2 processes x 1 device are those of 1 process x 2 devices."""
    search = ["--grid", "search_pendulum_ddpg", "--method", "pbt", "--agents", "4", "--interval", "1",
              "--set", "episodes=3", "--set", "steps_per_episode=48", "--set", "warmup_steps=16", "--set", "eval_every=1",
              "--no-progress"]

    def run(args, devices):
        env = {**os.environ, "SLES_CPU_DEVICES": str(devices), "PYTHONPATH": str(ROOT)}
        return subprocess.Popen([sys.executable, "-m", "sles_jax.search", *search, *args], cwd=ROOT, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    port = free_port()
    procs = [run(["--out", str(tmp_path / "one")], 2)] + [
        run(["--out", str(tmp_path / "two"), "--distributed", "--coordinator", f"127.0.0.1:{port}",
             "--num-processes", "2", "--process-id", str(i)], 1) for i in range(2)]
    for p in procs:
        assert p.wait(timeout=300) == 0, p.stderr.read()
    assert (tmp_path / "one" / "lineage.csv").read_text() == (tmp_path / "two" / "lineage.csv").read_text()
    timing = {"compile_s", "wall_time_s"}
    one, two = summary(tmp_path / "one"), summary(tmp_path / "two")
    assert [{k: v for k, v in r.items() if k not in timing} for r in one] == \
        [{k: v for k, v in r.items() if k not in timing} for r in two]


@pytest.mark.full
@pytest.mark.slow
def test_two_processes_stop_together_resume_and_give_what_one_process_gives(tmp_path):
    """2 processes x 1 CPU device (process 0 told by the flags, process 1 by the environment variables: both
    ways the README gives) against 1 process x 2 devices, the same two-device program per agent.  SIGTERM
    reaches process 1 only: both stop after the same chunk with one checkpoint (exit 130); a resume in one
    process is refused in one line; both resume, and the results are the one-process run's (returns exactly,
    losses within 1e-5), written by process 0."""
    longer = [*SMALL, "--set", "episodes=60", "--set", "steps_per_episode=20", "--checkpoint-every", "0"]
    one = launch([*longer, "--out", str(tmp_path / "one")], devices=2)
    port, run = free_port(), tmp_path / "two"
    dist = lambda i, p: ["--distributed", "--coordinator", f"127.0.0.1:{p}", "--num-processes", "2",
                         "--process-id", str(i)]
    env = {"JAX_COORDINATOR_ADDRESS": f"127.0.0.1:{port}", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "1"}
    procs = [launch([*longer, "--out", str(run), *dist(0, port)], devices=1),
             launch([*longer, "--out", str(run), "--distributed"], devices=1, extra_env=env)]
    deadline = time.monotonic() + 240
    while not saved(run) and time.monotonic() < deadline:
        time.sleep(0.2)
    procs[1].send_signal(signal.SIGTERM)
    codes = [p.wait(timeout=300) for p in procs]
    assert codes == [130, 130], [p.stderr.read() for p in procs]
    assert not (run / "summary.csv").exists()
    alone = launch(["--resume", str(run), "--no-progress"], devices=2)
    _, err = alone.communicate(timeout=120)
    assert alone.returncode == 2
    assert_one_line_error(err, "ran in 2 process(es): resume it in as many (this is 1;")
    port = free_port()
    again = [launch(["--resume", str(run), "--no-progress", *dist(i, port)], devices=1) for i in range(2)]
    for p in (one, *again):
        assert p.wait(timeout=300) == 0, p.stderr.read()
    ones, twos = summary(tmp_path / "one"), summary(run)
    assert len(twos) == 4
    for a, b in zip(ones, twos):
        for key in ("seed", "final_return", "best_return", "train_return", "status"):
            assert a[key] == b[key], (key, a, b)
        np.testing.assert_allclose(float(a["loss"]), float(b["loss"]), rtol=1e-5)
    assert (run / "curves.npz").exists()


@pytest.mark.slow
@pytest.mark.parametrize("count", [2, pytest.param(4, marks=pytest.mark.full)])
def test_n_processes_give_what_one_process_of_n_devices_gives(tmp_path, count):
    """N processes x 1 CPU device against 1 process x N devices: as many agents per device either way, so the
    same program per agent; returns and flags exactly, losses within 1e-5; process 0 alone writes the results."""
    port = free_port()
    procs = [launch([*SMALL, "--out", str(tmp_path / "one")], devices=count)] + [
        launch([*SMALL, "--out", str(tmp_path / "many"), "--distributed", "--coordinator", f"127.0.0.1:{port}",
                "--num-processes", str(count), "--process-id", str(i)], devices=1) for i in range(count)]
    for p in procs:
        assert p.wait(timeout=300) == 0, p.stderr.read()
    one, four = summary(tmp_path / "one"), summary(tmp_path / "many")
    assert len(one) == len(four) == 4
    for a, b in zip(one, four):
        for key in ("seed", "final_return", "best_return", "final_solved", "train_return", "status"):
            assert a[key] == b[key], (key, a, b)
        np.testing.assert_allclose(float(a["loss"]), float(b["loss"]), rtol=1e-5)
    assert json.loads((tmp_path / "many" / "config.json").read_text())["processes"] == count


def killed_mid_run(run: Path, count: int, killed: int):
    """``count`` local processes x 1 device on a long run; SIGKILL to process ``killed`` after the first
    checkpoint.  Returns the processes and when the signal went."""
    port = free_port()
    longer = [*SMALL, "--set", "episodes=400", "--set", "steps_per_episode=20", "--checkpoint-every", "0"]
    procs = [launch([*longer, "--out", str(run), "--distributed", "--coordinator", f"127.0.0.1:{port}",
                     "--num-processes", str(count), "--process-id", str(i)], devices=1) for i in range(count)]
    deadline = time.monotonic() + 240
    while not saved(run) and time.monotonic() < deadline:
        time.sleep(0.2)
    procs[killed].send_signal(signal.SIGKILL)
    return procs, time.monotonic()


@pytest.mark.full
@pytest.mark.slow
def test_process_0_killed_mid_run_stops_the_other_at_once(tmp_path):
    """Process 0 hosts JAX's coordination service: killed, the other process's watch sees its connection
    close while JAX's client loses the service in the same moment, and whichever comes first ends the
    process within seconds -- with the watch's one line naming process 0, or JAX's own fatal log (its client
    takes no Python callback: jaxlib cannot pass it the error; `engine/distributed.py`) -- never a hang
    or a Python traceback."""
    procs, stopped = killed_mid_run(tmp_path / "run", 2, 0)
    _, err = procs[1].communicate(timeout=60)
    assert procs[1].returncode != 0 and time.monotonic() - stopped < 30, err
    ours = "error: process 0 of 2 stopped mid-run (its connection to process 1 closed without a goodbye"
    assert ours in err or "Terminating process because the JAX distributed service detected fatal errors" in err, err
    assert "Traceback" not in err and err.count("error:") <= 1, err
    procs[0].wait(timeout=10)


@pytest.mark.full
@pytest.mark.slow
def test_a_process_killed_mid_run_stops_the_others_in_one_line_and_keeps_the_checkpoint(tmp_path):
    """3 processes x 1 device; SIGKILL to process 2 mid-run (no goodbye, no atexit): process 0 sees its watch
    connection close and process 1 hears it from process 0; both exit 2 within seconds, each with one line
    naming process 2, not JAX's heartbeat abort minutes later; the checkpoints stay."""
    run, count, killed = tmp_path / "run", 3, 2
    procs, stopped = killed_mid_run(run, count, killed)
    for i, p in enumerate(procs):
        _, err = p.communicate(timeout=60)
        if i != killed:
            assert p.returncode == 2, err
            last = err.strip().splitlines()[-1]  # after the run's header, the one line of the error
            assert last.startswith(f"error: process 2 of {count} stopped mid-run (its connection to process 0 closed "
                                   f"without a goodbye: killed or crashed); process {i} stops too") and \
                "Traceback" not in err and err.count("error:") == 1, err
    assert time.monotonic() - stopped < 30  # JAX's own heartbeat would wait SLES_DISTRIBUTED_TIMEOUT (120 s)
    assert saved(run) and not (run / "summary.csv").exists()


@pytest.mark.full
@pytest.mark.slow
def test_a_process_whose_partners_never_come_gets_a_one_line_error(tmp_path):
    p = launch([*SMALL, "--out", str(tmp_path / "alone"), "--distributed", "--coordinator",
                f"127.0.0.1:{free_port()}", "--num-processes", "2", "--process-id", "0"], devices=1,
               extra_env={"SLES_DISTRIBUTED_TIMEOUT": "5"})
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2
    assert_one_line_error(err, "could not join the other processes (process 0 of 2 at 127.0.0.1:")
    assert not (tmp_path / "alone" / "summary.csv").exists()


@pytest.mark.parametrize("kwargs, env, needle", [
    (dict(coordinator="h:1"), {}, "missing: --num-processes (JAX_NUM_PROCESSES), --process-id (JAX_PROCESS_ID)"),
    (dict(coordinator="nohost", num_processes=2, process_id=0), {}, "invalid coordinator 'nohost': must be HOST:PORT"),
    (dict(coordinator="h:1", num_processes=2, process_id=2), {}, "invalid process id 2 of 2 processes"),
    (dict(), {"JAX_COORDINATOR_ADDRESS": "h:1", "JAX_NUM_PROCESSES": "two", "JAX_PROCESS_ID": "0"},
     "invalid process count 'two': must be a whole number"),
])
def test_bad_settings_are_named(monkeypatch, kwargs, env, needle):
    for var in distributed.ENV.values():
        monkeypatch.delenv(var, raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    with pytest.raises(ConfigError, match=None) as e:
        distributed.settings(**kwargs)
    assert needle in str(e.value)


def test_settings_come_from_the_flags_before_the_environment(monkeypatch):
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "env:2")
    monkeypatch.setenv("JAX_NUM_PROCESSES", "4")
    monkeypatch.setenv("JAX_PROCESS_ID", "3")
    assert distributed.settings(process_id="1") == {"coordinator_address": "env:2", "num_processes": 4,
                                                     "process_id": 1}
    for var in distributed.ENV.values():
        monkeypatch.delenv(var)
    assert distributed.settings() == {}  # JAX's cluster detection decides


SLICED = {"n": 4, "steps_per_episode": 20, "warmup_steps": 8, "hidden": (16, 16), "batch_size": 16}
SLICED_AXES = {"method": [{"algorithm": "ddqn", "episodes": 2}, {"algorithm": "ddpg", "episodes": 3}],
               "batch_size": [8, 16]}  # two graphs, 8 agents: slices of 2, 3, 3 cut through both


@pytest.mark.full
@pytest.mark.slow
def test_slices_merged_equal_the_whole_run(tmp_path):
    from sles_jax import Grid, run_sweep
    from sles_jax.engine.merge import merge

    grid = Grid(name="g", description="", base=SLICED, axes=SLICED_AXES, seeds=2)
    whole = run_sweep(grid, out=tmp_path / "whole", progress=False, checkpoint_every=None)
    parts = [run_sweep(grid, out=tmp_path / f"s{i}", progress=False, checkpoint_every=None, slice_=(i, 3))
             for i in (2, 0, 1)]
    assert [len(p.summary) for p in parts] == [3, 2, 3]
    merged = merge([p.run_dir for p in parts], tmp_path / "merged")
    # A slice puts fewer agents on a device, and XLA's CPU kernels may round the last bits otherwise (seen:
    # parameters within 6e-8): integers and flags exactly, floating point within a stated tolerance.
    rows, want = (list(csv.DictReader(open(d / "summary.csv"))) for d in (merged, whole.run_dir))
    assert [r.keys() for r in rows] == [r.keys() for r in want]
    for r, w in zip(rows, want):
        for k in r.keys() - {"compile_s", "wall_time_s"}:
            number = r[k] not in ("", "ok", "diverged") and k not in ("agent", "graph", "seed", "algorithm")
            assert (float(r[k]) == pytest.approx(float(w[k]), rel=1e-4, abs=1e-5)) if number else r[k] == w[k], k
    a, b = np.load(merged / "curves.npz"), np.load(whole.run_dir / "curves.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        assert a[k].dtype == b[k].dtype, k
        if a[k].dtype.kind == "f":
            np.testing.assert_allclose(a[k], b[k], rtol=1e-4, atol=1e-5, err_msg=k)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for i in range(8):
        p, q = (np.load(d / "params" / f"agent_{i:05d}.npz") for d in (merged, whole.run_dir))
        assert sorted(p.files) == sorted(q.files)
        for k in p.files:
            np.testing.assert_allclose(p[k], q[k], rtol=1e-5, atol=1e-6, err_msg=k)
    m, w = (json.loads((d / "config.json").read_text()) for d in (merged, whole.run_dir))
    assert m["agents"] == w["agents"]
    assert [(g["static"], g["agents"]) for g in m["graphs"]] == [(g["static"], g["agents"]) for g in w["graphs"]]


def fake_slice(run_dir: Path, index: int, count: int, of: int) -> None:
    """A finished slice's files as far as merge checks them (no training needed)."""
    run_dir.mkdir()
    meta = {"grid": "g", "task": "train", "overrides": {}, "varied": ["seed"], "graphs": [],
            "agents": [{"seed": index}], "slice": {"index": index, "count": count, "agents": [index], "of": of}}
    (run_dir / "config.json").write_text(json.dumps(meta))
    (run_dir / "summary.csv").write_text("agent,seed\n0,0\n")


def test_merge_refuses_an_incomplete_or_foreign_set_of_slices(tmp_path, capsys):
    from sles_jax.merge import main

    for i in (0, 1):
        fake_slice(tmp_path / f"s{i}", i, 3, 3)
    fake_slice(tmp_path / "o2", 2, 3, 4)
    fake_slice(tmp_path / "again", 1, 3, 3)
    for runs, needle in ((["s0", "s1"], "the slices of 3 must each come once: missing 2"),
                         (["s0", "s1", "o2"], "is one of 3 slices of 4 agents"),
                         (["s0", "s1", "again"], "repeated 1")):
        assert main([*(str(tmp_path / r) for r in runs), "--out", str(tmp_path / "m")]) == 2
        assert_one_line_error(capsys.readouterr().err, needle)
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize("text, needle", [("3/3", "invalid --slice '3/3': must be I/N with 0 <= I < N"),
                                          ("a/2", "invalid --slice 'a/2'"), ("1", "invalid --slice '1'")])
def test_a_bad_slice_is_named(text, needle, capsys):
    from sles_jax.sweep import main

    assert main(["--grid", "batch_sizes", "--slice", text]) == 2
    assert_one_line_error(capsys.readouterr().err, needle)


def test_slices_are_balanced_and_cover_every_agent_once():
    from sles_jax.engine.sweep import slice_of

    for agents in (3, 7, 64, 65):
        for count in range(1, min(agents, 9) + 1):
            ranges = [slice_of(agents, i, count) for i in range(count)]
            assert [i for r in ranges for i in r] == list(range(agents))
            assert max(map(len, ranges)) - min(map(len, ranges)) <= 1
    with pytest.raises(ConfigError, match="the grid has 3 agents, fewer than 4 slices"):
        slice_of(3, 0, 4)
