"""Checkpoints of a running sweep, with Orbax.

``RUN_DIR/checkpoints/<step>/`` holds the graphs in progress (those run as one
executable, ``engine/fuse.py``): each one's full carry
(learners, optimizers, replay memories, exploration and environment states,
keys) and its per-episode metrics so far, plus a JSON record of where it
stands.  Orbax writes a step to a temporary directory and renames it when
complete, so a kill during a save leaves the previous checkpoint intact.  The
newest two are kept: a resume reads the newest in full and, if it is damaged
(a truncated file, a disk error), falls back to the one before.  Finished graphs are written once, to
``RUN_DIR/partial/graph_<g>.npz``, and never change again.
"""
from __future__ import annotations

import json
import logging
import re
import shutil
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from flax import traverse_util

from sles_jax.engine import results
from sles_jax.engine.config import ConfigError


KEEP = 2  # the newest and the one before it, so a checkpoint damaged after its save has a fallback


@dataclass
class Resume:
    """Where a resumed graph starts: the checkpoint's record, carry and metrics so far (None: from chunk 0)."""

    info: dict | None = None
    carry: object = None
    history: dict | None = None
    notes: tuple = ()  # what the search for it found (damaged checkpoints it passed over)


class Checkpoints:
    def __init__(self, run_dir: Path):
        self.dir = (Path(run_dir) / "checkpoints").absolute()
        self._manager = None

    @property
    def manager(self) -> ocp.CheckpointManager:
        """Made on first use, so a run that never saves has no ``checkpoints/``."""
        if self._manager is None:
            options = ocp.CheckpointManagerOptions(max_to_keep=KEEP, enable_async_checkpointing=False,
                                                   cleanup_tmp_directories=True)
            self._manager = ocp.CheckpointManager(self.dir, options=options)
        return self._manager

    def save(self, step: int, carry, metrics: dict, info: dict) -> int:
        """Save; returns the checkpoint's size in bytes."""
        shapes = {k: [list(v.shape), str(v.dtype)] for k, v in metrics.items()}
        self.manager.save(step, args=ocp.args.Composite(
            carry=ocp.args.StandardSave(_without_empty(carry)), history=ocp.args.StandardSave(metrics),
            info=ocp.args.JsonSave({**info, "metric_shapes": shapes})))
        self.manager.wait_until_finished()
        return sum(f.stat().st_size for f in (self.dir / str(step)).rglob("*") if f.is_file())

    def steps(self) -> list[int]:
        """The complete checkpoints' steps, newest first (Orbax's unfinished temporaries are not steps)."""
        if not self.dir.is_dir():
            return []
        return sorted((int(p.name) for p in self.dir.iterdir() if p.is_dir() and p.name.isdigit()), reverse=True)

    def restore(self, step: int, abstract_carries: dict) -> Resume:
        """Checkpoint ``step`` read in full, its carries placed as ``abstract_carries`` (graph -> carry) says."""
        info = self.manager.restore(step, args=ocp.args.Composite(info=ocp.args.JsonRestore()))["info"]
        abstract_metrics = {k: jax.ShapeDtypeStruct(tuple(shape), np.dtype(dtype))
                            for k, (shape, dtype) in info["metric_shapes"].items()}
        restored = self.manager.restore(step, args=ocp.args.Composite(
            carry=ocp.args.StandardRestore(_without_empty(abstract_carries)),
            history=ocp.args.StandardRestore(abstract_metrics)))
        return Resume({**info, "step": step}, _with_empty(abstract_carries, restored["carry"]),
                      {k: np.asarray(v) for k, v in restored["history"].items()})

    def graphs_of(self, step: int) -> list:
        """The graphs a checkpoint holds (a checkpoint of an older layout, one graph's alone, holds none)."""
        return json.loads((self.dir / str(step) / "info" / "metadata").read_text()).get("graphs", [])

    def newest_intact(self, graphs: list, abstract_carries: dict) -> Resume:
        """The newest checkpoint of the unfinished ``graphs`` (run together) that reads back in full.

        Damaged newer ones are passed over (and removed, so new checkpoints can take their steps); if
        every checkpoint of those graphs is damaged, a ``ConfigError`` says so and nothing is removed.
        """
        damaged = []
        if self.steps():
            _quiet_abandoned_reads()  # before the first read: a failing one's abandoned reads may report at once
        for step in self.steps():
            try:
                if self.graphs_of(step) != list(graphs):
                    break  # this and older ones belong to graphs that have finished
                found = self.restore(step, abstract_carries)
            except Exception as e:  # noqa: BLE001 -- whatever fails to read back, the checkpoint is unusable
                damaged.append((step, _reason(e)))
                continue
            for bad, _ in damaged:
                shutil.rmtree(self.dir / str(bad))
            found.notes = tuple(f"checkpoint {bad} is damaged ({why}); removed it" for bad, why in damaged)
            return found
        if damaged:
            listing = "; ".join(f"checkpoint {s}: {why}" for s, why in damaged)
            raise ConfigError(f"cannot resume {str(self.dir.parent)!r}: no intact checkpoint of the graph in "
                              f"progress ({listing}); delete {self.dir} to train that graph again from its start")
        return Resume()


