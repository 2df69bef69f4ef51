"""Live progress of a running sweep: ``RUN_DIR/progress.csv`` and, with ``--tensorboard`` or ``--wandb``, loggers.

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

The same rows go to the sinks (:class:`Sink`) the sweep asked for, one run per series named as its
fields (``agent=3,batch_size=64,seed=1``), steps = episodes, the metrics a row has (non-finite ones
left out); only process 0 writes them, as it writes the csv:

``--tensorboard``  TensorBoard scalars with tensorboardX (no TensorFlow needed), a run per series under
                ``RUN_DIR/tensorboard/``.  A resumed sweep first drops the rows of chunks after its
                checkpoint (they are run again) and tells TensorBoard to purge them too.
``--wandb PROJECT``  a W&B run per series in ``PROJECT``, grouped by the run directory's name, its config
                the series' fields and the settings its agents share, files under ``RUN_DIR/wandb/``.
                Online where ``api.wandb.ai`` answers and an API key is set (``WANDB_API_KEY`` or
                ``wandb login``), else offline (``wandb sync RUN_DIR/wandb/offline-run-*`` uploads it);
                ``WANDB_MODE`` decides where set.  A run's id comes from the run directory, its start and
                the series, so a resumed sweep continues the same W&B runs.  Nothing is purged: the
                episodes it runs again after its checkpoint give the same values (the same seeds, the same
                results), and W&B keeps the first of a step (online, a resumed run skips the steps it has;
                offline, each session is an ``offline-run-*`` directory of the same id, and ``wandb sync``
                drops the steps a run already has).
"""
from __future__ import annotations

import csv
import hashlib
import io
import netrc
import os
import socket
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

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


def wandb_module():
    """The ``wandb`` package, or a ``ConfigError`` saying how to install it."""
    try:
        import wandb
    except ImportError:
        raise ConfigError("--wandb needs wandb: pip install 'sles-jax[wandb]'") from None
    return wandb


@dataclass(frozen=True)
class Series:
    """One line of progress: an agent or a method (see the module's docstring)."""
    name: str  # its fields as ``k=v,...`` (``graph=G`` where the grid varies nothing)
    graph: int
    fields: dict
    config: dict = field(default_factory=dict)  # the settings its agents share


class Sink:
    """Where the series' rows go besides ``progress.csv``: ``log`` each episode's metrics."""

    def open(self, series: list[Series]) -> None:
        """Before the sweep trains: every series it has (a sink may start them here, to fail early)."""

    def resume(self, first_episode: dict) -> None:
        """Episodes from ``first_episode[graph]`` on are run again (and logged again) after a resume."""

    def log(self, series: Series, episode: int, values: dict) -> None:
        raise NotImplementedError

    def flush(self) -> None:
        """After each chunk."""

    def close(self, failed: bool = False) -> None:
        """At the sweep's end (``failed``: it stopped on an error or was interrupted)."""


def sinks(run_dir: Path, meta: dict, *, tensorboard: bool = False, wandb: str | None = None) -> list[Sink]:
    """The sinks a sweep asked for (``ConfigError`` where their package is missing); none but on process 0."""
    if tensorboard:
        tensorboard_writer_class()
    if wandb:
        wandb_module()
    if jax.process_index() != 0:
        return []
    return ([TensorBoardSink(run_dir)] if tensorboard else []) + ([WandbSink(run_dir, wandb, meta)] if wandb else [])


class TensorBoardSink(Sink):
    """A tensorboardX event file per series under ``RUN_DIR/tensorboard/NAME/``."""

    def __init__(self, run_dir: Path):
        self.writer_class = tensorboard_writer_class()
        self.dir = Path(run_dir) / "tensorboard"
        self.writers: dict = {}
        self.purge: dict = {}  # graph -> first episode to be run again after a resume

    def resume(self, first_episode: dict) -> None:
        self.purge = dict(first_episode)

    def log(self, series: Series, episode: int, values: dict) -> None:
        if series.name not in self.writers:
            self.writers[series.name] = self.writer_class(str(self.dir / series.name),
                                                          purge_step=self.purge.get(series.graph))
        for k, v in values.items():
            self.writers[series.name].add_scalar(k, v, episode)

    def flush(self) -> None:
        for w in self.writers.values():
            w.flush()

    def close(self, failed: bool = False) -> None:
        for w in self.writers.values():
            w.close()
        self.writers.clear()


