"""Named grids: a base config, axes to sweep, and a number of seeds.

An axis is a config field with a list of values, or a named list of dicts
that set several fields together (e.g. ``"method": [{"algorithm": "ddpg",
"exploration": "ou"}, ...]``, for combinations that are not a product).
Precedence, lowest first: ``Config`` defaults (the agent's learner's own where
it declares one, ``algorithms/<learner>.py: DEFAULTS``), the environment's
``default_config()``, the preset of the agent's environment and learner
(``engine/presets.py``; ``preset=none`` skips it), the grid's ``base``, the
grid's ``axes``, then the user's overrides (``--set``).  An override of a field replaces every axis
that sets it by the single value.  Agent seeds are ``seed + 0 .. seed + seeds - 1``.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import envs_mjx
from sles_jax.engine import presets
from sles_jax.engine.config import FIELDS, Config, ConfigError, coerce, validate


@dataclass(frozen=True)
class Grid:
    name: str
    description: str
    base: dict = field(default_factory=dict)
    axes: dict = field(default_factory=dict)  # field -> values, or name -> list of {field: value}
    seeds: int = 5
    task: str = "train"  # "train", or "ou_study" (noise processes only, thesis 3.4.1)


def axis_points(name: str, values) -> list[dict]:
    """An axis as a list of ``{field: value}`` settings."""
    if not values:
        raise ConfigError(f"grid axis {name!r} has no values")
    if name in FIELDS:
        return [{name: coerce(name, v)} for v in values]
    if not all(isinstance(v, dict) for v in values):
        raise ConfigError(f"grid axis {name!r} is not a config field, so its values must be dicts of fields")
    return [{k: coerce(k, v) for k, v in point.items()} for point in values]


def expand(grid: Grid, overrides: dict | None = None, seeds: int | None = None) -> list[Config]:
    """Every agent of ``grid`` as a validated ``Config`` (axes in order, seeds innermost)."""
    overrides = {k: coerce(k, v) for k, v in (overrides or {}).items()}
    seeds = grid.seeds if seeds is None else seeds
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds <= 0:
        raise ConfigError(f"invalid seeds {seeds!r}: must be an integer >= 1")
    base = {k: coerce(k, v) for k, v in grid.base.items()}
    env = overrides.get("env", base.get("env", Config.env))
    if why := envs_mjx.known(env):
        raise ConfigError(f"invalid env {env!r}: {why}")
    env_defaults = envs_mjx.get(env).default_config()
    axes = [axis_points(k, v) for k, v in grid.axes.items()]
    axes = [points for points in axes if not set(points[0]) & set(overrides)]
    configs = []
    for point in itertools.product(*axes):
        chosen = {**base, **{k: v for setting in point for k, v in setting.items()}, **overrides}
        name, settings = preset_of(chosen)
        cfg = Config(**{**env_defaults, **settings, **chosen, "preset": name})
        for i in range(seeds):
            agent = cfg.replace(seed=cfg.seed + i)
            validate(agent)
            configs.append(agent)
    return configs


def preset_of(chosen: dict) -> tuple[str, dict]:
    """``(name, settings)`` of the preset (``engine/presets.py``) an agent takes under what its grid point and
    ``--set`` choose (``("none", {})`` where none applies)."""
    env, algorithm = chosen.get("env", Config.env), chosen.get("algorithm", Config.algorithm)
    asked = chosen.get("preset", Config.preset)
    if asked not in presets.CHOICES:
        raise ConfigError(f"invalid preset {asked!r}: allowed are {', '.join(presets.CHOICES)}")
    preset = presets.chosen(env, algorithm, asked)
    if preset is None:
        return "none", {}
    if why := presets.mismatch(preset, env, algorithm):
        raise ConfigError(f"invalid preset {asked!r}: {why}")
    return preset.name, presets.settings_for(preset, chosen)


def varied_fields(grid: Grid, overrides: dict | None = None) -> list[str]:
    """The config fields a grid varies (its axes not pinned by overrides), then ``seed``."""
    out = []
    for name, values in grid.axes.items():
        keys = [name] if name in FIELDS else list(dict.fromkeys(k for v in values for k in v))
        if not set(keys) & set(overrides or {}):
            out += [k for k in keys if k not in out]
    return out + ["seed"]
