"""This checkout's training graph against another checkout's, side by side in one run.

    git worktree add --detach ../base 981c83a        # e.g. main before issue 19
    python -m benchmarks.versus ../base --task ddqn ddpg --agents 64 1024 --rounds 3
    python -m benchmarks.versus ../base --task ddpg --set algorithm=td3 --agents 1 64

Each round measures every (task, agents) once in each checkout, alternating
which goes first, each in a fresh process running that checkout's own
``benchmarks/throughput.py`` (its compiled chunk, median of ``--repeats``
timed chunk calls).  Prints each side's median rate and the median and range
of the per-round ratios (this / other), so a loaded machine shows as spread.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

from sles_jax.engine.results import device_description

HERE = Path(__file__).resolve().parents[1]


def rate(checkout: Path, task: str, agents: int, steps: int, repeats: int, sets: list) -> float:
    """Agent-steps/s of ``checkout``'s throughput.py for one task and agent count, in a fresh process."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(checkout), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "benchmarks/throughput.py", "--task", task, "--agents", str(agents),
                          "--steps", str(steps), "--repeats", str(repeats), *(a for s in sets for a in ("--set", s))],
                         cwd=checkout, env=env, capture_output=True, text=True, check=True).stdout
    [row] = [line for line in out.splitlines() if line.startswith(f"| {task} | {agents} |")]
    return float(row.split("|")[3].replace(",", ""))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("other", type=Path, help="the other checkout (a git worktree of an earlier commit)")
    p.add_argument("--task", nargs="+", default=["ddqn", "ddpg"])
    p.add_argument("--agents", type=int, nargs="+", default=[64, 1024])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field on both sides (e.g. --task ddpg --set algorithm=td3)")
    args = p.parse_args()
    if not (args.other / "benchmarks" / "throughput.py").is_file():
        sys.exit(f"error: {args.other} is not a sles-jax checkout (no benchmarks/throughput.py)")
    other = args.other.resolve()
    print(f"this: {HERE}; other: {other}; sets: {args.set}; device: {device_description()}\n")
    print("| task | agents | other agent-steps/s | this agent-steps/s | this / other | per-round ratios |")
    print("|---|---:|---:|---:|---:|---|")
    for task in args.task:
        for agents in args.agents:
            ours, theirs = [], []
            for r in range(args.rounds):
                for side in ((HERE, other) if r % 2 == 0 else (other, HERE)):
                    (ours if side == HERE else theirs).append(rate(side, task, agents, args.steps, args.repeats, args.set))
            ratios = [a / b for a, b in zip(ours, theirs)]
            print(f"| {task} | {agents} | {statistics.median(theirs):,.0f} | {statistics.median(ours):,.0f} | "
                  f"{statistics.median(ratios):.2f}x | {', '.join(f'{x:.2f}' for x in ratios)} |", flush=True)


if __name__ == "__main__":
    main()
