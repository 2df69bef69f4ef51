"""Random search over DDPG hyperparameters, all configurations trained as one graph.

    python -m sweeps.random_search_ddpg [--configs 256] [--episodes 100] [--seed 0] [--out DIR]

Samples ``--configs`` DDPG configurations -- actor and critic learning rates,
tau and the OU sigma, each log-uniform in the ranges below -- on the standard
pendulum (torque +-2 N*m, 200-step episodes), runs them through the Python API
(``run_sweep``) as one vmapped graph (every sampled field is dynamic), and
prints the best five by their last greedy test with their test curves.

This is the pattern to copy for a search of your own: build a ``Grid`` whose
one axis is a list of sampled field dicts, call ``run_sweep``, rank its summary.
"""
from __future__ import annotations

import argparse

import numpy as np

from sles_jax import Grid, run_sweep

SPACE = {  # field: (low, high), sampled log-uniformly
    "actor_lr": (1e-5, 1e-2),
    "critic_lr": (1e-4, 1e-2),
    "tau": (1e-4, 5e-2),
    "ou_sigma": (0.05, 1.0),
}
BASE = {"env": "pendulum", "algorithm": "ddpg", "exploration": "ou", "reward": "shaped", "max_torque": 2.0,
        "steps_per_episode": 200, "eval_every": 10, "eval_episodes": 10, "batch_size": 64, "warmup_steps": 1000}


def sample(count: int, seed: int) -> list[dict]:
    """``count`` configurations, each field log-uniform in its range (NumPy generator seeded by ``seed``)."""
    rng = np.random.default_rng(seed)
    return [{k: float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) for k, (lo, hi) in SPACE.items()}
            for _ in range(count)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--configs", type=int, default=256)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="seed of the sampler and of every agent")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    grid = Grid(name="random_search_ddpg", description=f"{args.configs} log-uniform DDPG configurations",
                base={**BASE, "episodes": args.episodes, "seed": args.seed},
                axes={"sample": sample(args.configs, args.seed)}, seeds=1)
    result = run_sweep(grid, out=args.out, progress=True)
    best = sorted(range(len(result.summary)), key=lambda i: -result.summary[i]["final_return"])[:5]
    episodes = result.curves["eval_episode"][0]
    print(f"\nbest 5 of {len(result.summary)} (greedy test return, mean of {BASE['eval_episodes']} episodes):")
    print("  ".join(f"{k:>9}" for k in SPACE) + "  curve at episodes " + " ".join(f"{e:>5}" for e in episodes))
    for i in best:
        curve = result.curves["eval_return"][i].mean(axis=-1)
        print("  ".join(f"{result.summary[i][k]:9.2e}" for k in SPACE) + "                    "
              + " ".join(f"{v:5.0f}" for v in curve))
    return result


if __name__ == "__main__":
    main()
