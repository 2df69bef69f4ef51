"""Sweeps that survive: SIGKILL, SIGINT, SIGTERM + resume, damaged checkpoints, NaN isolation, the memory
pre-check, sharding over devices."""
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

import pytest

from sles_jax import Grid, run_sweep
from sles_jax.engine.results import read_csv

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--grid", "batch_sizes", "--seeds", "2", "--set", "n=5", "--set", "episodes=16", "--set",
         "steps_per_episode=40", "--set", "hidden=16,16", "--set", "warmup_steps=16", "--no-progress"]
TIMING = ("compile_s", "wall_time_s")


AGENTS, CHUNKS = 8, 16  # of SMALL


def cli(*args, env=None, wait=True):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu", **(env or {})}
    cmd = [sys.executable, "-m", "sles_jax.sweep", *args]
    if not wait:
        return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)


def same_results(a: Path, b: Path, rtol=0.0):
    """Two run directories hold the same results: every summary field and curve exactly, but where ``rtol``
    is given the losses (summary and curve) and the parameters, which may round differently in their last
    bits where the same arithmetic runs in another layout (agents per device) or on another CPU."""
    rows_a, rows_b = read_csv(a / "summary.csv"), read_csv(b / "summary.csv")
    inexact = ("loss",) if rtol else ()
    assert [{k: v for k, v in r.items() if k not in TIMING + inexact} for r in rows_a] == \
           [{k: v for k, v in r.items() if k not in TIMING + inexact} for r in rows_b]
    for ra, rb in zip(rows_a, rows_b):
        for k in inexact:
            np.testing.assert_allclose(float(ra[k]), float(rb[k]), rtol=rtol, err_msg=k)
    with np.load(a / "curves.npz") as ca, np.load(b / "curves.npz") as cb:
        for k in ca.files:
            if k in inexact:
                np.testing.assert_allclose(ca[k], cb[k], rtol=rtol, err_msg=k)
            else:
                np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)
    for f in (a / "params").iterdir():
        with np.load(f) as pa, np.load(b / "params" / f.name) as pb:
            for k in pa.files:
                np.testing.assert_allclose(pa[k], pb[k], rtol=rtol, atol=rtol * 1e-2)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """SMALL run without interruption: what every interrupted and resumed run must reproduce."""
    out = tmp_path_factory.mktemp("reference") / "ref"
    done = cli(*SMALL, "--out", str(out), "--checkpoint-every", "-1")
    assert done.returncode == 0, done.stderr
    return out


def progress_rows(run: Path) -> list:
    """progress.csv without its wall-clock column."""
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in read_csv(run / "progress.csv")]


def wait_for_chunks(run: Path, chunks: int, proc, timeout=180):
    """Until progress.csv shows ``chunks`` chunks of SMALL (or the process ended)."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        path = run / "progress.csv"
        if path.is_file() and len(path.read_text().splitlines()) - 1 >= chunks * AGENTS:
            return
        time.sleep(0.02)
    raise AssertionError(f"{run}: {chunks} chunks not logged (exit status {proc.poll()})")


def stopped_at(proc, run: Path, chunks: int = CHUNKS) -> tuple[int, str]:
    """The chunk an interrupted sweep says it stopped at (it must say so last, and exit 130)."""
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    last = err.decode().strip().splitlines()[-1]
    match = re.fullmatch(rf"interrupted at chunk (\d+)/{chunks}; continue with: python -m sles_jax.sweep "
                         rf"--resume {re.escape(str(run))}", last)
    assert match, last
    return int(match[1]), err.decode()


@pytest.mark.slow
@pytest.mark.parametrize("extra", [
    # actors, HER per actor; the kept best test's parameters (keep_best) in the checkpoint
    ["--set", "actors=3", "--set", "updates_per_step=2", "--set", "hindsight=her", "--set", "keep_best=true"],
    # PPO: 40-step episodes, rollouts of 32, so every chunk ends inside a rollout (the buffer is in the checkpoint)
    ["--set", "algorithm=ppo", "--set", "rollout_steps=32", "--set", "actors=2"],
    # actors and learner on the two devices (engine/pipeline.py): a chunk's carry is whole again at its end
    ["--set", "actors=2", "--set", "pipeline=4", "--set", "replay=pprop"],
], ids=["actors", "ppo", "pipeline"])
@pytest.mark.full
def test_interrupted_mid_episode_and_resumed_equals_uninterrupted(tmp_path, extra):
    """A sweep stopped by SIGINT after two chunks and resumed gives the uninterrupted run's results."""
    args = [*SMALL, "--seeds", "1", *extra]
    reference = cli(*args, "--out", str(tmp_path / "ref"), "--checkpoint-every", "-1")
    assert reference.returncode == 0, reference.stderr
    run = tmp_path / "run"
    proc = cli(*args, "--out", str(run), "--checkpoint-every", "-1", wait=False)
    wait_for_chunks(run, 2, proc)
    proc.send_signal(signal.SIGINT)
    stopped_at(proc, run)
    done = cli("--resume", str(run), "--checkpoint-every", "-1", "--no-progress")
    assert done.returncode == 0, done.stderr
    same_results(tmp_path / "ref", run)


