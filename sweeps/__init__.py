"""Named grids, one module per grid, each defining ``GRID`` (a ``sles_jax.engine.grid.Grid``) and,
for ``python -m sles_jax.search``, optionally ``SPACE`` (a ``sles_jax.engine.space.Space``), and
search scripts (modules without ``GRID``, run as ``python -m sweeps.NAME``).

Found through the installed package, so ``python -m sles_jax.sweep --grid NAME``
works from any directory.
"""
from __future__ import annotations

import importlib
import pkgutil

from sles_jax.engine.config import ConfigError
from sles_jax.engine.grid import Grid


def names() -> list[str]:
    """The named grids: modules of this package that define ``GRID``."""
    modules = (m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))
    return sorted(n for n in modules if hasattr(importlib.import_module(f"{__name__}.{n}"), "GRID"))


def get(name: str) -> Grid:
    if name not in names():
        raise ConfigError(f"unknown grid {name!r}: available are {', '.join(names())}")
    return importlib.import_module(f"{__name__}.{name}").GRID


def space(name: str):
    """The search space declared beside grid ``name`` (``SPACE``), or None."""
    get(name)
    return getattr(importlib.import_module(f"{__name__}.{name}"), "SPACE", None)
