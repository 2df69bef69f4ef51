"""Agent-steps per second of the training graph (one env step + one gradient step per agent-step).

    python benchmarks/throughput.py                   # 1, 64, 1024 agents
    python benchmarks/throughput.py --agents 1 64 --steps 50

DDQN + EXPR + EG on shaped bit-flip (n = 12), batch 64, hidden 64/128,
gradient steps from the first step on (no warm-up) and no evaluation inside
the timed chunks.  Compilation and a first warm chunk are excluded; the time
is the median over ``--repeats`` chunk calls of ``--steps`` steps each.
Prints a Markdown table row per agent count, with the device.
"""
from __future__ import annotations

import argparse
import statistics
import time

import jax
import numpy as np

from sles_jax.config import Config, group_configs, stack_hparams
from sles_jax.results import device_description
from sles_jax.train import make_train


def measure(agents: int, steps: int, repeats: int) -> tuple[float, float]:
    episodes = repeats + 2  # one warm-up chunk, `repeats` timed ones, one with the final evaluation
    cfg = Config(n=12, batch_size=64, episodes=episodes, steps_per_episode=steps, eval_every=episodes,
                 warmup_steps=0)
    [(static, _, configs)] = group_configs([cfg.replace(seed=i) for i in range(agents)])
    train = make_train(static)
    hp = jax.device_put(stack_hparams(configs))
    carry = train.init(hp, jax.vmap(jax.random.PRNGKey)(hp.seed))
    start = time.perf_counter()
    chunk = train.chunk.lower(carry, hp).compile()
    compile_s = time.perf_counter() - start
    carry, m = chunk(carry, hp)
    jax.block_until_ready(m)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        carry, m = chunk(carry, hp)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - start)
    assert np.isfinite(np.asarray(m["loss"])).all()
    return agents * steps / statistics.median(times), compile_s


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agents", type=int, nargs="+", default=[1, 64, 1024])
    p.add_argument("--steps", type=int, default=200, help="env steps per timed chunk")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    device = device_description()
    print(f"| agents | agent-steps/s | compile s | device |\n|---:|---:|---:|---|")
    for agents in args.agents:
        rate, compile_s = measure(agents, args.steps, args.repeats)
        print(f"| {agents} | {rate:,.0f} | {compile_s:.1f} | {device} |", flush=True)


if __name__ == "__main__":
    main()
