"""Learning check: a learner solves the standard pendulum with its own defaults, judged by Gymnasium's Pendulum-v1.

    python benchmarks/learning_pendulum.py --set algorithm=td3 [--out DIR] [--seeds 8] [--set KEY=VALUE ...]
        [--require -170] [--require-each -200]

The task is fixed: Gymnasium's Pendulum-v1 (the shaped reward is its reward), torque +-2 N*m, 200-step
episodes, 100 episodes = 20 000 steps per agent, a greedy test of 10 episodes after every 10th.  The
learner is ``--set algorithm=...`` with nothing else set: its own defaults (``python -m sles_jax.sweep
--list``), e.g. TD3's and SAC's papers'; further ``--set`` change them (``--set exploration=ou``).  All
seeds train in one graph.  Evaluation: every seed's final greedy policy, loaded with ``load_policy``,
drives ``gymnasium.make("Pendulum-v1")`` for 100 episodes on reset seeds 0..99, which nothing in training
draws from.  PASS if the mean over seeds of the 100-episode means is >= ``--require`` (default -170) and
every seed's is >= ``--require-each`` (default -200; RL-Zoo reports -152 +- 94 for DDPG); each seed is listed.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks/ is a package of the root

from benchmarks.learning_gymnax import gym_returns  # noqa: E402
from sles_jax import Grid, load_policy, run_sweep  # noqa: E402
from sles_jax.engine.config import ConfigError, parse_set  # noqa: E402
from sles_jax.engine.results import device_description, write_csv  # noqa: E402

GRID = Grid(
    name="pendulum_standard",
    description="a learner with its own defaults on Pendulum-v1 (torque 2, 200 steps), 20 000 steps",
    base={"env": "pendulum", "reward": "shaped", "max_torque": 2.0, "steps_per_episode": 200, "episodes": 100,
          "eval_every": 10, "eval_episodes": 10},
    seeds=8,
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None)
    p.add_argument("--seeds", type=int, default=GRID.seeds)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    p.add_argument("--require", type=float, default=-170.0, help="the mean Pendulum-v1 return that passes")
    p.add_argument("--require-each", type=float, default=-200.0, help="the return every seed must reach")
    args = p.parse_args()
    try:
        overrides = dict(parse_set(item) for item in args.set)
        if "algorithm" not in overrides:
            raise ConfigError("give the learner: --set algorithm=ddpg | td3 | sac (its own defaults train)")
        start = time.perf_counter()
        res = run_sweep(GRID, out=args.out, seeds=args.seeds, overrides=overrides, progress=False)
        train_s = time.perf_counter() - start
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    rows = []
    for i, cfg in enumerate(res.configs):
        returns = gym_returns(load_policy(res.run_dir, i), "Pendulum-v1")
        rows.append({"seed": cfg.seed, "gym_mean": returns.mean(), "gym_std": returns.std(),
                     "in_graph_final": res.summary[i]["final_return"]})
        print(f"seed {cfg.seed}: Pendulum-v1 return over 100 episodes {returns.mean():8.1f} +- {returns.std():5.1f}")
    write_csv(Path(res.run_dir) / "gym_eval.csv", rows)
    means = np.array([r["gym_mean"] for r in rows])
    algorithm, steps = res.configs[0].algorithm, res.configs[0].episodes * res.configs[0].steps_per_episode
    verdict = "PASS" if means.mean() >= args.require and means.min() >= args.require_each else "FAIL"
    print(f"{verdict}: {algorithm} {' '.join(args.set)}, mean over {len(rows)} seeds {means.mean():.1f} "
          f"(>= {args.require:g} required); {(means >= args.require_each).sum()}/{len(rows)} seeds >= "
          f"{args.require_each:g} (all required); after {steps:,} steps; {train_s:.0f} s of training (with "
          f"compilation) on {device_description()}")


if __name__ == "__main__":
    main()
