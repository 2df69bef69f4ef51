"""How close the int8 export stays to the float policy: plain rounding against the calibrated quantiser.

    python benchmarks/export_int8.py [--bits RUN_DIR] [--pendulum RUN_DIR] [--out DIR]

Agents: every agent of a ``batch_sizes`` run (``--bits``; default: run the
grid, about a minute on 2 CPU cores) and of a pendulum run (``--pendulum``;
default: ``benchmarks/learning_pendulum.py``'s DDPG grid plus the same with
DQN on 21 torques, 4 seeds each).  For each agent, on 1 000 random
observations (``random_observations`` seed 0; the calibration uses seed 1):
greedy action agreement with the float policy (bit-flip, DQN pendulum) and
the torque error |int8 - float| (pendulum; N*m), for plain per-output-unit
rounding (``W ~ round(W / s) s``, ``s`` = the column's largest |w| / 127) and
for ``sles_jax.robot.quantize.calibrated``.  On bit-flip, also the agreement
on the test observations not among the calibration ones (n = 12 has only
4 096 states), and how often a changed action still flips a wrong bit.
Writes ``int8.csv`` into ``--out`` and prints a table.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sles_jax import Grid, load_policy, run_sweep  # noqa: E402
from sles_jax.engine.results import read_config, write_csv  # noqa: E402
from sles_jax.robot import export, quantize  # noqa: E402
from benchmarks.learning_pendulum import GRID as PENDULUM  # noqa: E402
import sweeps  # noqa: E402

TEST_STATES, TEST_SEED = 1000, 0


def plain(e) -> list:
    """Per-output-unit rounding to the largest |w| / 127, float biases: the export before calibration."""
    layers = []
    for w, b in zip(e.kernels, e.biases):
        s = np.abs(w).max(axis=0) / 127.0
        s = np.where(s > 0, s, 1.0).astype(np.float32)
        layers.append(quantize.Int8Layer(np.clip(np.round(w / s), -127, 127).astype(np.int8), s, b))
    return layers


def measure(run_dir: Path, index: int) -> dict:
    e = export.exported(run_dir, index)
    obs = export.random_observations(e, TEST_STATES, TEST_SEED)
    float_action = export.numpy_act(e, obs)
    row = {"run": run_dir.name, "agent": index, "env": e.env, "mode": e.mode}
    cfg = load_policy(run_dir, index).config
    row["algorithm"], row["batch_size"], row["seed"] = cfg.algorithm, cfg.batch_size, cfg.seed
    calibrated = e.int8
    for name, layers in (("plain", plain(e)), ("calibrated", calibrated)):
        e.int8 = layers
        action = export.numpy_act(e, obs, int8=True)
        if e.mode == "scale":
            err = np.abs(action - float_action).ravel()
            row[f"{name}_torque_err_p99"], row[f"{name}_torque_err_max"] = np.quantile(err, 0.99), err.max()
        else:
            same = (action == float_action).ravel()
            row[f"{name}_agreement"] = same.mean()
            if e.mode == "bins":
                row[f"{name}_torque_err_p99"] = np.quantile(np.abs(action - float_action), 0.99)
            if e.env == "bitflip":
                seen = {r.tobytes() for r in export.random_observations(e, export.CALIBRATION_STATES,
                                                                        export.CALIBRATION_SEED)}
                held = np.array([r.tobytes() not in seen for r in obs])
                row[f"{name}_held_out_agreement"] = same[held].mean() if held.any() else ""
                goal = load_policy(run_dir, index).default_goal
                wrong = obs[np.arange(len(obs)), action.ravel().astype(int)] != goal[action.ravel().astype(int)]
                row[f"{name}_changed_still_good"] = wrong[~same].mean() if (~same).any() else ""
    e.int8 = calibrated
    return row


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--bits", default=None, help="a finished batch_sizes run (default: run it)")
    p.add_argument("--pendulum", default=None, help="a finished pendulum run (default: run it)")
    p.add_argument("--out", default="runs/export_int8")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bits = Path(args.bits) if args.bits else run_sweep(sweeps.get("batch_sizes"), out=out / "bits",
                                                        progress=False).run_dir
    if args.pendulum:
        pend = Path(args.pendulum)
    else:
        grid = Grid(name="pendulum_int8", description="DDPG and DQN on Pendulum-v1 for the int8 check",
                    base={k: v for k, v in PENDULUM.base.items() if k not in ("algorithm", "exploration")},
                    axes={"method": [{"algorithm": "ddpg", "exploration": "ou"},
                                     {"algorithm": "dqn", "exploration": "eg"}]}, seeds=4)
        pend = run_sweep(grid, out=out / "pendulum", progress=False).run_dir
    rows = [measure(run, i) for run in (bits, pend) for i in range(len(read_config(run)["agents"]))]
    columns = list(dict.fromkeys(k for r in rows for k in r))
    write_csv(out / "int8.csv", [{k: r.get(k, "") for k in columns} for r in rows])
    for r in rows:
        cells = [f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items() if k != "run"]
        print("  ".join(cells))
    for kind, key in (("bit-flip agreement", "agreement"), ("pendulum DDPG torque error p99", "torque_err_p99")):
        for name in ("plain", "calibrated"):
            vals = [r[f"{name}_{key}"] for r in rows if f"{name}_{key}" in r and
                    (r["env"] == "bitflip") == (key == "agreement") and (key == "agreement" or r["mode"] == "scale")]
            print(f"{kind}, {name}: min {min(vals):.4g}, mean {np.mean(vals):.4g}, max {max(vals):.4g} "
                  f"over {len(vals)} agents")


if __name__ == "__main__":
    main()
