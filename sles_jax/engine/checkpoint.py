"""Checkpoints of a running sweep, with Orbax.

``RUN_DIR/checkpoints/<step>/`` holds the graph in progress: its full carry
(learners, optimizers, replay memories, exploration and environment states,
keys) and its per-episode metrics so far, plus a JSON record of where it
stands.  Orbax writes a step to a temporary directory and renames it when
complete, so a kill during a save leaves the previous checkpoint intact; only
the newest complete one is kept.  Finished graphs are written once, to
``RUN_DIR/partial/graph_<g>.npz``, and never change again.
"""
from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp
from flax import traverse_util

from sles_jax.engine import results


class Checkpoints:
    def __init__(self, run_dir: Path):
        self.dir = (Path(run_dir) / "checkpoints").absolute()
        options = ocp.CheckpointManagerOptions(max_to_keep=1, enable_async_checkpointing=False,
                                               cleanup_tmp_directories=True)
        self.manager = ocp.CheckpointManager(self.dir, options=options)

    def save(self, step: int, carry, metrics: dict, info: dict) -> int:
        """Save; returns the checkpoint's size in bytes."""
        shapes = {k: [list(v.shape), str(v.dtype)] for k, v in metrics.items()}
        self.manager.save(step, args=ocp.args.Composite(
            carry=ocp.args.StandardSave(carry), history=ocp.args.StandardSave(metrics),
            info=ocp.args.JsonSave({**info, "metric_shapes": shapes})))
        self.manager.wait_until_finished()
        return sum(f.stat().st_size for f in (self.dir / str(step)).rglob("*") if f.is_file())

    def latest_info(self) -> dict | None:
        step = self.manager.latest_step()
        if step is None:
            return None
        return {**self.manager.restore(step, args=ocp.args.Composite(info=ocp.args.JsonRestore()))["info"],
                "step": step}

    def restore(self, info: dict, abstract_carry):
        """The carry (placed as ``abstract_carry``'s shardings say) and the metrics of checkpoint ``info``."""
        abstract_metrics = {k: jax.ShapeDtypeStruct(tuple(shape), np.dtype(dtype))
                            for k, (shape, dtype) in info["metric_shapes"].items()}
        restored = self.manager.restore(info["step"], args=ocp.args.Composite(
            carry=ocp.args.StandardRestore(abstract_carry), history=ocp.args.StandardRestore(abstract_metrics)))
        return restored["carry"], {k: np.asarray(v) for k, v in restored["history"].items()}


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
    with np.load(partial_path(run_dir, graph)) as f:
        curves = {k[len("curve/"):]: f[k] for k in f.files if k.startswith("curve/")}
        params = traverse_util.unflatten_dict({k[len("param/"):]: f[k] for k in f.files if k.startswith("param/")},
                                              sep="/")
        return curves, params, json.loads(str(f["info"]))