def steps(run: Path) -> list:
    return sorted(int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit())


@pytest.mark.full
@pytest.mark.slow
def test_sigint_and_sigterm_checkpoint_and_resume_equals_uninterrupted(tmp_path, reference):
    """Only interrupts save here (--checkpoint-every -1): Ctrl-C, then SIGTERM during the resumed run, then the
    rest; the results are bit for bit the uninterrupted run's, and the resumed bar's ETA counts only new chunks."""
    run = tmp_path / "run"
    proc = cli(*SMALL, "--out", str(run), "--checkpoint-every", "-1", wait=False)
    wait_for_chunks(run, 2, proc)
    proc.send_signal(signal.SIGINT)
    first, err = stopped_at(proc, run)
    assert 2 <= first < CHUNKS and steps(run) == [first]
    assert "SIGINT: finishing the chunk in flight, then saving a checkpoint" in err
    assert not (run / "summary.csv").exists()
    proc = cli("--resume", str(run), "--checkpoint-every", "-1", "--no-progress", wait=False)
    wait_for_chunks(run, first + 1, proc)
    proc.send_signal(signal.SIGTERM)
    second, err = stopped_at(proc, run)
    assert f"continuing from the checkpoint at chunk {first}/{CHUNKS}" in err
    assert "SIGTERM: finishing the chunk in flight" in err and first < second < CHUNKS
    assert steps(run) == [first, second]  # the newest two are kept
    bar = {"TQDM_BAR_FORMAT": "<{n}|{elapsed_s:.4f}|{remaining_s:.4f}>", "TQDM_MININTERVAL": "0"}
    done = cli("--resume", str(run), "--checkpoint-every", "-1", env=bar)
    assert done.returncode == 0, done.stderr
    assert f"continuing from the checkpoint at chunk {second}/{CHUNKS}" in done.stderr
    same_results(reference, run)
    assert progress_rows(run) == progress_rows(reference)  # the rows of re-run chunks were dropped first
    shown = [tuple(map(float, m)) for m in re.findall(r"<(\d+)\|([\d.]+)\|([\d.]+)>", done.stderr)]
    assert shown[0][0] == second  # the bar starts at the chunks already done
    n, elapsed, remaining = next(s for s in shown if s[0] == second + 2)
    per_chunk = elapsed / (n - second)  # the chunks run in this session only
    assert 0.25 * per_chunk * (CHUNKS - n) <= remaining <= 4 * per_chunk * (CHUNKS - n), shown


@pytest.mark.full
@pytest.mark.slow
def test_a_fused_sweep_interrupted_and_resumed_equals_uninterrupted(tmp_path):
    """Two graphs (DDPG; DQN and DDQN) as one executable: Ctrl-C after two chunks, resume, and every agent's
    results are bit for bit those of the same sweep run without interruption."""
    # 200-step episodes: chunks long enough (tenths of a second) that the rest cannot finish before the signal lands
    fused = ["--grid", "pendulum_shaped", "--seeds", "1", "--set", "episodes=6", "--set", "steps_per_episode=200",
             "--set", "eval_every=2", "--set", "eval_episodes=2", "--set", "hidden=16,16", "--set", "batch_size=16",
             "--set", "warmup_steps=8", "--no-progress", "--checkpoint-every", "-1"]
    reference = tmp_path / "reference"
    assert cli(*fused, "--out", str(reference)).returncode == 0
    run = tmp_path / "run"
    proc = cli(*fused, "--out", str(run), wait=False)
    wait_for_chunks(run, 2, proc)  # 8 agents, as SMALL
    proc.send_signal(signal.SIGINT)
    first, _ = stopped_at(proc, run, chunks=6)
    assert 2 <= first < 6
    done = cli("--resume", str(run), "--checkpoint-every", "-1", "--no-progress")
    assert done.returncode == 0, done.stderr
    assert f"continuing from the checkpoint at chunk {first}/6" in done.stderr
    assert json.loads((run / "config.json").read_text())["compile_count"] == 1
    same_results(reference, run)


