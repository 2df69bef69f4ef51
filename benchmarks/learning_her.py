"""Learning check: HER solves n-bit flipping where the same learner without relabelling does not.

    python benchmarks/learning_her.py [--n 50] [--episodes 60000] [--seeds 3] [--set KEY=VALUE ...] [--out DIR]
    python benchmarks/learning_her.py --search [--n 50] [--episodes 60000] [--search-seeds 2] [--seeds 3]

The HER paper's setting (Andrychowicz et al. 2017, sec. 3.1/4.1): random start
vector and random goal at every reset, n flips per episode, the goal given
to the network.  DDQN + EXPR + epsilon-greedy, non-shaped reward (eq. 3.4),
one hidden layer of 256 units (the paper's bit-flip network), batch 128,
lr 1e-3, gamma 0.98, tau 1e-3, and the paper's update ratio: one gradient
step per 20 environment steps (40 steps per 16 episodes of n = 50 flips).
Two choices differ from the thesis's defaults, both found by probes recorded
in benchmarks/RESULTS.md: epsilon anneals 1 -> 0.5 over the first tenth of
the run and stays there, and the bits enter the networks as -1/+1 (what the
paper's running input normalisation converges to).  HER with strategy future
and k = 4 runs against the same agents without relabelling
(``hindsight=goal``), all in one graph.  Greedy success (the goal reached
within n flips) is measured on 100 random (start, goal) pairs after every
``--episodes / 20`` episodes.  Claim: HER reaches >= 90 % at the end; without
HER success stays near 0 (the paper: plain DQN fails beyond about 13 bits).

``--search`` trains every combination of ``SEARCH``, with and without HER, on
``search-seeds + seeds`` seeds, all in one graph; it picks the setting whose HER
agents on the first ``search-seeds`` seeds have the best mean success over their
last two tests and applies the check to that setting's other seeds only, so the
reported success is not the selection's.  It also reports the best success any
setting reached without HER.
"""
from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np

from sles_jax import Grid, run_sweep
from sles_jax.engine.config import ConfigError, parse_set
from sles_jax.robot.policy import load_policy

SEARCH = {  # field: values; explore_frac = share of the run over which epsilon anneals to eps_end
    "lr": [1e-3, 3e-4, 1e-4],
    "tau": [1e-3, 1e-2],
    ("eps_end", "explore_frac"): [(0.1, 1.0), (0.5, 0.1)],  # the thesis's schedule; or exploring half the time
    ("input_scale", "input_shift"): [(1.0, 0.0), (2.0, -1.0)],  # bits as 0/1, or as -1/+1 (the paper normalises)
}


METHODS = ("her", "goal")  # HER, and the same agents fed the goal but never relabelled


