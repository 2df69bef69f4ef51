"""Named grids, one module per grid, each defining ``GRID`` (a ``sles_jax.grid.Grid``).

Found through the installed package, so ``python -m sles_jax.sweep --grid NAME``
works from any directory.
"""
from __future__ import annotations

import importlib
import pkgutil

from sles_jax.config import ConfigError
from sles_jax.grid import Grid


def names() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def get(name: str) -> Grid:
    if name not in names():
        raise ConfigError(f"unknown grid {name!r}: available are {', '.join(names())}")
    return importlib.import_module(f"{__name__}.{name}").GRID