@pytest.mark.full
@pytest.mark.slow
def test_a_second_sigint_exits_at_once(tmp_path):
    """Chunks of several seconds here: the second Ctrl-C does not wait for the one in flight."""
    run = tmp_path / "run"
    proc = cli(*SMALL, "--set", "steps_per_episode=1600", "--set", "chunk_episodes=4", "--out", str(run),
               "--checkpoint-every", "-1", wait=False)
    deadline = time.time() + 180
    while not (run / "progress.csv").is_file() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)  # the first chunk is done and the second in flight
    proc.send_signal(signal.SIGINT)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    sent = time.time()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and time.time() - sent < 1.0, err
    assert "second SIGINT: stopping at once; the newest complete checkpoint is kept" in err.decode()
    assert not (run / "checkpoints").exists() and len(read_csv(run / "progress.csv")) == 4 * AGENTS


@pytest.fixture(scope="module")
def two_checkpoints(tmp_path_factory):
    """SMALL stopped by SIGINT with a checkpoint after every chunk: the newest two are on disk."""
    run = tmp_path_factory.mktemp("two") / "run"
    proc = cli(*SMALL, "--out", str(run), "--checkpoint-every", "0", wait=False)
    wait_for_chunks(run, 4, proc)
    proc.send_signal(signal.SIGINT)
    last, _ = stopped_at(proc, run)
    assert steps(run) == [last - 1, last]
    return run, last


def damage(run: Path, step: int, how: str) -> None:
    root = run / "checkpoints" / str(step)
    if how in ("data truncated", "data empty"):
        for f in (root / "carry" / "ocdbt.process_0" / "d").iterdir():
            f.write_bytes(b"" if how == "data empty" else f.read_bytes()[: f.stat().st_size // 2])
    else:
        f = root / {"info truncated": "info/metadata", "_METADATA truncated": "carry/_METADATA"}[how]
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


@pytest.mark.slow
@pytest.mark.parametrize("how", ["data truncated", "data empty", "info truncated", "_METADATA truncated"])
def test_a_damaged_newest_checkpoint_falls_back_to_the_one_before(two_checkpoints, tmp_path, how):
    from sles_jax.engine import results, runner
    from sles_jax.engine.checkpoint import Checkpoints
    from sles_jax.engine.config import group_configs
    from sles_jax.engine.placement import Placement

    source, last = two_checkpoints
    run = tmp_path / "run"
    shutil.copytree(source, run)
    damage(run, last, how)
    [(static, idx, configs)] = group_configs(results.agent_configs(results.read_config(run)))
    graph = runner.prepare(0, static, idx, configs, Placement())
    found = Checkpoints(run).newest_intact([0], {"0": graph.abstract_carry})
    assert found.info["step"] == last - 1 and found.info["chunks_done"] == last - 1
    [note] = found.notes
    assert note.startswith(f"checkpoint {last} is damaged (") and note.endswith("); removed it")
    assert steps(run) == [last - 1]


def tree_digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(path)).encode() + f.read_bytes())
    return h.hexdigest()


@pytest.mark.full
@pytest.mark.slow
def test_resume_after_a_damaged_checkpoint_equals_uninterrupted(two_checkpoints, tmp_path, reference):
    source, last = two_checkpoints
    run = tmp_path / "run"
    shutil.copytree(source, run)
    damage(run, last, "data empty")
    done = cli("--resume", str(run), "--no-progress", "--checkpoint-every", "-1")
    assert done.returncode == 0, done.stderr
    assert f"checkpoint {last} is damaged (" in done.stderr
    assert f"continuing from the checkpoint at chunk {last - 1}/{CHUNKS} (the newest intact one)" in done.stderr
    same_results(reference, run)


@pytest.mark.full
@pytest.mark.slow
def test_resume_refuses_when_no_checkpoint_reads_back_and_changes_nothing(two_checkpoints, tmp_path):
    source, last = two_checkpoints
    run = tmp_path / "run"
    shutil.copytree(source, run)
    damage(run, last, "data truncated")
    damage(run, last - 1, "info truncated")
    before = tree_digest(run)
    proc = cli("--resume", str(run), "--no-progress")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) <= 3
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: cannot resume '{run}': no intact checkpoint of the graph in progress "
                           f"(checkpoint {last}: ") and line.endswith(f"delete {run}/checkpoints to train that graph "
                                                                       "again from its start"), line
    assert tree_digest(run) == before


