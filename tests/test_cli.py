"""Bad input: one-line error naming the value and what is allowed, exit 2, no traceback, nothing overwritten."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sles_jax.sweep import main
from one_line import assert_one_line_error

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
    (["--grid", "batch_sizes", "--set", "algorithm=a3c"], "invalid algorithm 'a3c': allowed are dqn, ddqn, ddpg, td3, sac, ppo, a2c"),
    (["--grid", "batch_sizes", "--set", "reward=hybrid"], "invalid reward 'hybrid': allowed are shaped, nonshaped"),
    (["--grid", "batch_sizes", "--set", "chunk_episodes=7"], "invalid chunk_episodes 7: must divide episodes (50)"),
    (["--grid", "rover_quick", "--set", "algorithm=ddqn", "--set", "exploration=eg"],
     "invalid algorithm 'ddqn' for rover: its 2 actuators need a continuous learner (ddpg"),
    (["--grid", "batch_sizes", "--set", "noequals"], "--set expects key=value, got 'noequals'"),
    (["--grid", "batch_sizes", "--set", "eval_every=60"], "invalid eval_every 60: must be <= episodes (50)"),
    (["--grid", "batch_sizes", "--set", "exploration=ou"], "invalid exploration 'ou' for ddqn: allowed are eg"),
    (["--grid", "pendulum_shaped", "--set", "max_torque=0"], "invalid max_torque 0.0: must be > 0"),
    (["--grid", "pendulum_shaped", "--set", "demo_prob=0.5"], "invalid demo_prob 0.5: pendulum has no expert ("),
    (["--grid", "rover_quick", "--set", "demo_prob=0.5"], "invalid demo_prob 0.5: rover has no expert for this"),
    (["--grid", "rover_docking", "--set", "bc_weight=1"], "invalid bc_weight 1.0: it clones demonstrations, so it needs demo_prob > 0"),
    (["--grid", "batch_sizes", "--seeds", "0"], "invalid seeds 0: must be an integer >= 1"),
    (["--grid", "batch_sizes", "--seeds", "-2"], "invalid seeds -2: must be an integer >= 1"),
    (["--grid", "batch_sizes", "--seeds", "two"], "invalid --seeds 'two': must be an integer >= 1"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--grid", "batch_sizes", "--checkpoint-every", "nan"],
     "argument --checkpoint-every: invalid value 'nan': must be a number of seconds"),
    (["--grid", "batch_sizes", "--checkpoint-every", "inf"], "argument --checkpoint-every: invalid value 'inf'"),
    (["--grid", "batch_sizes", "--tensorboard", "--out", ""], "argument --out: invalid value '': must be a directory"),
    (["--grid", "batch_sizes", "--init-from", "nowhere"], "invalid --init-from 'nowhere': not a run directory"),
    (["--resume", "somewhere", "--init-from", "nowhere"], "--resume takes no --grid, --set, --seeds, --out, --slice, "
                                                          "--init-from"),
    ([], "--grid is required"),
])
def test_bad_input_is_one_line_exit_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # an --out '' run would land in ./runs/
    out = tmp_path / "run"
    assert main([*argv, *([] if "--out" in argv else ["--out", str(out)]), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert_one_line_error(err, needle)
    assert not out.exists() and not (tmp_path / "runs").exists()


def test_empty_out_is_refused_by_the_python_api_too(tmp_path, monkeypatch):
    from sles_jax import ConfigError, run_sweep
    import sweeps

    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match="invalid output directory '': must be a directory path"):
        run_sweep(sweeps.get("batch_sizes"), out="", progress=False)
    assert os.listdir(tmp_path) == []


class Validated(Exception):
    """What the stand-in for run_sweep raises once the CLI's values passed validation."""


def validate_only(grid, *, out, seeds, overrides, **kw):
    """Everything run_sweep checks before it writes anything: expansion, graphs, the vmapped data's dtypes."""
    from sles_jax.engine.config import group_configs, stack_hparams
    from sles_jax.engine.grid import expand

    for _, _, group in group_configs(expand(grid, overrides, seeds)):
        stack_hparams(group)
    raise Validated


def set_values():
    from hypothesis import strategies as st

    words = st.sampled_from(["auto", "none", "true", "false", "", " ", "nan", "inf", "-inf", "1e400", "-0", "0x10",
                             "1,2", "64,128", "3,", ",", "-1,4", "ddpg", "ou", "her", "pendulum", "rover", "mjx"])
    plausible = st.one_of(st.integers(0, 256), st.floats(0, 1))  # most fields take these
    numbers = st.one_of(st.integers(-2**64, 2**64), st.floats(allow_nan=True, allow_infinity=True))
    return st.one_of(words, plausible.map(str), plausible.map(str), numbers.map(str), st.text(max_size=12))


@pytest.mark.slow
def test_set_property_validates_or_exits_2_in_one_line(monkeypatch):
    """Generated ``--set`` keys and values: each either validates or is one line, exit 2, never a traceback.
    (Integers well past int32 and uint32 too: validation refuses what the per-agent arrays cannot hold.)"""
    import contextlib
    import io

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    import sles_jax.sweep
    from sles_jax.engine.config import FIELDS

    monkeypatch.setattr(sles_jax.sweep, "run_sweep", validate_only)
    keys = st.one_of(st.sampled_from(sorted(FIELDS)), st.sampled_from(sorted(FIELDS)), st.text(max_size=10))
    outcomes = {"validated": 0, "refused": 0}

    @settings(derandomize=True, database=None, max_examples=400, deadline=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(sets=st.lists(st.tuples(keys, set_values()), min_size=1, max_size=2),
           grid=st.sampled_from(["batch_sizes", "pendulum_shaped", "bitflip_shaped"]))
    def check(sets, grid):
        err = io.StringIO()
        argv = ["--grid", grid, "--no-progress"] + [a for k, v in sets for a in ("--set", f"{k}={v}")]
        with contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except Validated:
                outcomes["validated"] += 1
                return
        assert code == 2 and err.getvalue().count("\n") == 1 and err.getvalue().startswith("error: "), \
            (argv, err.getvalue())
        outcomes["refused"] += 1

    check()
    assert outcomes["validated"] >= 20 and outcomes["refused"] >= 20, outcomes  # both sides were explored


def run_cli(*args, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    return subprocess.run([sys.executable, "-m", "sles_jax.sweep", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_existing_output_directory_is_refused_and_kept(tmp_path):
    out = tmp_path / "old"
    out.mkdir()
    (out / "summary.csv").write_text("precious\n")
    proc = run_cli("--grid", "batch_sizes", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: output directory '{out}' already exists: choose a new --out"]
    assert "Traceback" not in proc.stdout + proc.stderr
    assert (out / "summary.csv").read_text() == "precious\n" and os.listdir(out) == ["summary.csv"]


@pytest.mark.slow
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
def test_learning_her_bad_input_is_one_line_exit_2(args, needle, tmp_path, capsys):
    """In this process (the checks come before any training); the script as a script: the test below."""
    from benchmarks import learning_her

    with pytest.raises(SystemExit) as exited:
        learning_her.main([*args, "--out", str(tmp_path / "run")])
    assert exited.value.code == 2
    assert_one_line_error(capsys.readouterr().err, needle)
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_learning_her_as_a_script_exits_2_in_one_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "learning_her.py"), "--n", "0", "--out",
                           str(tmp_path / "run")], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert_one_line_error(proc.stderr, "invalid --n 0: must be >= 1")
    assert not (tmp_path / "run").exists()
