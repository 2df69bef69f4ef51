"""Sweeps that survive: SIGKILL + resume, NaN isolation, the memory pre-check, sharding over devices."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sles_jax import Grid, run_sweep
from sles_jax.engine.results import read_csv

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--grid", "batch_sizes", "--seeds", "2", "--set", "n=5", "--set", "episodes=16", "--set",
         "steps_per_episode=40", "--set", "hidden=16,16", "--set", "warmup_steps=16", "--no-progress"]
TIMING = ("compile_s", "wall_time_s")


def cli(*args, env=None, wait=True):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu", **(env or {})}
    cmd = [sys.executable, "-m", "sles_jax.sweep", *args]
    if not wait:
        return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)


def same_results(a: Path, b: Path, params_rtol=0.0):
    rows_a, rows_b = read_csv(a / "summary.csv"), read_csv(b / "summary.csv")
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in rows_a] == \
           [{k: v for k, v in r.items() if k not in TIMING} for r in rows_b]
    with np.load(a / "curves.npz") as ca, np.load(b / "curves.npz") as cb:
        for k in ca.files:
            np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)
    for f in (a / "params").iterdir():
        with np.load(f) as pa, np.load(b / "params" / f.name) as pb:
            for k in pa.files:
                np.testing.assert_allclose(pa[k], pb[k], rtol=params_rtol, atol=params_rtol * 1e-2)


def test_sigkill_at_any_moment_then_resume_equals_uninterrupted(tmp_path):
    reference = cli(*SMALL, "--out", str(tmp_path / "ref"), "--checkpoint-every", "-1")
    assert reference.returncode == 0, reference.stderr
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
    same_results(tmp_path / "ref", run)
    # disk stays bounded: one checkpoint kept
    assert len([p for p in (run / "checkpoints").iterdir() if p.name.isdigit()]) <= 1


def test_resume_of_a_finished_run_is_refused(tmp_path):
    done = cli(*SMALL, "--out", str(tmp_path / "done"), "--set", "episodes=4", "--checkpoint-every", "-1")
    assert done.returncode == 0
    again = cli("--resume", str(tmp_path / "done"))
    assert again.returncode == 2 and again.stderr.strip().endswith("is complete (summary.csv exists): nothing to resume")
    assert "Traceback" not in again.stderr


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
    graph = runner.prepare(0, static, idx, configs, Placement())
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


def test_sharded_over_four_devices_equals_one_device(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    one = subprocess.run([sys.executable, "-c", SHARD_SCRIPT, str(tmp_path / "one")], env=env, capture_output=True,
                         text=True, timeout=300)
    four = subprocess.run([sys.executable, "-c", SHARD_SCRIPT, str(tmp_path / "four")], capture_output=True,
                          env={**env, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}, text=True,
                          timeout=300)
    assert one.returncode == 0 and four.returncode == 0, one.stderr + four.stderr
    assert '"devices": 1' in one.stdout and '"devices": 4' in four.stdout
    # 6 agents padded to 8 on 4 devices, padding dropped.  Summaries and curves come out identical; the
    # parameters agree to float rounding (matrix products batched over 2 agents per device instead of 6
    # may round differently in the last bit).
    same_results(tmp_path / "one", tmp_path / "four", params_rtol=1e-5)