@pytest.mark.full
@pytest.mark.slow
def test_failed_restores_print_nothing_but_their_reason(two_checkpoints, tmp_path, capfd):
    """20 resumes of checkpoints with zero-length or truncated data: each is refused with its reason, and
    nothing of Orbax's abandoned reads (asyncio's never-retrieved tasks, never-awaited coroutines, closed-loop
    callbacks) reaches stderr, then or after the garbage collector and Orbax's threads have run."""
    import gc

    from sles_jax.engine import results, runner
    from sles_jax.engine.checkpoint import Checkpoints
    from sles_jax.engine.config import ConfigError, group_configs
    from sles_jax.engine.placement import Placement

    source, last = two_checkpoints
    [(static, idx, configs)] = group_configs(results.agent_configs(results.read_config(source)))
    abstract = {"0": runner.prepare(0, static, idx, configs, Placement()).abstract_carry}
    capfd.readouterr()
    for i in range(20):
        run = tmp_path / f"run{i}"
        shutil.copytree(source, run)
        for step in (last, last - 1):
            damage(run, step, ("data empty", "data truncated")[(i + step) % 2])
        with pytest.raises(ConfigError, match="no intact checkpoint of the graph in progress"):
            Checkpoints(run).newest_intact([0], abstract)
        gc.collect()
        time.sleep(0.05)
        err = capfd.readouterr().err
        assert len(err.strip().splitlines()) <= 3, err[:2000]


