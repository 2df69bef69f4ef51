"""What a grid's ``task`` does around training: the hooks the thesis's analyses plug into the engine.

The engine trains agents and writes run directories; it knows nothing of
figures or protocols.  A ``Task`` names the hooks a kind of grid needs, and
the analyses register theirs (``sles_jax.thesis``):

* ``prepare(grid, overrides) -> grid`` before expansion (the bit-flip protocol adds its n axis);
* ``run(configs, run_dir) -> rows`` instead of training (the OU study records noise only);
* ``report(run_dir, configs, rows, meta)`` once the results are written (figures, protocol tables).

``train`` with no hooks is always there, so the engine runs on its own.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

from sles_jax.engine.config import ConfigError


@dataclass(frozen=True)
class Task:
    name: str
    prepare: Optional[Callable] = None
    run: Optional[Callable] = None
    report: Optional[Callable] = None


TASKS: dict[str, Task] = {"train": Task("train")}


def register(task: Task) -> Task:
    TASKS[task.name] = task
    return task


def get(name: str) -> Task:
    if name not in TASKS:
        raise ConfigError(f"unknown task {name!r}: known are {', '.join(TASKS)}")
    return TASKS[name]
