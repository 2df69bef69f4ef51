"""DDPG on the pendulum: sles-jax against two anchors, side by side in one run on one machine.

    pip install torch stable-baselines3 rejax "gymnax<1.0"   # anchor-only dependencies
    python benchmarks/anchors.py --agents 1 64 1024 --steps 2000

* ``sles-jax``: ``benchmarks/throughput.py``'s ddpg task (thesis networks 64/128,
  batch 64, one env step + one critic and one actor update per agent-step).
* ``sb3``: Stable-Baselines3 DDPG on Gymnasium ``Pendulum-v1``, CPU, one thread,
  the same networks, batch 64, one gradient step per env step (one agent only:
  SB3 trains one agent per process).
* ``rejax``: rejax's TD3 configured as close to DDPG as it allows -- policy
  delay 1, no target-policy noise, Gaussian exploration noise, batch 64, ReLU,
  one env per agent -- on gymnax ``Pendulum-v1``, ``jax.vmap`` over agents.
  rejax fixes its hidden layers at 64/64 and keeps TD3's two critics (its loss
  unpacks exactly two).  Its evaluation callback is disabled.

All rates are agent-steps per second with compilation (JAX) and learning starts
excluded.  Prints a Markdown table with the ratio of sles-jax to each anchor.
"""
from __future__ import annotations

import argparse
import time

import jax

from benchmarks.throughput import measure
from sles_jax.engine.results import device_description


def sb3_rate(steps: int) -> float:
    import gymnasium
    import torch
    from stable_baselines3 import DDPG

    torch.set_num_threads(1)
    model = DDPG("MlpPolicy", gymnasium.make("Pendulum-v1"), batch_size=64, learning_starts=100,
                 train_freq=1, gradient_steps=1, policy_kwargs={"net_arch": [64, 128]}, device="cpu", seed=0)
    model.learn(200)  # fills learning_starts, builds everything
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def rejax_rate(agents: int, steps: int) -> float:
    from rejax import TD3

    algo = TD3.create(env="Pendulum-v1", policy_delay=1, target_noise=0.0, target_noise_clip=0.0,
                      exploration_noise=0.2, batch_size=64, num_envs=1, fill_buffer=64, buffer_size=max(steps, 1024),
                      learning_rate=1e-3, gamma=0.98, polyak=0.999, total_timesteps=steps, eval_freq=steps,
                      skip_initial_evaluation=True, actor_kwargs={"activation": "relu"},
                      critic_kwargs={"activation": "relu"})
    algo = algo.replace(eval_callback=lambda algo, ts, rng: ())
    keys = jax.random.split(jax.random.PRNGKey(0), agents)
    train = jax.jit(jax.vmap(algo.train)).lower(keys).compile()
    jax.block_until_ready(train(keys))  # warm
    start = time.perf_counter()
    jax.block_until_ready(train(keys))
    return agents * steps / (time.perf_counter() - start)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agents", type=int, nargs="+", default=[1, 64, 1024])
    p.add_argument("--steps", type=int, default=2000, help="env steps per agent for rejax and SB3")
    p.add_argument("--no-sb3", action="store_true")
    args = p.parse_args()
    device = device_description()
    sb3 = None if args.no_sb3 else sb3_rate(args.steps)
    print("| agents | sles-jax | rejax TD3~DDPG | SB3 DDPG (1 CPU thread, 1 agent) | sles/rejax | sles/SB3 | device |")
    print("|---:|---:|---:|---:|---:|---:|---|")
    for agents in args.agents:
        ours, _ = measure("ddpg", agents, steps=200, repeats=3)
        theirs = rejax_rate(agents, args.steps)
        sb3_cell = f"{sb3:,.0f}" if sb3 else "-"
        ratio_sb3 = f"{ours / sb3:,.0f}x" if sb3 else "-"
        print(f"| {agents} | {ours:,.0f} | {theirs:,.0f} | {sb3_cell} | {ours / theirs:.2f}x | {ratio_sb3} | {device} |",
              flush=True)


if __name__ == "__main__":
    main()
