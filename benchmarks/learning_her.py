"""Learning check: HER solves 50-bit flipping where the same learner without relabelling does not.

    python benchmarks/learning_her.py [--n 50] [--episodes 8000] [--seeds 4] [--out DIR]

The HER paper's setting (Andrychowicz et al. 2017, sec. 3.1/4.1): random start
vector and random goal at every reset, n flips per episode, the goal given
to the network.  DDQN + EXPR + epsilon-greedy, non-shaped reward (eq. 3.4),
one hidden layer of 256 units (the paper's bit-flip network), batch 128,
lr 1e-3, gamma 0.98, tau 1e-3, epsilon 1 -> 0.1 over the run; HER with
strategy future and k = 4 against the same agents without relabelling
(``hindsight=goal``), all in one graph.  Greedy success (the goal reached
within n flips) is measured on 100 random (start, goal) pairs after every
``--episodes / 20`` episodes.  Claim: HER reaches >= 90 % at the end; without
HER success stays near 0 (the paper: plain DQN fails beyond about 13 bits).
"""
from __future__ import annotations

import argparse

import numpy as np

from sles_jax import Grid, run_sweep


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=50)
    p.add_argument("--episodes", type=int, default=8000)
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    grid = Grid(name=f"her_bitflip_{args.n}", description=f"HER vs no relabelling, {args.n} random bits",
                base={"env": "bitflip", "algorithm": "ddqn", "reward": "nonshaped", "random_goal": True,
                      "n": args.n, "steps_per_episode": args.n, "episodes": args.episodes,
                      "eval_every": args.episodes // 20, "eval_episodes": 100, "batch_size": 128,
                      "hidden": (256,), "chunk_episodes": args.episodes // 20},
                axes={"hindsight": ["her", "goal"]}, seeds=args.seeds)
    res = run_sweep(grid, out=args.out, progress=True)
    success = res.curves["eval_solved"].mean(axis=-1)  # agents x evaluations
    episodes = res.curves["eval_episode"][0]
    print(f"\ngreedy success within n = {args.n} flips on 100 random goals, by episode:")
    print("method  seed  " + " ".join(f"{e:>5}" for e in episodes))
    for i, c in enumerate(res.configs):
        print(f"{c.hindsight:<6} {c.seed:>5}  " + " ".join(f"{v:5.2f}" for v in success[i]))
    her = success[[c.hindsight == "her" for c in res.configs], -1]
    plain = success[[c.hindsight == "goal" for c in res.configs], -1]
    verdict = "PASS" if her.mean() >= 0.9 and plain.mean() < 0.5 * her.mean() else "FAIL"
    print(f"{verdict}: final success HER {her.mean():.2f} (seeds {np.round(her, 2).tolist()}), without HER "
          f"{plain.mean():.2f} (seeds {np.round(plain, 2).tolist()}); {args.episodes} episodes x {args.n} steps")


if __name__ == "__main__":
    main()