def _empty(x) -> bool:
    return 0 in x.shape


def _without_empty(tree):
    """``tree`` with its arrays of no elements (MJX's unused fields) as None: Orbax refuses to save them."""
    return jax.tree.map(lambda x: None if _empty(x) else x, tree)


def _with_empty(abstract, restored):
    """``restored`` (read as :func:`_without_empty` saved it) with the empty arrays of ``abstract`` back."""
    leaves, treedef = jax.tree.flatten(abstract)
    kept = iter(jax.tree.leaves(restored))
    return jax.tree.unflatten(treedef, [jnp.zeros(a.shape, a.dtype, device=a.sharding) if _empty(a) else next(kept)
                                        for a in leaves])


def _from_orbax(text: str, tb) -> bool:
    """Whether a dropped exception belongs to Orbax's checkpoint reads (its text or its frames say so)."""
    frames = []
    while tb is not None:
        frames.append(tb.tb_frame.f_code.co_filename)
        tb = tb.tb_next
    return any(word in text for word in ("orbax", "TensorStore", "OCDBT")) or any("orbax" in f for f in frames)


# the "coroutine ... was never awaited" warning of Orbax's read coroutines (orbax.checkpoint serialization)
ORBAX_READS = r"coroutine '(_read_shard|_read_array_index_and_device_put|_read_and_create_array|async_deserialize)' " \
              r"was never awaited"


class _AbandonedReads(logging.Filter):
    """Drops asyncio's "<Task|Future|_GatheringFuture> exception was never retrieved" records of Orbax's
    abandoned reads."""

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if not re.match(r"\w+ exception was never retrieved", text):
            return True
        tb = record.exc_info[2] if record.exc_info else None
        return not _from_orbax(text + (str(record.exc_info[1]) if record.exc_info else ""), tb)


def _quiet_abandoned_reads() -> None:
    """Keep the reads Orbax abandons after a failed restore from printing tracebacks.

    When one array of a checkpoint fails to read, Orbax leaves the other arrays' read coroutines pending.
    When they are finalised (possibly at exit) Python prints each one's traceback as an "exception ignored",
    warns of each one never awaited, and asyncio logs each finished task or future whose exception nobody
    retrieved (its ``asyncio`` logger: tens to hundreds of lines).  The failure itself has been handled (the checkpoint is reported as
    damaged), so those, and only those, are dropped; every other unraisable exception still reaches the
    previous hook and every other asyncio record its handlers.
    """
    asyncio_log = logging.getLogger("asyncio")
    if not any(isinstance(f, _AbandonedReads) for f in asyncio_log.filters):
        asyncio_log.addFilter(_AbandonedReads())
        warnings.filterwarnings("ignore", message=ORBAX_READS, category=RuntimeWarning)
    previous = sys.unraisablehook
    if getattr(previous, "quiets_orbax", False):
        return

    def hook(unraisable):
        text = getattr(getattr(unraisable.object, "cr_code", None), "co_filename", "")
        from_orbax = _from_orbax(text if "orbax" in text else "", unraisable.exc_traceback)
        closed_loop = isinstance(unraisable.exc_value, RuntimeError) and "Event loop is closed" in str(
            unraisable.exc_value)
        if not (from_orbax or closed_loop):
            previous(unraisable)

    hook.quiets_orbax = True
    sys.unraisablehook = hook


def _reason(e: Exception) -> str:
    """The first line of an exception, short enough for one line of output."""
    text = str(e).strip().splitlines()[0].split(". See full TensorStore details")[0] if str(e).strip() else ""
    return f"{type(e).__name__}: {text[:120]}" if text else type(e).__name__


def partial_path(run_dir: Path, graph: int) -> Path:
    return Path(run_dir) / "partial" / f"graph_{graph}.npz"


def save_partial(run_dir: Path, graph: int, curves: dict, params, info: dict) -> None:
    """A finished graph's curves, final parameters and timings, written atomically."""
    flat = traverse_util.flatten_dict(params, sep="/")
    arrays = {**{f"curve/{k}": v for k, v in curves.items()}, **{f"param/{k}": np.asarray(v) for k, v in flat.items()},
              "info": np.array(json.dumps(info))}
    partial_path(run_dir, graph).parent.mkdir(exist_ok=True, parents=True)
    results.write_npz(partial_path(run_dir, graph), arrays)


def load_partial(run_dir: Path, graph: int):
    f = results.read_npz(partial_path(run_dir, graph))
    curves = {k[len("curve/"):]: v for k, v in f.items() if k.startswith("curve/")}
    params = traverse_util.unflatten_dict({k[len("param/"):]: v for k, v in f.items() if k.startswith("param/")},
                                          sep="/")
    return curves, params, json.loads(str(f["info"]))
