"""Figs 4.17 and 4.18 for the real rover, several runs side by side (issue 16).

    python -m benchmarks.rover_docking_figures LABEL=RUN_DIR [LABEL=RUN_DIR ...] --out DIR [--backend kinematic]

``fig_4_17_real.png``: each run's real-rover agents' greedy test return and
share of test episodes that charge over training, mean +- one standard
deviation over seeds.  ``fig_4_18_real.png``: per run, the agent whose last
test charged most often (its seed in the title) driving greedily for 500
steps from the same six start poses, one with its back to the station
(``START_POSES``); a cross marks an episode that charged, a square one that
did not.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from sles_jax.engine import results
from sles_jax.engine.config import ConfigError

YAW_IN = float(np.arctan2(1.0, 1.0))  # facing the station (top-right corner)
START_POSES = [(1.0, 1.0, YAW_IN + np.pi),  # on the beam, its back to the station
               (0.5, 2.5, 0.0), (2.5, 0.5, np.pi / 2), (1.5, 2.6, -np.pi / 2), (2.7, 1.3, np.pi), (0.4, 0.4, YAW_IN)]


def real_agents(run_dir: Path) -> list[int]:
    meta = results.read_config(run_dir)
    agents = [i for i, a in enumerate(meta["agents"]) if a["env"] == "rover" and a["rover_agent"] == "real"]
    if not agents:
        raise ConfigError(f"{str(run_dir)!r} has no real-rover agents")
    return agents


def best_agent(run_dir: Path, agents: list[int]) -> int:
    """The agent whose last test charged in the most episodes (the first of equals)."""
    with np.load(run_dir / "curves.npz") as f:
        solved = f["eval_solved"]
        last = [solved[i][f["eval_episode"][i] > 0][-1].mean() for i in agents]
    return agents[int(np.argmax(last))]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    p.add_argument("--out", required=True)
    p.add_argument("--backend", default="kinematic", choices=("kinematic", "mjx"))
    args = p.parse_args(argv)
    try:
        runs = []
        for item in args.runs:
            if "=" not in item:
                raise ConfigError(f"invalid run {item!r}: expected LABEL=RUN_DIR")
            label, run_dir = item.split("=", 1)
            runs.append((label, Path(run_dir), real_agents(Path(run_dir))))
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from sles_jax.robot.policy import load_policy
    from sles_jax.thesis import rover_figures

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(rover_figures.draw_learning_curves(out / "fig_4_17_real.png", runs))
    policies = []
    for label, run_dir, agents in runs:
        best = best_agent(run_dir, agents)
        policy = load_policy(run_dir, best)
        policies.append((f"{label}, seed {policy.config.seed}", policy))
    print(rover_figures.draw_start_poses(out / "fig_4_18_real.png", policies, START_POSES, args.backend))
    return 0


if __name__ == "__main__":
    sys.exit(main())
