"""Named grids: a base config, axes to sweep, and a number of seeds.

Precedence, lowest first: ``Config`` defaults, the environment's
``default_config()``, the grid's ``base``, the grid's ``axes``, then the
user's overrides (``--set``).  An override of an axis field replaces that axis
by the single value.  Agent seeds are ``seed + 0 .. seed + seeds - 1``.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import envs_mjx
from sles_jax.config import Config, ConfigError, coerce, validate


@dataclass(frozen=True)
class Grid:
    name: str
    description: str
    base: dict = field(default_factory=dict)
    axes: dict = field(default_factory=dict)  # field -> list of values
    seeds: int = 5


def expand(grid: Grid, overrides: dict | None = None, seeds: int | None = None) -> list[Config]:
    """Every agent of ``grid`` as a validated ``Config`` (axes in order, seeds innermost)."""
    overrides = {k: coerce(k, v) for k, v in (overrides or {}).items()}
    seeds = grid.seeds if seeds is None else seeds
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds <= 0:
        raise ConfigError(f"invalid seeds {seeds!r}: must be an integer >= 1")
    base = {k: coerce(k, v) for k, v in grid.base.items()}
    env = overrides.get("env", base.get("env", Config.env))
    if env not in envs_mjx.ENVS:
        raise ConfigError(f"invalid env {env!r}: allowed are {', '.join(envs_mjx.ENVS)}")
    fixed = {**envs_mjx.get(env).default_config(), **base, **overrides}
    axes = {k: [coerce(k, v) for v in values] for k, values in grid.axes.items() if k not in overrides}
    for k, values in axes.items():
        if not values:
            raise ConfigError(f"grid axis {k!r} has no values")
    configs = []
    for point in itertools.product(*axes.values()):
        cfg = Config(**{**fixed, **dict(zip(axes, point))})
        for i in range(seeds):
            agent = cfg.replace(seed=cfg.seed + i)
            validate(agent)
            configs.append(agent)
    return configs


def varied_fields(grid: Grid, overrides: dict | None = None) -> list[str]:
    """The config fields a grid varies (its axes not pinned by overrides), then ``seed``."""
    return [k for k in grid.axes if k not in (overrides or {})] + ["seed"]
