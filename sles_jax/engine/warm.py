"""Starting a sweep's learners from the networks another run trained (``--init-from RUN_DIR``).

Fine-tuning and sim-to-sim transfer: agent i of the new sweep starts from the parameters agent i of
``RUN_DIR`` finished with (or its agent of the same seed, or its only agent: :meth:`Source.of_run`), its
target networks copies of them (:func:`algorithms.learner.warm_start`); optimiser moments, replay
memory, exploration and environments start fresh.  The networks must have the same shapes (learner, layer sizes,
observation and action sizes); everything else may differ -- the environment's backend, rewards,
curriculum, learning rates: the rover trained on the fast kinematic model and fine-tuned in MJX, where
it is judged (``sweeps/rover_mjx.py``, issue 25).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
from flax import traverse_util

from algorithms.learner import warm_start
from sles_jax.engine import results
from sles_jax.engine.config import ConfigError
from sles_jax.engine.placement import pad_agents


@dataclass(frozen=True)
class Source:
    """A finished run whose trained parameters start a sweep's agents: ``of[i]`` is the run's agent that
    starts the sweep's agent i."""

    run_dir: Path
    of: tuple

    @classmethod
    def of_run(cls, run_dir, configs: list) -> "Source":
        """``run_dir`` checked to be a finished run that can start the sweep of ``configs``: of one agent (it
        starts all), of as many (agent i starts agent i), or of one agent per seed (each starts the sweep's
        agents of its seed: a grid of fine-tuning settings over the seeds it trained)."""
        run_dir = Path(run_dir)
        if not (run_dir / "config.json").is_file():
            raise ConfigError(f"invalid --init-from {str(run_dir)!r}: not a run directory (no config.json)")
        if not (run_dir / "summary.csv").is_file():
            raise ConfigError(f"invalid --init-from {str(run_dir)!r}: the run has not finished (no summary.csv); "
                              f"finish it with python -m sles_jax.sweep --resume {run_dir}")
        seeds = [a["seed"] for a in results.read_config(run_dir)["agents"]]
        if len(seeds) == 1:
            return cls(run_dir, (0,) * len(configs))
        if len(seeds) == len(configs):
            return cls(run_dir, tuple(range(len(configs))))
        by_seed = {seed: i for i, seed in enumerate(seeds)}
        if len(by_seed) == len(seeds) and all(c.seed in by_seed for c in configs):
            return cls(run_dir, tuple(by_seed[c.seed] for c in configs))
        raise ConfigError(f"invalid --init-from {str(run_dir)!r}: it trained {len(seeds)} agents and this sweep has "
                          f"{len(configs)}: give a run of {len(configs)} agents (agent i starts agent i), of 1 (it "
                          "starts all) or of one agent per seed of this sweep")

    def record(self) -> dict:
        return {"run": str(self.run_dir), "agents": list(self.of)}

    @classmethod
    def from_record(cls, record: dict | None) -> "Source | None":
        return None if record is None else cls(Path(record["run"]), tuple(record["agents"]))

    def params(self, agents: list, like) -> dict:
        """The parameters of sweep agents ``agents`` (global indices), stacked on a leading agent axis and
        padded to ``like``'s (the graph's abstract learner parameters); ``ConfigError`` naming the first
        array whose shape differs."""
        count = jax.tree.leaves(like)[0].shape[0]
        want = traverse_util.flatten_dict(like, sep="/")
        loaded = {index: traverse_util.flatten_dict(results.load_params(self.run_dir, index), sep="/")
                  for index in sorted({self.of[i] for i in agents})}  # each source agent read and checked once
        for index, have in loaded.items():
            for name in sorted(set(want) | set(have)):
                shape = tuple(want[name].shape[1:]) if name in want else None
                got = have[name].shape if name in have else None
                if shape != got:
                    raise ConfigError(f"invalid --init-from {str(self.run_dir)!r}: agent {index}'s {name} is "
                                      f"{'missing' if got is None else got} there and "
                                      f"{'absent' if shape is None else shape} in this sweep's learner "
                                      "(the same learner and layer sizes, observation and action sizes are needed)")
        rows = [loaded[self.of[i]] for i in pad_agents(agents, count)]
        stacked = {k: np.stack([r[k] for r in rows]).astype(w.dtype) for k, w in want.items()}
        return traverse_util.unflatten_dict(stacked, sep="/")


def starter(source: Source | None, picked=None):
    """``graph -> `` the stacked parameters its agents start from, or None (no source); ``picked``: a slice's
    agents as indices into the whole grid's (``graph.agents`` index the slice's)."""
    def params(graph):
        if source is None:
            return None
        agents = [picked[i] for i in graph.agents] if picked is not None else graph.agents
        return source.params(agents, graph.abstract_carry.agents.learner.params)
    return params


def started(carry, params):
    """``carry`` (a graph's ``Carry``) with every agent's learner started from ``params`` (stacked)."""
    agents = carry.agents
    return carry._replace(agents=agents._replace(learner=warm_start(agents.learner, params)))