WANDB_HOST = "https://api.wandb.ai"


def wandb_mode(timeout: float = 2.0) -> str:
    """``WANDB_MODE`` where set; else ``online`` where the W&B server answers and an API key is set, else
    ``offline``."""
    if os.environ.get("WANDB_MODE"):
        return os.environ["WANDB_MODE"]
    url = urlparse(os.environ.get("WANDB_BASE_URL") or WANDB_HOST)
    if not _wandb_api_key(url.hostname):
        return "offline"
    try:
        socket.create_connection((url.hostname, url.port or (80 if url.scheme == "http" else 443)), timeout).close()
    except OSError:
        return "offline"
    return "online"


def _wandb_api_key(host: str | None) -> bool:
    """Whether an API key for ``host`` is set: ``WANDB_API_KEY``, or the netrc file ``wandb login`` writes."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    path = os.environ.get("NETRC") or Path.home() / ".netrc"
    try:
        return bool(host) and netrc.netrc(path).authenticators(host) is not None
    except (OSError, netrc.NetrcParseError):
        return False


def wandb_run_id(run_dir: Path, started: str | None, series: str) -> str:
    """A W&B run id the same for a series whenever its sweep is resumed (the run directory's path and start
    time: another sweep written into the same path later gets other runs)."""
    key = f"{Path(run_dir).resolve()}\n{started}\n{series}"
    return hashlib.sha1(key.encode()).hexdigest()[:24]


class WandbSink(Sink):
    """A W&B run per series, all held at once in this process (``reinit="create_new"``)."""

    def __init__(self, run_dir: Path, project: str, meta: dict):
        self.wandb = wandb_module()
        self.run_dir, self.project, self.meta = Path(run_dir), project, meta
        self.mode = wandb_mode()
        self.runs: dict = {}  # series name -> (run, first episode it has not logged)
        if self.mode in ("offline", "dryrun"):
            why = "WANDB_MODE" if os.environ.get("WANDB_MODE") else "no network or no API key; WANDB_MODE overrides"
            print(f"wandb: logging offline to {self.run_dir / 'wandb'} ({why}); upload with: "
                  f"wandb sync {self.run_dir / 'wandb' / 'offline-run-*'}", file=sys.stderr)

    def start(self, series: Series):
        run_config = {k: self.meta.get(k) for k in ("grid", "task", "started")}
        try:
            run = self.wandb.init(
                project=self.project, name=series.name, group=self.run_dir.name,
                id=wandb_run_id(self.run_dir, self.meta.get("started"), series.name), resume="allow",
                dir=str(self.run_dir), mode=self.mode, reinit="create_new",
                config={**series.config, **series.fields, "graph": series.graph, **run_config,
                        "run_dir": str(self.run_dir)},
                settings=self.wandb.Settings(console="off", silent=True, x_disable_stats=bool(self.runs)))
        except self.wandb.errors.Error as e:
            raise ConfigError(f"--wandb {self.project}: W&B refused run {series.name!r}: {e} "
                              "(WANDB_MODE=offline logs offline)") from None
        if not self.runs and self.mode == "online":
            print(f"wandb: logging to {run.url} and the other runs of group {self.run_dir.name!r}", file=sys.stderr)
        self.runs[series.name] = (run, run.step if run.resumed else 0)
        return self.runs[series.name]

    def open(self, series: list[Series]) -> None:
        for s in series:  # now, so a refused run stops the sweep before it trains
            if s.name not in self.runs:
                self.start(s)

    def log(self, series: Series, episode: int, values: dict) -> None:
        run, first = self.runs.get(series.name) or self.start(series)
        if episode >= first:  # a resumed run has the steps before ``first``; W&B would refuse them again
            run.log(values, step=episode)

    def close(self, failed: bool = False) -> None:
        for run, _ in self.runs.values():
            run.finish(exit_code=1 if failed else 0)
        self.runs.clear()


class ProgressLog:
    """Appends each chunk's episodes to ``progress.csv`` (and the ``sinks``), grouped into series."""

    def __init__(self, run_dir: Path, varied: list, configs: list, graphs: list, sinks: list = ()):
        self.path = Path(run_dir) / "progress.csv"
        self.per_agent = len(configs) <= PER_AGENT
        keys = list(varied) if self.per_agent else [k for k in varied if k != "seed"]
        self.columns = ["chunk", "graph", "episode", *(["agent"] if self.per_agent else []), *keys, "agents",
                        "diverged", "env_steps", "learner_steps", *METRICS, "elapsed_s"]
        self.sinks = list(sinks)
        self.series = {}  # graph -> [(Series, positions of its agents in the graph)]
        for g in graphs:
            groups: dict[tuple, list[int]] = {}
            for j, i in enumerate(g.agents):
                fields = ({"agent": i} if self.per_agent else {}) | {k: getattr(configs[i], k) for k in keys}
                groups.setdefault(tuple(fields.items()), []).append(j)
            self.series[g.index] = [(Series(",".join(f"{k}={v}" for k, v in f) or f"graph={g.index}", g.index,
                                            dict(f), _shared([configs[g.agents[j]] for j in idx]) if self.sinks
                                            else {}), idx)
                                    for f, idx in groups.items()]
        self.statics = {g.index: g.static for g in graphs}
        self.updates = {g.index: np.array([configs[i].updates_per_step for i in g.agents], np.float64) for g in graphs}
        self.eval_every = {g.index: g.static.eval_every for g in graphs}
        for sink in self.sinks:
            sink.open([s for group in self.series.values() for s, _ in group])
        self.started = time.perf_counter()

    def resume(self, kept_chunk: int, first_episode: dict) -> None:
        """Drop the rows of chunks after ``kept_chunk`` (and a torn last line); tell the sinks what runs again.

        ``first_episode``: graph -> the first episode the resumed sweep runs again.
        """
        for sink in self.sinks:
            sink.resume(first_episode)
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
            for series, idx in self.series[graph.index]:
                steps = {"env_steps": env_steps * static.actors,
                         "learner_steps": _number(learning * float(np.mean(self.updates[graph.index][idx])))}
                values = {"train_return": _mean(metrics["train_return"][e, idx]),
                          "loss": _mean(metrics["loss"][e, idx])}
                if evaluated:
                    values["eval_return"] = _mean(metrics["eval_return"][e, idx])
                    values["eval_solved"] = _mean(metrics["eval_solved"][e, idx])
                rows.append({"chunk": chunk, "graph": graph.index, "episode": episode, **series.fields,
                             "agents": len(idx), "diverged": int(np.sum(metrics["diverged"][e, idx])), **steps,
                             **{k: _number(values.get(k)) for k in METRICS}, "elapsed_s": elapsed})
                finite = {k: float(v) for k, v in values.items() if np.isfinite(v)}
                for sink in self.sinks:
                    sink.log(series, episode, finite)
        self._write(rows, "a")
        for sink in self.sinks:
            sink.flush()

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

    def close(self, failed: bool = False) -> None:
        """Close the sinks (once: a second call does nothing)."""
        sinks, self.sinks = self.sinks, []
        for sink in sinks:
            sink.close(failed)


def _shared(configs: list) -> dict:
    """The settings all of ``configs`` have alike."""
    first, rest = configs[0].to_dict(), [c.to_dict() for c in configs[1:]]
    return {k: v for k, v in first.items() if all(d[k] == v for d in rest)}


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
