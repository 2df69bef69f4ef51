"""PBT and successive halving against random search, with the same agents and agent-steps (issue 17).

    nice -n 10 python benchmarks/search_compare.py [--seeds 5] [--agents 16] [--tasks her pendulum]
                                                   [--methods random sha pbt] [--out DIR]

Two tasks, each a grid with a search space beside it: DDQN + HER on bit-flip
with 20 random bits (``sweeps/search_her_bitflip.py``, score: share of greedy
tests solved) and DDPG on the pendulum with the non-shaped reward
(``sweeps/search_pendulum_ddpg.py``, score: greedy test return).  For every
search seed, each method searches the same space with ``--agents`` agents for
the grid's episodes -- the same agent-steps -- starting from the same first
population (the same seed draws the same points).  A search's result is the
**held-out re-test** of the agent it picks (the best by its last interval's
greedy tests): ``retests`` x ``eval_episodes`` fresh greedy episodes, so the
pick's own noisy test does not flatter it.  Per task and method: every seed's
value, the mean with a 95 % t-interval over the seeds, the paired difference
to random search (same seed) with its t-interval, and the verdict (better /
worse where the interval excludes 0, else undecided); wall times and
compilations.  The table 3.1 defaults of each grid (``--seeds`` agents, one
graph) run first, to show where they stand.  Finished searches in ``--out``
are read back, not rerun, so an interrupted comparison continues.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import sweeps
from sles_jax import run_sweep
from sles_jax.engine.results import read_csv, write_csv
from sles_jax.search import run_search

TASKS = {"her": "search_her_bitflip", "pendulum": "search_pendulum_ddpg"}
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}


def interval(values) -> tuple[float, float, float]:
    """Mean and 95 % t-interval over independent values."""
    v = np.asarray(values, np.float64)
    half = T95.get(len(v) - 1, 1.96) * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else np.inf
    return v.mean(), v.mean() - half, v.mean() + half


def one_search(task: str, method: str, seed: int, agents: int, out: Path) -> dict:
    run_dir = out / f"{task}-{method}-{seed}"
    if not (run_dir / "summary.csv").is_file():
        grid = sweeps.get(TASKS[task])
        run_search(grid, sweeps.space(TASKS[task]), out=run_dir, progress=False, method=method, agents=agents,
                   seed=seed)
    meta = json.loads((run_dir / "config.json").read_text())
    best = read_csv(run_dir / "summary.csv")[meta["best"]]
    return {"task": task, "method": method, "seed": seed, "retest": float(best["retest"]),
            "score": float(best["score"]), "train_s": meta["train_s"], "compile_s": meta["compile_s"],
            "compile_count": meta["compile_count"], "set_line": meta["set_line"]}


def defaults(task: str, seeds: int, out: Path) -> np.ndarray:
    """The grid's own (table 3.1) config on ``seeds`` seeds: each agent's last greedy test."""
    run_dir = out / f"{task}-defaults"
    grid = sweeps.get(TASKS[task])
    if not (run_dir / "summary.csv").is_file():
        run_sweep(grid, out=run_dir, seeds=seeds, progress=False, checkpoint_every=None)
    rows = read_csv(run_dir / "summary.csv")
    key = "final_solved" if sweeps.space(TASKS[task]).score == "solved" else "final_return"
    return np.array([float(r[key]) for r in rows])


def report(rows: list[dict], base: dict, methods: list[str]) -> None:
    for task in dict.fromkeys(r["task"] for r in rows):
        mean, lo, hi = interval(base[task])
        print(f"\n{task} ({TASKS[task]}): table 3.1 defaults {mean:.3f} [{lo:.3f}, {hi:.3f}] "
              f"(seeds {np.round(base[task], 3).tolist()})")
        print(f"{'method':<8} {'per-seed held-out score of the pick':<44} {'mean [95% t]':<26} "
              f"{'minus random (paired) [95% t]':<32} verdict  train s/search  compile s  compilations")
        by = {m: {r["seed"]: r for r in rows if r["task"] == task and r["method"] == m} for m in methods}
        seeds = sorted(set.intersection(*(set(by[m]) for m in methods)))
        for m in methods:
            v = [by[m][s]["retest"] for s in seeds]
            mean, lo, hi = interval(v)
            line = f"{m:<8} {' '.join(f'{x:7.3f}' for x in v):<44} {mean:8.3f} [{lo:7.3f}, {hi:7.3f}]  "
            if m != "random" and "random" in by:
                d = interval([by[m][s]["retest"] - by["random"][s]["retest"] for s in seeds])
                verdict = "better" if d[1] > 0 else "worse" if d[2] < 0 else "undecided"
                line += f"{d[0]:8.3f} [{d[1]:7.3f}, {d[2]:7.3f}]        {verdict:<9}"
            else:
                line += " " * 41
            line += (f"{np.mean([by[m][s]['train_s'] for s in seeds]):8.1f}  "
                     f"{max(by[m][s]['compile_s'] for s in seeds):9.1f}  "
                     f"{sum(by[m][s]['compile_count'] for s in seeds)} for {len(seeds)} searches")
            print(line)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--agents", type=int, default=16)
    p.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    p.add_argument("--methods", nargs="+", default=["random", "sha", "pbt"])
    p.add_argument("--out", type=Path, default=Path("runs/search_compare"))
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    start, rows, base = time.perf_counter(), [], {}
    for task in args.tasks:
        base[task] = defaults(task, args.seeds, args.out)
        for seed in range(args.seeds):  # methods interleaved, so a change of load hits them alike
            for method in args.methods:
                rows.append(one_search(task, method, seed, args.agents, args.out))
                print(f"{task} {method} seed {seed}: held-out {rows[-1]['retest']:.3f}, "
                      f"{rows[-1]['train_s']:.0f} s", flush=True)
                write_csv(args.out / "results.csv", rows)
    report(rows, base, args.methods)
    print(f"\n{time.perf_counter() - start:.0f} s in all")


if __name__ == "__main__":
    main()