def her_grid(n: int, episodes: int, seeds: int, *, seed: int = 0, settings=None) -> Grid:
    """The check's grid: ``METHODS`` x ``settings`` (a list of field dicts) x seeds, one graph."""
    return Grid(name=f"her_bitflip_{n}", description=f"HER vs no relabelling, {n} random bits",
                base={"env": "bitflip", "algorithm": "ddqn", "reward": "nonshaped", "random_goal": True,
                      "n": n, "steps_per_episode": n, "episodes": episodes, "seed": seed,
                      "eval_every": episodes // 20, "eval_episodes": 100, "batch_size": 128,
                      "hidden": (256,), "chunk_episodes": episodes // 20, "train_every": 20,
                      "eps_end": 0.5, "explore_steps": episodes * n // 10, "input_scale": 2.0, "input_shift": -1.0},
                axes={"hindsight": list(METHODS), "setting": settings or [{}]}, seeds=seeds)


def search_settings(n: int, episodes: int) -> list[dict]:
    """Every combination of ``SEARCH`` as config fields (explore_frac becomes explore_steps)."""
    out = []
    for values in itertools.product(*SEARCH.values()):
        flat = {}
        for key, value in zip(SEARCH, values):
            flat.update(zip(key, value) if isinstance(key, tuple) else [(key, value)])
        flat["explore_steps"] = int(flat.pop("explore_frac") * episodes * n)
        out.append(flat)
    return out


def success_table(res, n: int) -> np.ndarray:
    """Print every agent's success curve; returns agents x evaluations."""
    success = res.curves["eval_solved"].mean(axis=-1)
    episodes = res.curves["eval_episode"][0]
    print(f"\ngreedy success within n = {n} flips on 100 random goals, by episode:")
    print("method  seed  setting" + " " * 58 + " ".join(f"{e:>5}" for e in episodes))
    for i, c in enumerate(res.configs):
        setting = (f"lr {c.lr:.0e} tau {c.tau:.0e} eps_end {c.eps_end} explore {c.explore_steps} gamma {c.gamma}"
                   f" input {c.input_scale:g}x{c.input_shift:+g}")
        print(f"{c.hindsight:<6} {c.seed:>5}  {setting:<64} " + " ".join(f"{v:5.2f}" for v in success[i]))
    return success


def distance_by_step(run_dir, agent: int, pairs: int = 200, seed: int = 0) -> np.ndarray:
    """Mean Hamming distance to the goal after each greedy flip (index 0 = start), on random pairs."""
    policy = load_policy(run_dir, agent)
    n = policy.config.n
    rng = np.random.default_rng(seed)
    bits, goal = rng.integers(0, 2, (2, pairs, n), dtype=np.uint8)
    rows = np.arange(pairs)
    out = [(bits != goal).sum(axis=1).mean()]
    for _ in range(n):
        bits[rows, np.asarray(policy(bits, goal=goal))] ^= 1
        out.append((bits != goal).sum(axis=1).mean())
    return np.array(out)


def verdict(res, success: np.ndarray, agents: list[int], n: int, episodes: int, setting: dict) -> bool:
    """Print the greedy distance curves of ``agents`` and PASS/FAIL on their final success."""
    configs = [res.configs[i] for i in agents]
    her = np.array([success[i, -1] for i, c in zip(agents, configs) if c.hindsight == "her"])
    plain = np.array([success[i, -1] for i, c in zip(agents, configs) if c.hindsight == "goal"])
    print("\nmean distance to the goal under the greedy policy (200 random pairs), after k flips:")
    ks = np.linspace(0, n, 6).astype(int)
    for i, c in zip(agents, configs):
        d = distance_by_step(res.run_dir, i)
        print(f"{c.hindsight:<6} {c.seed:>5}  " + "  ".join(f"k={k}: {d[k]:.1f}" for k in ks))
    passed = her.mean() >= 0.9 and plain.mean() < 0.5 * her.mean()
    seeds = sorted({c.seed for c in configs})
    print(f"{'PASS' if passed else 'FAIL'}: final success HER {her.mean():.2f} (seeds {np.round(her, 2).tolist()}), "
          f"without HER {plain.mean():.2f} (seeds {np.round(plain, 2).tolist()}); {episodes} episodes x {n} steps, "
          f"seeds {seeds}, setting {setting or 'defaults'}")
    return passed


def check(n: int, episodes: int, seeds: int, seed: int, setting: dict, out) -> bool:
    """Train HER and the no-relabelling baseline with ``setting``; print the curves and PASS/FAIL."""
    res = run_sweep(her_grid(n, episodes, seeds, seed=seed, settings=[setting]), out=out, progress=True)
    success = success_table(res, n)
    return verdict(res, success, list(range(len(res.configs))), n, episodes, setting)


def search(n: int, episodes: int, search_seeds: int, seeds: int, overrides: dict, out) -> bool:
    """Every ``SEARCH`` setting with and without HER in one graph; select on the first seeds, check on the rest."""
    settings = [{**s, **overrides} for s in search_settings(n, episodes)]
    total = search_seeds + seeds
    res = run_sweep(her_grid(n, episodes, total, settings=settings), out=out, progress=True)
    success = success_table(res, n)
    final = success[:, -2:].mean(axis=-1)

    def agents(hindsight: str, setting: int, seed_range) -> list[int]:
        """Agent indices in grid order: hindsight, then setting, then seed."""
        return [(METHODS.index(hindsight) * len(settings) + setting) * total + k for k in seed_range]

    selected = [final[agents("her", i, range(search_seeds))].mean() for i in range(len(settings))]
    print(f"\nsearch ranking (HER, mean success of the last two tests over seeds 0..{search_seeds - 1}):")
    order = np.argsort([-v for v in selected], kind="stable")
    for i in order:
        print(f"  {selected[i]:.2f}  {settings[i]}")
    plain = [final[agents("goal", i, range(total))].mean() for i in range(len(settings))]
    print(f"best setting without HER: {max(plain):.2f} ({settings[int(np.argmax(plain))]})")
    held_out = range(search_seeds, total)
    return verdict(res, success, agents("her", order[0], held_out) + agents("goal", order[0], held_out), n,
                   episodes, settings[order[0]])


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=50)
    p.add_argument("--episodes", type=int, default=60000)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed", type=int, default=0, help="first seed of the check")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    p.add_argument("--search", action="store_true", help="select a setting from SEARCH first, then check it")
    p.add_argument("--search-seeds", type=int, default=2)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    try:
        if args.n < 1:
            raise ConfigError(f"invalid --n {args.n}: must be >= 1")
        if args.episodes < 20:
            raise ConfigError(f"invalid --episodes {args.episodes}: must be >= 20 (20 tests per run)")
        for flag in ("seeds", "search_seeds"):
            if getattr(args, flag) < 1:
                raise ConfigError(f"invalid --{flag.replace('_', '-')} {getattr(args, flag)}: must be >= 1")
        setting = dict(parse_set(item) for item in args.set)
        if args.search:
            search(args.n, args.episodes, args.search_seeds, args.seeds, setting, args.out)
        else:
            check(args.n, args.episodes, args.seeds, args.seed, setting, args.out)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
