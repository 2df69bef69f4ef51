"""A grid's graphs fused into one executable against the same graphs run one after another, side by side.

    python benchmarks/fuse_cost.py --grid pendulum_shaped [--seeds 1] [--set KEY=VALUE ...] [--repeats 1]

Runs the grid both ways (``run_sweep(..., fuse=True)`` and ``fuse=False``), alternating, ``--repeats``
times each, and prints per way the compile seconds, the training seconds (what ``config.json`` records
per graph, summed over the grid) and the wall time of the whole ``run_sweep`` call, with the device.
It also checks that both ways gave every agent the same results (the largest difference of any curve).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import sweeps
from sles_jax import run_sweep
from sles_jax.engine.config import ConfigError, parse_set
from sles_jax.engine.results import device_description


def timed(grid, seeds, overrides, fuse: bool, out: Path) -> dict:
    start = time.perf_counter()
    res = run_sweep(grid, out=out, seeds=seeds, overrides=overrides, progress=False, checkpoint_every=None,
                    fuse=fuse)
    wall = time.perf_counter() - start
    graphs = json.loads((res.run_dir / "config.json").read_text())["graphs"]
    # apart, the graphs compile side by side (runner.compile_batches): each one's compile_s runs from the first
    # lowering to its own last program, so the longest is the compilation's wall time
    compile_s = graphs[0]["compile_s"] if fuse else max(g["compile_s"] for g in graphs)
    return {"wall": wall, "compile": compile_s, "train": sum(g["train_s"] for g in graphs),
            "compilations": res.compile_count, "graphs": len(graphs), "curves": res.curves}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--grid", default="pendulum_shaped")
    p.add_argument("--seeds", type=int, default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--repeats", type=int, default=1)
    args = p.parse_args()
    try:
        grid = sweeps.get(args.grid)
        overrides = dict(parse_set(item) for item in args.set)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    runs = {True: [], False: []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for fuse in (True, False):
                runs[fuse].append(timed(grid, args.seeds, overrides, fuse, Path(tmp) / f"{fuse}-{r}"))
    diff = max(float(np.nanmax(np.abs(runs[True][0]["curves"][k].astype(float) - runs[False][0]["curves"][k])))
               if runs[True][0]["curves"][k].size else 0.0 for k in runs[True][0]["curves"])
    print(f"{args.grid} {' '.join(args.set)} --seeds {args.seeds or grid.seeds}; {runs[True][0]['graphs']} graphs; "
          f"{device_description()}; median of {args.repeats}")
    print("| way | compilations | compile s | training s | run_sweep wall s |")
    print("|---|---:|---:|---:|---:|")
    for fuse, label in ((True, "fused (one executable)"), (False, "one graph after another")):
        med = {k: statistics.median(r[k] for r in runs[fuse]) for k in ("compile", "train", "wall")}
        print(f"| {label} | {runs[fuse][0]['compilations']} | {med['compile']:.1f} | {med['train']:.1f} | "
              f"{med['wall']:.1f} |")
    print(f"largest difference of any curve between the two ways: {diff:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