@pytest.mark.parametrize("content, needle", [
    (lambda text: text[: len(text) // 2], "config.json is not valid JSON"),
    (lambda text: "{}", "config.json is without its list of agents"),
    (lambda text: b"\x00\xff\xfe binary", "config.json is not valid JSON"),
])
@pytest.mark.slow
def test_resume_of_a_damaged_config_json_is_one_line(two_checkpoints, tmp_path, capsys, content, needle):
    from sles_jax.sweep import main

    source, _ = two_checkpoints
    run = tmp_path / "run"
    shutil.copytree(source, run)
    new = content((run / "config.json").read_text())
    (run / "config.json").write_bytes(new if isinstance(new, bytes) else new.encode())
    before = tree_digest(run)
    assert main(["--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {run}/config.json is ") and needle in err, err
    assert tree_digest(run) == before


@pytest.mark.slow
def test_sigkill_at_any_moment_then_resume_equals_uninterrupted(tmp_path, reference):
    run = tmp_path / "killed"
    rng = np.random.default_rng(0)
    proc = cli(*SMALL, "--out", str(run), "--checkpoint-every", "0", wait=False)
    kills = 0
    for attempt in range(3):  # kill it three times at random moments, resuming in between
        deadline = time.time() + 120
        while not list((run / "checkpoints").glob("[0-9]*")) and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(rng.uniform(0.0, 1.5))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
            assert not (run / "summary.csv").exists()
        else:
            break
        proc = cli("--resume", str(run), "--checkpoint-every", "0", "--no-progress", wait=False)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert kills >= 1
    same_results(reference, run)
    # disk stays bounded: the newest two checkpoints kept
    assert len(steps(run)) <= 2


@pytest.mark.full
@pytest.mark.slow
def test_resume_of_a_finished_run_is_refused(reference):
    again = cli("--resume", str(reference))
    assert again.returncode == 2 and again.stderr.strip().endswith("is complete (summary.csv exists): nothing to resume")
    assert "Traceback" not in again.stderr


@pytest.mark.slow
def test_a_diverging_agent_is_frozen_and_the_others_are_untouched(tmp_path):
    base = {"n": 4, "episodes": 3, "steps_per_episode": 20, "warmup_steps": 8, "hidden": (16, 16), "batch_size": 16}
    bad = run_sweep(Grid(name="bad", description="", base=base, axes={"lr": [1e-3, 1e30, 3e-4]}, seeds=1),
                    out=tmp_path / "bad", progress=False)
    good = run_sweep(Grid(name="good", description="", base=base, axes={"lr": [1e-3, 1e-3, 3e-4]}, seeds=1),
                     out=tmp_path / "good", progress=False)
    assert [r["status"] for r in bad.summary] == ["ok", "diverged", "ok"]
    # Adam's first step (t = 8) moves every weight by ~1e30, still finite; the next loss overflows
    assert bad.summary[1]["diverged_step"] == 9
    for k in bad.curves:
        for i in (0, 2):
            np.testing.assert_array_equal(bad.curves[k][i], good.curves[k][i], err_msg=k)
    assert np.isnan(bad.curves["train_return"][1]).all() and np.isnan(bad.curves["loss"][1][1:]).all()
    with np.load(bad.run_dir / "params" / "agent_00001.npz") as p:
        assert all(np.isfinite(p[k]).all() for k in p.files)  # frozen at its last finite parameters
    assert read_csv(bad.run_dir / "summary.csv")[1]["status"] == "diverged"


@pytest.mark.slow
def test_memory_precheck_refuses_before_writing_anything(tmp_path):
    proc = cli(*SMALL, "--out", str(tmp_path / "big"), env={"SLES_MEMORY_LIMIT_GIB": "0.001"})
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith("error: the grid needs ") and " per device but host memory (cpu) has 1.0 MiB" in line
    assert "fewer agents (8 now" in line and "--set capacity=" in line
    assert not (tmp_path / "big").exists()


def test_memory_estimate_counts_the_replay_exactly():
    from sles_jax.engine import runner
    from sles_jax.engine.config import Config, group_configs
    from sles_jax.engine.placement import Placement

    [(static, idx, configs)] = group_configs([Config(n=10, episodes=5, steps_per_episode=40, seed=s) for s in range(3)])
    graph = runner.prepare(0, static, idx, configs, Placement(jax.devices()[:1]))  # unpadded: 3 agents
    # per slot: obs + next_obs (10 bytes each), action uint8, reward f32, terminal bool, goal (0), step int32
    assert runner.estimate(graph).replay == 3 * 200 * (10 + 10 + 1 + 4 + 1 + 0 + 4) + 3 * 2 * 4


SHARD_SCRIPT = """
import json, sys, numpy as np, jax
from sles_jax import Grid, run_sweep
grid = Grid(name="s", description="", base={"n": 5, "episodes": 3, "steps_per_episode": 20, "warmup_steps": 8,
            "hidden": (16, 16)}, axes={"batch_size": [8, 16, 32]}, seeds=2)
res = run_sweep(grid, out=sys.argv[1], progress=False)
print(json.dumps({"devices": jax.device_count()}))
"""


@pytest.mark.full
@pytest.mark.slow
def test_sharded_over_four_devices_equals_one_device(tmp_path):
    # optimised code generation (not the suite's -O0), under which this comparison was established
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu", "XLA_FLAGS": ""}
    one = subprocess.run([sys.executable, "-c", SHARD_SCRIPT, str(tmp_path / "one")], capture_output=True,
                         env={**env, "SLES_CPU_DEVICES": "1"}, text=True, timeout=300)
    four = subprocess.run([sys.executable, "-c", SHARD_SCRIPT, str(tmp_path / "four")], capture_output=True,
                          env={**env, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}, text=True,
                          timeout=300)
    assert one.returncode == 0 and four.returncode == 0, one.stderr + four.stderr
    assert '"devices": 1' in one.stdout and '"devices": 4' in four.stdout
    # 6 agents padded to 8 on 4 devices, padding dropped.  What is exactly defined comes out identical
    # (returns, solved tests, episodes to success, status); the losses and parameters agree to float rounding:
    # matrix products batched over 2 agents per device instead of 6 may round differently in the last bits
    # (seen: the 7th digit of a loss on an AMD EPYC, identical on an Intel Xeon).
    same_results(tmp_path / "one", tmp_path / "four", rtol=1e-5)


def test_a_checkpoint_keeps_empty_arrays_which_orbax_cannot_save(tmp_path):
    """MJX's state has fields of no elements (``physics.act`` of a rover without actuator state): they are
    left out of the Orbax save and come back from the abstract carry with its shape, dtype and sharding."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from sles_jax.engine.checkpoint import Checkpoints

    sharded = NamedSharding(Mesh(np.array(jax.devices()[:2]), ("agents",)), PartitionSpec("agents"))  # 1 or 2
    carry = {"act": jax.device_put(np.zeros((4, 3, 0), np.float32), sharded),
             "qpos": jax.device_put(np.arange(12, dtype=np.float32).reshape(4, 3), sharded),
             "eq_active": jax.device_put(np.zeros((4, 0), bool), sharded), "step": jax.device_put(np.int32(7))}
    checkpoints = Checkpoints(tmp_path)
    checkpoints.save(1, {"0": carry}, {"loss": np.ones(3, np.float32)}, {"graphs": [0], "chunks_done": 1})
    abstract = {"0": jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), carry)}
    back = checkpoints.newest_intact([0], abstract).carry["0"]
    assert jax.tree.structure(back) == jax.tree.structure(carry)
    for name, x in carry.items():
        assert back[name].shape == x.shape and back[name].dtype == x.dtype and back[name].sharding == x.sharding
        np.testing.assert_array_equal(np.asarray(back[name]), np.asarray(x))
