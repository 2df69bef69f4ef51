"""Every preset (``sles_jax/engine/presets.py``) judged as a user meets it: nothing set but the env and the learner.

    python benchmarks/presets.py [--presets NAME ...] [--seeds 8] [--first-seed 100] [--episodes 100]
        [--out benchmarks/results/presets] [--runs /tmp/sles-presets]

Each preset trains ``python -m sles_jax.sweep --grid defaults --set env=ENV --set algorithm=ALGO`` with
``--seeds`` training seeds from ``--first-seed`` (100..107: none of them tuned on), all in one graph, and
each seed's greedy policy (its best test's where the preset sets ``keep_best``) is judged by ``python -m
sles_jax.evaluate`` in the task's reference
environment (Gymnasium's of the same name; InvertedPendulum-v5 for Brax's model of it) for ``--episodes``
episodes on reset seeds 10 000.. (nothing in training draws from Gymnasium's generator).  Printed per
preset: the per-seed means, their mean with the 95 % t interval over seeds (the row's ``result`` string),
and PASS where the mean reaches the task's bar (Gymnasium's ``reward_threshold``: CartPole 475, Acrobot
-100, InvertedPendulum 950; -200 for Pendulum).  ``OUT/presets.csv`` gets one row per seed (a rerun of a
preset replaces its rows); ``RUNS/NAME/`` keeps each run directory (``python -m sles_jax.evaluate RUNS/NAME
--video DIR`` to watch it).
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

import sweeps
from sles_jax import evaluate as evaluation, run_sweep
from sles_jax.engine import presets
from sles_jax.engine.config import ConfigError
from sles_jax.engine.results import device_description, read_csv, write_csv

BARS = {"CartPole-v1": 475.0, "Acrobot-v1": -100.0, "Pendulum-v1": -200.0, "InvertedPendulum-v5": 950.0}


def judge(preset: presets.Preset, seeds: int, first_seed: int, episodes: int, runs: Path) -> list[dict]:
    """One row per training seed: its policy's mean return over ``episodes`` held-out resets."""
    run_dir = runs / preset.name
    if run_dir.exists():
        shutil.rmtree(run_dir)
    start = time.perf_counter()
    res = run_sweep(sweeps.get("defaults"), out=run_dir, seeds=seeds, progress=False, checkpoint_every=None,
                    overrides={"env": preset.env, "algorithm": preset.algorithm, "seed": first_seed})
    train_s = time.perf_counter() - start
    assert all(c.preset == preset.name for c in res.configs), "the run did not take its preset"
    rows = evaluation.evaluate(Path(res.run_dir), None, episodes, evaluation.FIRST_SEED)
    steps = res.configs[0].episodes * res.configs[0].steps_per_episode * res.configs[0].actors
    return [{"preset": preset.name, "env": preset.env, "algorithm": preset.algorithm, "judged_in": r["env"],
             "seed": c.seed, "env_steps": steps, "mean_return": round(r["mean_return"], 2),
             "train_s": round(train_s, 1), "device": device_description()} for c, r in zip(res.configs, rows)]


def result(rows: list[dict]) -> str:
    """The preset's ``result`` string for ``sles_jax/engine/presets.py``: the mean of its seeds' means with the
    95 % t interval over seeds, and PASS / FAIL against the task's bar (``tests/test_presets.py`` checks each
    row's against ``presets.csv``)."""
    values = np.array([r["mean_return"] for r in rows])
    low, high = evaluation.interval(values)
    bar = BARS.get(rows[0]["judged_in"])
    mark = "no bar" if bar is None else ("PASS" if values.mean() >= bar else "FAIL") + f" (bar {bar:g})"
    return (f"{len(values)} seeds x {int(rows[0]['env_steps']):,} steps, in {rows[0]['judged_in']}: "
            f"{values.mean():.1f} [{low:.1f}, {high:.1f}], {mark}")


def verdict(rows: list[dict]) -> str:
    """The preset's line: its learner and env, the per-seed means, its :func:`result` and the training time."""
    per_seed = ", ".join(f"{r['mean_return']:.1f}" for r in rows)
    return (f"{rows[0]['preset']}: {rows[0]['algorithm']} on {rows[0]['env']}, per seed {per_seed}; "
            f"{result(rows)}; trained in {rows[0]['train_s']:.0f} s on {rows[0]['device']}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--presets", nargs="+", default=list(presets.BY_NAME), metavar="NAME")
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--first-seed", type=int, default=100)
    p.add_argument("--episodes", type=int, default=100, help="held-out Gymnasium episodes per seed")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/presets"))
    p.add_argument("--runs", type=Path, default=Path("/tmp/sles-presets"), help="where the runs are kept")
    args = p.parse_args(argv)
    try:
        for name in args.presets:
            if name not in presets.BY_NAME:
                raise ConfigError(f"invalid preset {name!r}: allowed are {', '.join(presets.BY_NAME)}")
        args.out.mkdir(parents=True, exist_ok=True)
        table = args.out / "presets.csv"
        for name in args.presets:
            rows = judge(presets.BY_NAME[name], args.seeds, args.first_seed, args.episodes, args.runs)
            print(verdict(rows), flush=True)
            kept = [r for r in (read_csv(table) if table.is_file() else []) if r["preset"] != name]
            write_csv(table, kept + rows)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
