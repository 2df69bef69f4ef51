"""Evidence for issue 17: PBT and successive halving against random search, same agents, same agent-steps.

    nice -n 10 python -m benchmarks.search_evidence [--seeds 5] [--agents 16] [--tasks her pendulum]
        [--budget her=8000 --budget pendulum=6400] [--methods random sha pbt] [--out DIR]

Two tasks, each a grid with a search space beside it: DDQN + HER on bit-flip
with 20 random bits (``sweeps/search_her_bitflip.py``; score: the share of
greedy tests solved) and DDPG on the pendulum with the non-shaped reward
(``sweeps/search_pendulum_ddpg.py``; score: greedy test return).  For every
search seed each method searches the same space with ``--agents`` agents for
``--budget`` environment steps per agent (the same agent-steps), from the
same first population (one seed draws the same points).  A search's result
is the **held-out re-test** of the agent it picks (the best by its last
interval's greedy tests): ``retests`` x ``eval_episodes`` fresh greedy
episodes, so the pick's own noisy test does not flatter it.

Printed as Markdown: per task the table 3.1 defaults on ``--seeds`` seeds
(one plain sweep with the same budget), then per method every seed's
re-test, the mean, the paired difference to random search (same seed) with
the report's tested 95 % interval of a seed-paired difference
(``sles_jax.thesis.stats.interval``: Student's t over the per-seed
differences, whose coverage at 5 and 34 seeds ``tests/test_claims.py``
checks; its bootstrap draws from ``--boot-seed``), the verdict (better /
worse where the interval excludes 0, else undecided), the wall time of its searches and the number of
compilations of the search chunk.  Searches that differ only in their seed
share one executable, so a method compiles once for all its seeds.  Finished
searches in ``--out`` are read back, not rerun, so an interrupted run goes on.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import sweeps
from sles_jax import run_sweep
from sles_jax.engine import search as engine
from sles_jax.engine.results import device_description, read_csv
from sles_jax.thesis import stats

TASKS = {"her": "search_her_bitflip", "pendulum": "search_pendulum_ddpg"}


def paired_difference(a, b, seed: int) -> stats.Interval:
    """Mean and tested 95 % interval of ``a - b`` over the same seeds (module docstring)."""
    units = tuple(range(len(a)))
    return stats.interval(stats.mean_sample(a, units), stats.mean_sample(b, units), np.random.default_rng(seed))


def one_search(task: str, method: str, seed: int, agents: int, budget: int | None, out: Path) -> dict:
    """One search (or its record, if it already ran): the pick's re-test, wall time, compilations."""
    run_dir, record = out / f"{task}-{method}-{seed}", out / f"{task}-{method}-{seed}.json"
    if record.is_file() and json.loads(record.read_text()).get("budget") == budget:
        return json.loads(record.read_text())
    start = time.perf_counter()
    res = engine.run_search(sweeps.get(TASKS[task]), sweeps.space(TASKS[task]),
                            engine.Options(method=method, agents=agents, budget=budget, seed=seed),
                            out=run_dir, progress=False)
    row = {"task": task, "method": method, "seed": seed, "budget": budget, "retest": res.summary[res.best]["retest"],
           "score": res.summary[res.best]["score"], "wall_s": time.perf_counter() - start,
           "compile_s": res.compile_s, "train_s": res.train_s, "compile_count": res.compile_count,
           "set_line": res.set_line}
    record.write_text(json.dumps(row))
    return row


def defaults(task: str, seeds: int, budget: int | None, out: Path) -> np.ndarray:
    """The grid's own (table 3.1) config on ``seeds`` seeds for the same budget: each agent's last test."""
    run_dir, grid = out / (f"{task}-defaults" + (f"-{budget}" if budget else "")), sweeps.get(TASKS[task])
    if not (run_dir / "summary.csv").is_file():
        episodes = {"episodes": budget // grid.base["steps_per_episode"]} if budget else {}
        run_sweep(grid, out=run_dir, seeds=seeds, overrides=episodes, progress=False, checkpoint_every=None)
    key = "final_solved" if sweeps.space(TASKS[task]).score == "solved" else "final_return"
    return np.array([float(r[key]) for r in read_csv(run_dir / "summary.csv")])


def report(task: str, rows: list[dict], base: np.ndarray, methods: list[str], boot_seed: int) -> str:
    by = {m: {r["seed"]: r for r in rows if r["method"] == m} for m in methods}
    seeds = sorted(set.intersection(*(set(by[m]) for m in methods)))
    score = sweeps.space(TASKS[task]).score
    lines = [f"**{task}** (`{TASKS[task]}`, score: greedy {score}); table 3.1 defaults, last test per seed: "
             f"{', '.join(f'{x:.3f}' for x in base)} (mean {base.mean():.3f})", "",
             f"| method | held-out re-test of the pick, seeds {', '.join(map(str, seeds))} | mean | "
             "minus random: mean [95 % t, paired] | verdict | wall s (all seeds) | compilations |",
             "|---|---|---|---|---|---|---|"]
    for m in methods:
        v = [by[m][s]["retest"] for s in seeds]
        if m != "random" and "random" in by:
            d = paired_difference([by[m][s]["retest"] for s in seeds], [by["random"][s]["retest"] for s in seeds],
                                  boot_seed)
            verdict = "better" if d.low > 0 else "worse" if d.high < 0 else "undecided"
            diff = f"{d.value:+.3f} [{d.low:+.3f}, {d.high:+.3f}]"
        else:
            diff, verdict = "", ""
        lines.append(f"| {m} | {' / '.join(f'{x:.3f}' for x in v)} | {np.mean(v):.3f} | {diff} | {verdict} | "
                     f"{sum(by[m][s]['wall_s'] for s in seeds):.0f} | "
                     f"{sum(by[m][s]['compile_count'] for s in seeds)} for {len(seeds)} searches |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=5, help="independent search seeds 0..N-1")
    p.add_argument("--agents", type=int, default=16)
    p.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    p.add_argument("--budget", action="append", default=[], metavar="TASK=STEPS",
                   help="environment steps per agent for a task (default: the grid's episodes)")
    p.add_argument("--methods", nargs="+", default=list(engine.METHODS), choices=list(engine.METHODS))
    p.add_argument("--boot-seed", type=int, default=0, help="seeds the interval's bootstrap draws")
    p.add_argument("--out", type=Path, default=Path("runs/search_evidence"))
    args = p.parse_args(argv)
    budgets = {k: int(v) for k, v in (b.split("=", 1) for b in args.budget)}
    args.out.mkdir(parents=True, exist_ok=True)
    start, tables = time.perf_counter(), []
    for task in args.tasks:
        base, rows = defaults(task, args.seeds, budgets.get(task), args.out), []
        for seed in range(args.seeds):  # methods interleaved, so a change of load hits them alike
            for method in args.methods:
                rows.append(one_search(task, method, seed, args.agents, budgets.get(task), args.out))
                print(f"{task} {method} seed {seed}: held-out {rows[-1]['retest']:.3f}, "
                      f"{rows[-1]['wall_s']:.0f} s", flush=True)
        tables.append(report(task, rows, base, args.methods, args.boot_seed))
    print(f"\n{args.agents} agents per search, seeds 0-{args.seeds - 1}, budgets "
          f"{budgets or 'the grids’'} steps per agent; {device_description()}; "
          f"this run {time.perf_counter() - start:.0f} s wall (searches read back from --out keep their "
          "recorded wall time in the tables)\n")
    print("\n\n".join(tables))


if __name__ == "__main__":
    main()
