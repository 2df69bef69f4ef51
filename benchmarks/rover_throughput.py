"""Rover control steps per second, MJX and kinematic backends (random actions, no learning).

    python benchmarks/rover_throughput.py [--rovers 1024 4096 16384] [--steps 100] [--backend mjx kinematic]

Each control step is 0.1 s of simulated time (MJX: 5 physics steps of 0.02 s)
plus every sensor (MJX rays for the range finders).  All rovers are vmapped
in one compiled ``lax.scan`` of ``--steps`` steps; actions are uniform in
[-1, 1], drawn inside the graph.  Compilation and a warm call are excluded;
the time is the median of ``--repeats`` calls.  Prints a Markdown table.
"""
from __future__ import annotations

import argparse
import statistics
import time

import jax

import envs_mjx.rover as rover
from sles_jax.engine.results import device_description


def rate(agent: str, backend: str, rovers: int, steps: int, repeats: int) -> float:
    params = rover.default_params(agent, backend)
    keys = jax.random.split(jax.random.PRNGKey(0), rovers)
    states, _ = jax.jit(jax.vmap(lambda k: rover.reset(params, k)))(keys)

    def run(states, key):
        def one(states, k):
            actions = jax.random.uniform(k, (rovers, 2), minval=-1.0, maxval=1.0)
            states, obs, _ = jax.vmap(lambda s, a: rover.step(params, s, a, None))(states, actions)
            return states, obs[:, 0].mean()
        return jax.lax.scan(one, states, jax.random.split(key, steps))

    run = jax.jit(run, donate_argnums=0)
    states, out = run(states, jax.random.PRNGKey(1))  # compiles
    jax.block_until_ready(out)
    times = []
    for r in range(repeats):
        start = time.perf_counter()
        states, out = run(states, jax.random.PRNGKey(2 + r))
        jax.block_until_ready(out)
        times.append(time.perf_counter() - start)
    return rovers * steps / statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rovers", type=int, nargs="+", default=[1024, 4096, 16384])
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--backend", nargs="+", default=["mjx", "kinematic"])
    p.add_argument("--agent", nargs="+", default=["simple", "real"])
    args = p.parse_args()
    device = device_description()
    print("| backend | agent | rovers | control steps/s | device |\n|---|---|---:|---:|---|")
    for backend in args.backend:
        for agent in args.agent:
            for n in args.rovers:
                print(f"| {backend} | {agent} | {n} | {rate(agent, backend, n, args.steps, args.repeats):,.0f} | "
                      f"{device} |", flush=True)


if __name__ == "__main__":
    main()
