"""Random search over DDPG hyperparameters, all configurations trained as one graph.

    python -m sweeps.random_search_ddpg [--configs 256] [--episodes 100] [--seed 0] [--out DIR]

Draws ``--configs`` DDPG configurations from :data:`SPACE` -- actor and critic
learning rates, tau and the OU sigma, each log-uniform -- on the standard
pendulum (torque +-2 N*m, 200-step episodes, shaped reward), trains them as one
vmapped graph (every searched field is per-agent data) with ``run_search``'s
``random`` method, and prints the best five by their last greedy test with
their test curves.

The pattern to copy for a search of your own: a ``Grid`` for what stays fixed,
a ``Space`` (``sles_jax.engine.space``) for what is drawn, ``run_search``; every
draw comes from ``--seed``.  ``python -m sles_jax.search`` does the same from
the command line for a grid that declares its ``SPACE``, and adds PBT and
successive halving.
"""
from __future__ import annotations

import argparse

from sles_jax import Grid, LogUniform, Space, run_search

SPACE = Space({
    "actor_lr": LogUniform(1e-5, 1e-2),
    "critic_lr": LogUniform(1e-4, 1e-2),
    "tau": LogUniform(1e-4, 5e-2),
    "ou_sigma": LogUniform(0.05, 1.0),
})
BASE = {"env": "pendulum", "algorithm": "ddpg", "exploration": "ou", "reward": "shaped", "max_torque": 2.0,
        "steps_per_episode": 200, "eval_every": 10, "eval_episodes": 10, "batch_size": 64, "warmup_steps": 1000}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--configs", type=int, default=256)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="seed of every draw: the configurations and the agents")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    grid = Grid(name="random_search_ddpg", description=f"{args.configs} log-uniform DDPG configurations",
                base={**BASE, "episodes": args.episodes}, seeds=1)
    result = run_search(grid, SPACE, method="random", agents=args.configs, seed=args.seed, out=args.out)
    best = sorted(range(len(result.summary)), key=lambda i: -result.summary[i]["final_return"])[:5]
    episodes = result.curves["eval_episode"][0]
    print(f"\nbest 5 of {len(result.summary)} (greedy test return, mean of {BASE['eval_episodes']} episodes):")
    print("  ".join(f"{k:>9}" for k in SPACE.dims) + "  curve at episodes " + " ".join(f"{e:>5}" for e in episodes))
    for i in best:
        curve = result.curves["eval_return"][i].mean(axis=-1)
        print("  ".join(f"{getattr(result.configs[i], k):9.2e}" for k in SPACE.dims) + "                    "
              + " ".join(f"{v:5.0f}" for v in curve))
    return result


if __name__ == "__main__":
    main()
