"""Whether graphs that cannot fill a GPU gain from running side by side in processes of their own.

    python -m benchmarks.concurrency --task ddpg --agents 160 --processes 1 2 4

A thesis-scale stage's graph of a few hundred agents costs about the same per
step whatever its agents (the pendulum's 160: ~1.0 ms a step on an H100,
RESULTS.md): its step is bound by the kernels' launches and latency, not by
the work.  Then two graphs in two processes on one GPU might take little more
than one.  For each count P this starts P processes, each compiling
``benchmarks/throughput.py``'s graph of the task for ``--agents`` agents (a
share of the GPU's memory each: ``XLA_PYTHON_CLIENT_MEM_FRACTION``), waits
until all are compiled and warm, then lets them run ``--calls`` chunk calls
of ``--steps`` steps at once, and prints the processes' agent-steps per second
together (all their steps over the wall time from the first start to the last
end) and against one process's.  On the 2-core CPU the processes only share
its cores.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def worker(task: str, agents: int, steps: int, calls: int, barrier: Path, index: int, processes: int) -> None:
    """One process: its graph compiled and warm, then (once all ``processes`` are) ``calls`` chunk calls timed."""
    import jax

    from benchmarks.throughput import prepare
    from sles_jax.engine import codegen
    codegen.configure()
    _, chunk, carry, hp, _ = prepare(task, agents, steps, {"episodes": calls + 2}, chunks=calls + 1)
    carry, m = chunk(carry, hp)
    jax.block_until_ready(m)
    (barrier / f"ready-{index}").touch()
    while len(list(barrier.glob("ready-*"))) < processes:
        time.sleep(0.01)
    start = time.time()
    for _ in range(calls):
        carry, m = chunk(carry, hp)
    jax.block_until_ready(m)
    print(json.dumps({"start": start, "end": time.time(), "agent_steps": agents * steps * calls}), flush=True)


def together(task: str, agents: int, steps: int, calls: int, processes: int) -> float:
    """The agent-steps per second of ``processes`` processes running at once."""
    env = {**os.environ, "XLA_PYTHON_CLIENT_MEM_FRACTION": f"{0.8 / processes:.3f}"}
    with tempfile.TemporaryDirectory() as barrier:
        running = [subprocess.Popen([sys.executable, "-m", "benchmarks.concurrency", "--worker", str(i),
                                     "--task", task, "--agents", str(agents), "--steps", str(steps),
                                     "--calls", str(calls), "--barrier", barrier, "--processes", str(processes)],
                                    stdout=subprocess.PIPE, text=True, env=env) for i in range(processes)]
        outs = [p.communicate()[0] for p in running]
    if any(p.returncode for p in running):
        raise SystemExit(f"a worker of {processes} failed (exit {[p.returncode for p in running]})")
    rows = [json.loads(o.strip().splitlines()[-1]) for o in outs]
    return sum(r["agent_steps"] for r in rows) / (max(r["end"] for r in rows) - min(r["start"] for r in rows))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="ddpg")
    p.add_argument("--agents", type=int, default=160)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--calls", type=int, default=10)
    p.add_argument("--processes", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    p.add_argument("--barrier", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker is not None:
        worker(args.task, args.agents, args.steps, args.calls, Path(args.barrier), args.worker, args.processes[0])
        return
    from sles_jax.engine.results import device_description
    print(f"device: {device_description()}; {args.task}, {args.agents} agents a process, {args.calls} calls of "
          f"{args.steps} steps")
    print("| processes | agent-steps/s together | vs the first row |\n|---:|---:|---:|")
    one = None
    for n in args.processes:
        rate = together(args.task, args.agents, args.steps, args.calls, n)
        one = one or rate
        print(f"| {n} | {rate:,.0f} | {rate / one:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
