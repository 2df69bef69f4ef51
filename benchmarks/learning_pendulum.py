"""Learning check: an actor-critic learner solves the standard pendulum, judged by Gymnasium's own Pendulum-v1.

    python benchmarks/learning_pendulum.py [--out DIR] [--seeds 8] [--set KEY=VALUE ...] [--require -200]

e.g. ``--set algorithm=td3 --set ou_theta=1 --set ou_sigma=0.1`` (TD3 with its paper's Gaussian
exploration) or ``--set algorithm=sac --set exploration=auto`` (SAC sampling its own policy).

Training (sles-jax, all seeds in one graph): DDPG + OU (theta 0.15, sigma 0.2)
+ EXPR + shaped reward (= Pendulum-v1's reward), torque +-2 N*m, 200-step
episodes, 100 episodes = 20 000 steps per agent, batch 64, hidden 64/128,
actor and critic lr 1e-3, gamma 0.98, tau 0.005, 1 000 warm-up steps.
Evaluation: every seed's final greedy policy, loaded with ``load_policy``,
drives ``gymnasium.make("Pendulum-v1")`` for 100 episodes (reset seeds
0..99).  The claim holds if the mean over all seeds of the 100-episode mean
return is >= ``--require`` (default -200; RL-Zoo reports -152 +- 94 for DDPG); each seed is listed.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium
import numpy as np

from sles_jax import Grid, load_policy, run_sweep
from sles_jax.engine.config import ConfigError, parse_set
from sles_jax.engine.results import write_csv

GRID = Grid(
    name="ddpg_pendulum_standard",
    description="DDPG+OU+EXPR on Pendulum-v1 (torque 2, 200 steps), 20 000 steps",
    base={"env": "pendulum", "algorithm": "ddpg", "exploration": "ou", "reward": "shaped", "max_torque": 2.0,
          "steps_per_episode": 200, "episodes": 100, "eval_every": 10, "eval_episodes": 10, "batch_size": 64,
          "tau": 0.005, "warmup_steps": 1000},
    seeds=8,
)


def gym_returns(policy, episodes: int = 100) -> np.ndarray:
    env = gymnasium.make("Pendulum-v1")
    out = []
    for k in range(episodes):
        obs, _ = env.reset(seed=k)
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, _ = env.step(policy(obs))
            total += r
            done = terminated or truncated
        out.append(total)
    return np.array(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None)
    p.add_argument("--seeds", type=int, default=GRID.seeds)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    p.add_argument("--require", type=float, default=-200.0, help="the mean Pendulum-v1 return that passes")
    args = p.parse_args()
    try:
        overrides = dict(parse_set(item) for item in args.set)
        res = run_sweep(GRID, out=args.out, seeds=args.seeds, overrides=overrides, progress=False)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    rows = []
    for i, cfg in enumerate(res.configs):
        returns = gym_returns(load_policy(res.run_dir, i))
        rows.append({"seed": cfg.seed, "gym_mean": returns.mean(), "gym_std": returns.std(),
                     "in_graph_final": res.summary[i]["final_return"]})
        print(f"seed {cfg.seed}: Pendulum-v1 return over 100 episodes {returns.mean():8.1f} +- {returns.std():5.1f}")
    write_csv(Path(res.run_dir) / "gym_eval.csv", rows)
    means = np.array([r["gym_mean"] for r in rows])
    algorithm, steps = res.configs[0].algorithm, res.configs[0].episodes * res.configs[0].steps_per_episode
    verdict = "PASS" if means.mean() >= args.require else "FAIL"
    print(f"{verdict}: {algorithm}, mean over {len(rows)} seeds {means.mean():.1f} (>= {args.require:g} required); "
          f"{(means >= args.require).sum()}/{len(rows)} seeds individually >= {args.require:g}; after {steps:,} steps")


if __name__ == "__main__":
    main()
