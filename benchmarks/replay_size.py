"""Our TD3's rate against the size of its replay memory, in one process, interleaved.

    python -m benchmarks.replay_size [--actors 64] [--slots 64000 499968] [--rounds 3]

The anchors' TD3 (``benchmarks/anchors.py``'s settings, one agent, ``--actors``
environments, one gradient step per vector step) with each memory size, every
graph compiled first and then timed chunk after chunk in turn (200 steps each),
so a noisy machine's slow spells fall on all sizes alike.  Our uniform memory
draws a minibatch of indices with replacement (``algorithms/replay/uniform.py``),
O(batch) whatever its size; rejax draws without replacement over its whole
memory, O(size) -- which is why ``anchors.py`` states rejax's memory size.
"""
from __future__ import annotations

import argparse
import time

import jax

from benchmarks.anchors import our_settings
from benchmarks.throughput import prepare
from sles_jax.engine import codegen
from sles_jax.engine.results import device_description


def main() -> None:
    codegen.configure()  # as a sweep runs
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--actors", type=int, default=64)
    p.add_argument("--slots", type=int, nargs="+", default=[64_000, 499_968], help="memory sizes, each >= 64")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    for value, name, least in [(args.actors, "--actors", 1), (args.rounds, "--rounds", 1),
                               *((n, "--slots", 64) for n in args.slots)]:
        if value < least:
            p.error(f"invalid {name} {value}: must be >= {least}")
    steps, graphs = 200, []
    for slots in args.slots:
        episodes = -(-slots // (steps * args.actors)) + 1  # enough episodes that the memory is `slots` long
        _, chunk, carry, hp, _ = prepare("td3", 1, steps, {**our_settings("td3", args.actors), "capacity": slots,
                                                           "episodes": episodes}, chunks=args.rounds + 1)
        carry, m = chunk(carry, hp)  # warm
        jax.block_until_ready(m)
        graphs.append([slots, chunk, carry, hp, []])
    for _ in range(args.rounds):
        for graph in graphs:
            slots, chunk, carry, hp, rates = graph
            start = time.perf_counter()
            graph[2], m = chunk(carry, hp)
            jax.block_until_ready(m)
            rates.append(steps * args.actors / (time.perf_counter() - start))
    print(f"our TD3, 1 agent, {args.actors} actors, env-steps/s per 200-step chunk, rounds interleaved; "
          f"device: {device_description()}\n\n| memory slots | held | rounds |\n|---:|---:|---|")
    for slots, _, carry, _, rates in graphs:
        held = jax.tree.leaves(carry.agents.replay.data)[0].shape[1]
        print(f"| {slots:,} | {held:,} | " + ", ".join(f"{r:,.0f}" for r in rates) + " |")


if __name__ == "__main__":
    main()
