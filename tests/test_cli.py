"""Bad input: one-line error naming the value and what is allowed, exit 2, no traceback, nothing overwritten."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sles_jax.sweep import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("argv, needle", [
    (["--grid", "nope"], "unknown grid 'nope': available are batch_sizes"),
    (["--grid", "batch_sizes", "--set", "lrr=0.1"], "unknown config key 'lrr' (did you mean 'lr'?)"),
    (["--grid", "batch_sizes", "--set", "lr=abc"], "invalid value 'abc' for lr: expected a number"),
    (["--grid", "batch_sizes", "--set", "batch_size=1.5"], "invalid value '1.5' for batch_size: expected an integer"),
    (["--grid", "batch_sizes", "--set", "batch_size=0"], "invalid batch_size 0: must be >= 1"),
    (["--grid", "batch_sizes", "--set", "batch_size=600000"], "invalid batch_size 600000: must be <= the replay slots"
                                                              " (10,000 = min(capacity 500,000, episodes x"),
    (["--grid", "batch_sizes", "--set", "batch_size=4096", "--set", "episodes=1", "--set", "steps_per_episode=20"],
     "invalid batch_size 4096: must be <= the replay slots (20 = "),
    (["--grid", "batch_sizes", "--set", "seed=5000000000"], "invalid seed 5000000000: must be in [0, 4,294,967,295]"),
    (["--grid", "batch_sizes", "--set", "n=3000000000"], "invalid n 3000000000: must be in [-2147483648, 2,147,483,647]"),
    (["--grid", "batch_sizes", "--set", "lr=1e39"], "invalid lr 1e+39: must be within +-3.4e+38 (stored as float32)"),
    (["--grid", "batch_sizes", "--set", "lr=-0.1"], "invalid lr -0.1: must be >= 0"),
    (["--grid", "batch_sizes", "--set", "gamma=1.5"], "invalid gamma 1.5: must be in [0, 1]"),
    (["--grid", "batch_sizes", "--set", "n_max=8"], "invalid n 12: must be <= n_max (8)"),
    (["--grid", "batch_sizes", "--set", "algorithm=ppo"], "invalid algorithm 'ppo': allowed are dqn, ddqn"),
    (["--grid", "batch_sizes", "--set", "reward=hybrid"], "invalid reward 'hybrid': allowed are shaped, nonshaped"),
    (["--grid", "batch_sizes", "--set", "chunk_episodes=7"], "invalid chunk_episodes 7: must divide episodes (50)"),
    (["--grid", "rover_quick", "--set", "algorithm=ddqn", "--set", "exploration=eg"],
     "invalid algorithm 'ddqn' for rover: its 2 actuators need a continuous learner (ddpg"),
    (["--grid", "batch_sizes", "--set", "noequals"], "--set expects key=value, got 'noequals'"),
    (["--grid", "batch_sizes", "--set", "eval_every=60"], "invalid eval_every 60: must be <= episodes (50)"),
    (["--grid", "batch_sizes", "--set", "exploration=ou"], "invalid exploration 'ou' for ddqn: allowed are eg"),
    (["--grid", "pendulum_shaped", "--set", "max_torque=0"], "invalid max_torque 0.0: must be > 0"),
    (["--grid", "batch_sizes", "--seeds", "0"], "invalid seeds 0: must be an integer >= 1"),
    (["--grid", "batch_sizes", "--seeds", "-2"], "invalid seeds -2: must be an integer >= 1"),
    (["--grid", "batch_sizes", "--seeds", "two"], "invalid --seeds 'two': must be an integer >= 1"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    ([], "--grid is required"),
])
def test_bad_input_is_one_line_exit_2(argv, needle, capsys, tmp_path):
    out = tmp_path / "run"
    assert main([*argv, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and needle in err, err
    assert not out.exists()


def run_cli(*args, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    return subprocess.run([sys.executable, "-m", "sles_jax.sweep", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_existing_output_directory_is_refused_and_kept(tmp_path):
    out = tmp_path / "old"
    out.mkdir()
    (out / "summary.csv").write_text("precious\n")
    proc = run_cli("--grid", "batch_sizes", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: output directory '{out}' already exists: choose a new --out"]
    assert "Traceback" not in proc.stdout + proc.stderr
    assert (out / "summary.csv").read_text() == "precious\n" and os.listdir(out) == ["summary.csv"]


def test_list_and_help_from_another_directory(tmp_path):
    listing = run_cli("--list", cwd=tmp_path)
    assert listing.returncode == 0 and listing.stdout.startswith("batch_sizes ")
    help_ = run_cli("--help", cwd=tmp_path)
    assert help_.returncode == 0 and "batch_size" in help_.stdout and "--set KEY=VALUE" in help_.stdout


@pytest.mark.parametrize("args, needle", [
    (["--n", "0"], "invalid --n 0: must be >= 1"),
    (["--episodes", "10"], "invalid --episodes 10: must be >= 20"),
    (["--set", "train_every=0"], "invalid train_every 0: must be >= 1"),
    (["--search", "--search-seeds", "0"], "invalid --search-seeds 0: must be >= 1"),
    (["--search", "--seeds", "0"], "invalid --seeds 0: must be >= 1"),
])
def test_learning_her_bad_input_is_one_line_exit_2(args, needle, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "learning_her.py"), *args, "--out",
                           str(tmp_path / "run")], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("error: ") and needle in proc.stderr, proc.stderr
    assert not (tmp_path / "run").exists()
