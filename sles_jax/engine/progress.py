"""Live progress of a running sweep on disk: ``RUN_DIR/progress.csv`` and, with ``--tensorboard``, event files.

After every chunk, each episode it ran appends one row per series to
``progress.csv``, so a long sweep can be watched (``tail -f``) and plotted
while it runs.  A series is an agent when the sweep has at most
``PER_AGENT`` agents, else a method: the grid point without its seed, its
metrics averaged over the seeds (``agents`` says over how many).  Columns:

``chunk``       the sweep's chunk (1..N over all graphs) that ran the episode
``graph``, ``episode``  the graph and the episode (1-based) within it
``agent``       the agent (per-agent series only); then the fields the grid varies
``agents``      agents in the series; ``diverged`` how many of them have diverged
``env_steps``, ``learner_steps``  per agent, through the episode: environment steps (all its actors') and
                gradient steps (``updates_per_step`` on every learning step)
``train_return``, ``loss``  the training episode's return (an actor's) and mean loss
``eval_return``, ``eval_solved``  the greedy test after the episode (empty where none ran)
``elapsed_s``   seconds since this session of the sweep started (not kept across a resume)

``--tensorboard`` writes the same rows as TensorBoard scalars with
tensorboardX (no TensorFlow needed): one run per series under
``RUN_DIR/tensorboard/``, steps = episodes.  A resumed sweep first drops the
rows of chunks after its checkpoint (they are run again) and tells
TensorBoard to purge them too.
"""
from __future__ import annotations

import csv
import io
import time
import warnings
from pathlib import Path

import jax
import numpy as np

from sles_jax.engine import results
from sles_jax.engine.config import ConfigError

PER_AGENT = 64
METRICS = ("train_return", "loss", "eval_return", "eval_solved")


def tensorboard_writer_class():
    """tensorboardX's ``SummaryWriter``, or a ``ConfigError`` saying how to install it."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        raise ConfigError("--tensorboard needs tensorboardX: pip install 'sles-jax[tensorboard]'") from None
    return SummaryWriter


class ProgressLog:
    """Appends each chunk's episodes to ``progress.csv`` (and TensorBoard), grouped into series."""

    def __init__(self, run_dir: Path, varied: list, configs: list, graphs: list, tensorboard: bool = False):
        self.path = Path(run_dir) / "progress.csv"
        self.per_agent = len(configs) <= PER_AGENT
        keys = list(varied) if self.per_agent else [k for k in varied if k != "seed"]
        self.columns = ["chunk", "graph", "episode", *(["agent"] if self.per_agent else []), *keys, "agents",
                        "diverged", "env_steps", "learner_steps", *METRICS, "elapsed_s"]
        self.series = {}  # graph -> [(label fields, positions of its agents in the graph)]
        for g in graphs:
            groups: dict[tuple, list[int]] = {}
            for j, i in enumerate(g.agents):
                fields = ({"agent": i} if self.per_agent else {}) | {k: getattr(configs[i], k) for k in keys}
                groups.setdefault(tuple(fields.items()), []).append(j)
            self.series[g.index] = [(dict(f), idx) for f, idx in groups.items()]
        self.statics = {g.index: g.static for g in graphs}
        self.updates = {g.index: np.array([configs[i].updates_per_step for i in g.agents], np.float64) for g in graphs}
        self.eval_every = {g.index: g.static.eval_every for g in graphs}
        self.writer_class = tensorboard_writer_class() if tensorboard else None
        self.tensorboard_dir = Path(run_dir) / "tensorboard"
        self.writers: dict = {}
        self.purge: dict = {}  # graph -> first episode to be run again after a resume
        self.started = time.perf_counter()

    def resume(self, kept_chunk: int, first_episode: dict) -> None:
        """Drop the rows of chunks after ``kept_chunk`` (and a torn last line); purge those episodes in TensorBoard.

        ``first_episode``: graph -> the first episode the resumed sweep runs again.
        """
        self.purge = dict(first_episode)
        if not self.path.is_file():
            return
        with open(self.path, newline="") as f:
            rows = list(csv.DictReader(f))
        kept = [r for r in rows if None not in r.values() and r["chunk"].isdigit() and int(r["chunk"]) <= kept_chunk]
        self._write(kept, "w")

    def chunk(self, graph, chunk: int, first_episode: int, metrics: dict) -> None:
        """Record chunk ``chunk`` of the sweep: ``metrics`` as the graph returns them ([episode, agent, ...])."""
        elapsed = round(time.perf_counter() - self.started, 3)
        rows = []
        for e in range(metrics["train_return"].shape[0]):
            episode = first_episode + e
            evaluated = episode % self.eval_every[graph.index] == 0
            static = self.statics[graph.index]
            env_steps, learning = episode * static.steps_per_episode, learning_steps(static, episode)
            for fields, idx in self.series[graph.index]:
                steps = {"env_steps": env_steps * static.actors,
                         "learner_steps": _number(learning * float(np.mean(self.updates[graph.index][idx])))}
                values = {"train_return": _mean(metrics["train_return"][e, idx]),
                          "loss": _mean(metrics["loss"][e, idx])}
                if evaluated:
                    values["eval_return"] = _mean(metrics["eval_return"][e, idx])
                    values["eval_solved"] = _mean(metrics["eval_solved"][e, idx])
                rows.append({"chunk": chunk, "graph": graph.index, "episode": episode, **fields, "agents": len(idx),
                             "diverged": int(np.sum(metrics["diverged"][e, idx])), **steps,
                             **{k: _number(values.get(k)) for k in METRICS}, "elapsed_s": elapsed})
                if self.writer_class:
                    self._scalars(graph.index, fields, episode, values)
        self._write(rows, "a")
        for w in self.writers.values():
            w.flush()

    def _scalars(self, graph: int, fields: dict, episode: int, values: dict) -> None:
        name = ",".join(f"{k}={v}" for k, v in fields.items()) or f"graph={graph}"
        if name not in self.writers:
            purge = self.purge.get(graph)
            self.writers[name] = self.writer_class(str(self.tensorboard_dir / name), purge_step=purge)
        for k, v in values.items():
            if np.isfinite(v):
                self.writers[name].add_scalar(k, float(v), episode)

    def _write(self, rows: list, mode: str) -> None:
        new = mode == "w" or not self.path.is_file()
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=self.columns, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerows(rows)
        if mode == "w":
            results.atomic_write(self.path, buf.getvalue().encode())
        elif buf.getvalue() and jax.process_index() == 0:
            with open(self.path, "a", newline="") as f:
                f.write(buf.getvalue())

    def close(self) -> None:
        for w in self.writers.values():
            w.close()
        self.writers.clear()


def learning_steps(static, episodes: int) -> int:
    """The learning steps (``engine/off_policy.py: learns``) among an agent's first ``episodes`` episodes."""
    steps = episodes * static.steps_per_episode - static.warmup_steps
    return max(0, -(-steps // static.train_every))


def _mean(x) -> float:
    """The mean of the finite entries (NaN where there are none: diverged agents, no loss yet)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(np.nanmean(np.asarray(x, np.float64)))


def _number(v) -> str:
    return "" if v is None or not np.isfinite(v) else f"{float(v):.6g}"
