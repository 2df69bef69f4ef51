"""The figure of a search run directory: every agent's score over time, coloured by lineage.

One line per agent slot through its interval scores (``curves.npz``:
``score``, ``score_episode``, ``lineage``); each stretch takes the colour of
the lineage the agent belongs to during it (the agent its learner descends
from, ``sles_jax.engine.search``).  After a copy the recipient's line goes on
from its source's score, so the tree of copies reads from left to right; a
fresh start begins a new line.  The best agent at the end is marked.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

from sles_jax.engine import results
from sles_jax.thesis.plots import subplots


def draw(run_dir: str | Path) -> Path:
    """Write ``RUN_DIR/lineage.png``; returns its path."""
    run_dir = Path(run_dir)
    meta = results.read_config(run_dir)
    with np.load(run_dir / "curves.npz") as f:
        score, episode, lineage = f["score"], f["score_episode"][0], f["lineage"]
    events = {(int(r["episode"]), int(r["agent"])): r for r in results.read_csv(run_dir / "lineage.csv")
              if r["event"] != "start"}
    colours = matplotlib.colormaps["tab20"]
    fig, ax = subplots(figsize=(8, 4.5), layout="constrained")
    for i in range(score.shape[0]):
        for c in range(score.shape[1] - 1):
            event = events.get((int(episode[c]), i))
            if event is not None and event["event"] == "fresh":
                continue  # a fresh learner: its line starts at its first score
            start = score[int(event["source"]), c] if event is not None else score[i, c]
            ax.plot(episode[c:c + 2], [start, score[i, c + 1]], color=colours(lineage[i, c + 1] % 20), lw=1.2)
    best = meta["best"]
    ax.plot(episode[-1], score[best, -1], "k*", ms=11, label=f"best: agent {best} (lineage {lineage[best, -1]})")
    search = meta["search"]
    ax.set(xlabel="episode", ylabel=f"greedy test {search['score']} (interval mean)",
           title=f"{meta['grid']}: {search['method']} search, {score.shape[0]} agents, seed {search['seed']}")
    ax.legend(loc="best", fontsize=8)
    path = run_dir / "lineage.png"
    fig.savefig(path, dpi=110)
    return path
