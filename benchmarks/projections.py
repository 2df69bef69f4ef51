"""``reproduce --dry-run``'s projections against the stages' measured times, stage by stage, on this machine.

    python -m benchmarks.projections --scale quick                      # every stage but the rover's
    python -m benchmarks.projections --scale quick --stages bitflip_shaped rover

For each training stage: the projection (``engine/calibrate.py``: a few seconds of each of the stage's graphs
run here), then the stage itself run by ``python -m sles_jax.reproduce --stages NAME`` into a temporary folder
(its time as ``stages.json`` records it), then their ratio.  The compile cache is off on both sides, so each
compiles as a first run would.  Prints a Markdown table with the device.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from sles_jax import reproduce as cli
from sles_jax.engine import codegen, tasks
from sles_jax.engine.results import device_description
from sles_jax.thesis import reproduce


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scale", default="quick", choices=reproduce.SCALES)
    p.add_argument("--stages", nargs="+", default=None, help="stage names (default: every training stage but the "
                                                             "rover's)")
    args = p.parse_args(argv)
    os.environ["SLES_COMPILE_CACHE"] = "off"
    codegen.configure(compile_cache=False)  # as the command line runs (its CPU devices), before JAX starts
    todo = [s for s in reproduce.stages(args.scale) if s.grid is not None and not tasks.get(s.grid.task).run
            and (s.name in args.stages if args.stages else s.name != "rover")]
    kind = reproduce.device_kind()
    print(f"device: {device_description()}; scale {args.scale}\n")
    print("| stage | agents | calibration s | projected | measured | measured / projected |")
    print("|---|---:|---:|---:|---:|---:|")
    for stage in todo:
        start = time.perf_counter()
        plan = reproduce.plan(stage, with_memory=False, calibrate=True)
        calibration_s = time.perf_counter() - start
        with tempfile.TemporaryDirectory() as tmp:
            cli.main(["--scale", args.scale, "--out", tmp, "--stages", stage.name, "--no-progress"])
            measured = json.loads((Path(tmp) / "stages.json").read_text())["stages"][stage.name]["seconds"]
        projected = plan.projected_s[kind]
        print(f"| {stage.name} | {sum(a for a, _ in plan.graphs):,} | {calibration_s:.0f} | {projected:.0f} s | "
              f"{measured:.0f} s | {measured / projected:.2f} |", flush=True)


if __name__ == "__main__":
    main()
