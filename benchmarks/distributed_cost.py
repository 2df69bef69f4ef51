"""Wall time of one grid run three ways on one machine (issue 28): one process, N local processes
(``--distributed``, one CPU device each), and N job-array slices (``--slice I/N``, one after another) + merge.

    python -m benchmarks.distributed_cost --grid pendulum_shaped --processes 2 --slices 4 \
        --set episodes=20 --set eval_every=10 --set eval_episodes=5 --seeds 1

Each way runs the same command line as a user would, in fresh processes, and is timed from launch to the
last exit (compilation included: each process and each slice compiles its own executable).  The results of
the three ways are compared (final returns, within 1e-4) before the table is printed.
"""
from __future__ import annotations

import argparse
import csv
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def launch(args, env=None):
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env={**os.environ, **(env or {})},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def finish(procs) -> None:
    for p in procs:
        if p.wait() != 0:
            sys.exit(f"a run failed:\n{p.stderr.read()}")


def returns(run_dir: Path) -> list[float]:
    with open(run_dir / "summary.csv") as f:
        return [float(r["final_return"]) for r in csv.DictReader(f)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--grid", default="pendulum_shaped")
    p.add_argument("--processes", type=int, default=2)
    p.add_argument("--slices", type=int, default=4)
    p.add_argument("--seeds")
    p.add_argument("--set", action="append", default=[])
    a = p.parse_args()
    common = ["sles_jax.sweep", "--grid", a.grid, "--no-progress", *(["--seeds", a.seeds] if a.seeds else []),
              *[x for s in a.set for x in ("--set", s)]]
    out = Path(tempfile.mkdtemp(prefix="distributed_cost_"))
    print(f"run directories in {out}", flush=True)
    times = {}
    start = time.perf_counter()
    finish([launch([*common, "--out", str(out / "one")])])
    times["one process (one CPU device per core)"] = time.perf_counter() - start
    print(f"one process: {times['one process (one CPU device per core)']:.1f} s", flush=True)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.perf_counter()
    finish([launch([*common, "--out", str(out / "many"), "--distributed", "--coordinator", f"127.0.0.1:{port}",
                    "--num-processes", str(a.processes), "--process-id", str(i)], {"SLES_CPU_DEVICES": "1"})
            for i in range(a.processes)])
    times[f"{a.processes} processes x 1 CPU device (--distributed)"] = time.perf_counter() - start
    print(f"{a.processes} processes: {time.perf_counter() - start:.1f} s", flush=True)
    start = time.perf_counter()
    for i in range(a.slices):
        finish([launch([*common, "--out", str(out / f"slice_{i}"), "--slice", f"{i}/{a.slices}"])])
    finish([launch(["sles_jax.merge", *(str(out / f"slice_{i}") for i in range(a.slices)), "--out",
                    str(out / "merged")])])
    times[f"{a.slices} slices one after another (--slice) + merge"] = time.perf_counter() - start
    base = returns(out / "one")
    for way in ("many", "merged"):
        worst = max(abs(x - y) for x, y in zip(base, returns(out / way)))
        assert worst <= 1e-4 * max(1.0, max(map(abs, base))), f"{way}: final returns differ by {worst}"
    from sles_jax.engine.results import device_description

    print(f"{a.grid} ({len(base)} agents; {' '.join(a.set)}) on {device_description()}; run directories in {out}")
    print("| how | wall s |\n|---|---:|")
    for how, s in times.items():
        print(f"| {how} | {s:.1f} |")


if __name__ == "__main__":
    main()
