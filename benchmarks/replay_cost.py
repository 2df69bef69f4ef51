"""Cost of the replay memories per learning step, side by side in one run: EXPR, PPROP, PRANK, HER.

    python benchmarks/replay_cost.py [--agents 1024] [--repeats 3]

Each memory runs in a graph of its own (``benchmarks/throughput.py``'s
``measure``; one env step + one gradient step per agent-step) with the replay
memory as large as the thesis protocol makes it: the DDQN bit-flip task
(n = 12) with 50 x 200 = 10 000 slots, the DDPG pendulum with 250 x 300 =
75 000 slots.  Prints seconds per learning step of all agents and the ratio
to EXPR (the thesis found PPROP much slower; the goal here is <= 1.5x).
"""
from __future__ import annotations

import argparse

from benchmarks.throughput import measure
from sles_jax.engine.results import device_description

MEMORIES = {"EXPR": {}, "PPROP": {"replay": "pprop"}, "PRANK": {"replay": "prank"},
            "HER": {"hindsight": "her"}, "HERGD(PPROP)": {"replay": "pprop", "hindsight": "hergd"}}
SIZES = {"ddqn": {"episodes": 50, "steps": 200}, "ddpg": {"episodes": 250, "steps": 300}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agents", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    device = device_description()
    print("| task | memory | slots | ms per learning step | x EXPR | agent-steps/s | device |")
    print("|---|---|---:|---:|---:|---:|---|")
    for task, size in SIZES.items():
        base = None
        for name, overrides in MEMORIES.items():
            rate, _ = measure(task, args.agents, size["steps"], args.repeats,
                              {**overrides, "episodes": size["episodes"]})
            ms = 1000 * args.agents / rate
            base = base or ms
            print(f"| {task} | {name} | {size['episodes'] * size['steps']:,} | {ms:.3f} | {ms / base:.2f} | "
                  f"{rate:,.0f} | {device} |", flush=True)


if __name__ == "__main__":
    main()
