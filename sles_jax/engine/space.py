"""Search spaces: per dynamic config key a choice, a uniform or a log-uniform range.

A :class:`Space` is declared next to a grid (``SPACE`` beside ``GRID`` in a
``sweeps/`` module) or given on the command line (``--space lr=log:1e-4,1e-2``).
Only dynamic keys can be searched -- they are per-agent data, so every point
of the space trains in the one compiled graph of the grid's static config.

:func:`encode` checks a space against a base config and turns it into a
:class:`Coder`, the arrays the compiled search needs to draw, perturb and
write hyperparameters inside the graph.  Each agent's point is a float
vector, one coordinate per key: the value itself for a range (rounded for
integer fields), the index of the value for a choice.  A choice may set
several per-agent arrays at once (``algorithm`` dqn/ddqn sets ``double``);
its values are tabulated from the config code on the host.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sles_jax.engine.config import (FIELDS, ConfigError, HParams, coerce, group_key, hparams, resolve_group,
                                    validate)

CHOICE, UNIFORM, LOG = 0, 1, 2


@dataclass(frozen=True)
class Choice:
    values: tuple

    def describe(self) -> str:
        return "choice:" + ",".join(map(str, self.values))


@dataclass(frozen=True)
class Range:
    low: float
    high: float
    kind = "uniform"

    def describe(self) -> str:
        return f"{self.kind}:{self.low:g},{self.high:g}"


class Uniform(Range):
    """Uniform in ``[low, high]``."""


class LogUniform(Range):
    """Log-uniform in ``[low, high]``, ``low > 0``."""

    kind = "log"


SCORES = {"return": "eval_return", "solved": "eval_solved"}  # --score: which greedy-test metric ranks agents


@dataclass(frozen=True)
class Space:
    """The keys a search draws (``dims``: key -> Choice | Uniform | LogUniform) and what ranks agents
    (``score``: the greedy tests' mean ``return``, or the share of them ``solved``)."""

    dims: dict = field(default_factory=dict)
    score: str = "return"

    def describe(self) -> dict:
        return {k: d.describe() for k, d in self.dims.items()}

    def with_dims(self, extra: dict) -> "Space":
        return dataclasses.replace(self, dims={**self.dims, **extra})


def parse_dim(item: str) -> tuple[str, object]:
    """``'key=choice:a,b'`` / ``'key=uniform:lo,hi'`` / ``'key=log:lo,hi'`` (``--space``) as a pair."""
    if "=" not in item or ":" not in item.split("=", 1)[1]:
        raise ConfigError(f"--space expects key=choice:a,b,... | key=uniform:low,high | key=log:low,high, "
                          f"got {item!r}")
    key, spec = (s.strip() for s in item.split("=", 1))
    kind, args = (s.strip() for s in spec.split(":", 1))
    values = [v.strip() for v in args.split(",") if v.strip()]
    if kind == "choice":
        return key, Choice(tuple(values))
    if kind not in ("uniform", "log"):
        raise ConfigError(f"invalid search range kind {kind!r} for {key}: allowed are choice, uniform, log")
    try:
        low, high = (float(v) for v in values)
    except ValueError:
        raise ConfigError(f"invalid {kind} range {args!r} for {key}: expected two numbers low,high") from None
    return key, (Uniform if kind == "uniform" else LogUniform)(low, high)


class Coder(NamedTuple):
    """A space as arrays (``D`` coordinates): what the graph needs to draw, perturb and apply points."""

    keys: tuple  # D search keys, in order
    kind: np.ndarray  # int32[D]: CHOICE | UNIFORM | LOG
    low: np.ndarray  # float32[D]: range bounds; choices: 0
    high: np.ndarray  # float32[D]: range bounds; choices: number of values - 1
    integer: np.ndarray  # bool[D]: rounded to whole numbers (integer fields, choice indices)
    columns: tuple  # per coordinate: ((HParams field, float32[values] table or None for the value itself), ...)
    choices: tuple  # per coordinate: the choice's values, or None

    def signature(self) -> tuple:
        """Everything the compiled graph takes from this coder, hashable."""
        arrays = (self.kind, self.low, self.high, self.integer)
        tables = tuple(tuple((n, None if t is None else t.tobytes()) for n, t in cols) for cols in self.columns)
        return (self.keys, *(a.tobytes() for a in arrays), tables)

    def sample(self, key, count: int) -> jax.Array:
        """``count`` points drawn from the space: float32[count, D]."""
        u = jax.random.uniform(key, (count, len(self.keys)))
        lo, hi = jnp.asarray(self.low), jnp.asarray(self.high)
        log_lo, log_hi = (np.log(np.where(self.kind == LOG, b, 1.0)) for b in (self.low, self.high))
        x = jnp.where(self.kind == LOG, jnp.exp(log_lo + u * (log_hi - log_lo)), lo + u * (hi - lo))
        whole = jnp.minimum(jnp.floor(lo + u * (hi + 1 - lo)), hi)  # each choice / whole number equally likely
        return self.clip(jnp.where((self.kind == CHOICE) | (self.integer & (self.kind == UNIFORM)), whole, x))

    def clip(self, point: jax.Array) -> jax.Array:
        """Into the bounds, integer coordinates rounded."""
        point = jnp.where(self.integer, jnp.round(point), point)
        return jnp.clip(point, self.low, self.high)

    def perturb(self, key, point: jax.Array, resample: float, factors: tuple) -> jax.Array:
        """PBT's explore step (Jaderberg et al. 2017, sec. 4): per coordinate, with probability
        ``resample`` a fresh draw from the space, else a range value times one of ``factors``
        (clipped to the range) and a choice moved to a neighbouring value (as Ray Tune does)."""
        k_coin, k_draw, k_factor = jax.random.split(key, 3)
        fresh = self.sample(k_draw, point.shape[0])
        pick = jax.random.randint(k_factor, point.shape, 0, len(factors))
        factor = jnp.asarray(factors, jnp.float32)[pick]
        step = jnp.where(pick < len(factors) / 2, -1.0, 1.0)  # below / above the middle factor
        moved = self.clip(jnp.where(self.kind == CHOICE, point + step, point * factor))
        return jnp.where(jax.random.uniform(k_coin, point.shape) < resample, fresh, moved)

    def write(self, hp: HParams, point: jax.Array) -> HParams:
        """``hp`` with every searched per-agent array set from ``point`` (float32[agents, D])."""
        out = hp._asdict()
        for d, cols in enumerate(self.columns):
            for name, table in cols:
                value = point[:, d] if table is None else jnp.asarray(table)[point[:, d].astype(jnp.int32)]
                out[name] = value.astype(out[name].dtype)
        return HParams(**out)

    def values(self, point) -> dict:
        """One agent's point as config values (``--set``-ready: choices as their value)."""
        out = {}
        for d, key in enumerate(self.keys):
            x = float(point[d])
            if self.choices[d] is not None:
                out[key] = self.choices[d][int(round(x))]
            else:
                out[key] = int(round(x)) if self.integer[d] else float(np.float32(x))
        return out


def _error(key, message) -> ConfigError:
    return ConfigError(f"invalid search key {key!r}: {message}")


def _check_range(key, dim, field_) -> None:
    if field_.array_dtype is None or field_.array_dtype.kind not in "iuf" or field_.value_type not in (int, float):
        raise _error(key, f"a range needs a numeric field; {key} takes {field_.value_type.__name__}, "
                          "so give it as a choice")
    if field_.data is not None:
        raise _error(key, "its per-agent value is computed from other fields, so it can only be a choice")
    if not (np.isfinite(dim.low) and np.isfinite(dim.high)) or not dim.low < dim.high:
        raise ConfigError(f"empty search range for {key}: [{dim.low:g}, {dim.high:g}] needs low < high")
    if isinstance(dim, LogUniform) and dim.low <= 0:
        raise ConfigError(f"invalid log-uniform range for {key}: its low bound {dim.low:g} must be > 0")


def _one_graph(key, configs, base) -> None:
    for c in configs:
        if group_key(c) != group_key(base):
            raise _error(key, f"{key}={getattr(c, key)} needs another compiled graph than {key}="
                              f"{getattr(base, key)} (another learner family); search within one")


def encode(space: Space, base) -> tuple[Coder, list]:
    """Check ``space`` against the ``base`` config; return its :class:`Coder` and its extremes
    (``(key, value)`` for every choice value and range bound), over which the graph's 'auto' static
    fields (``max_batch``, ``n_max``) are resolved.  Bad spaces raise ``ConfigError`` (exit 2)."""
    if space.score not in SCORES:
        raise ConfigError(f"invalid search score {space.score!r}: allowed are {', '.join(SCORES)}")
    if not space.dims:
        raise ConfigError("the search space is empty: give at least one key (--space key=...)")
    base_row = hparams(base)._asdict()
    kinds, lows, highs, integer, columns, choices, corners, extremes = [], [], [], [], [], [], [], []
    owner: dict[str, str] = {}
    for key, dim in space.dims.items():
        if key not in FIELDS:
            coerce(key, None)  # raises the config's own 'unknown config key' line, with its suggestion
        f = FIELDS[key]
        if f.static:
            raise _error(key, "it is static (it fixes array shapes), so a search cannot vary it inside "
                              "one graph; set it with --set")
        if key == "seed":
            raise _error(key, "agent seeds come from the search's --seed")
        if isinstance(dim, Choice):
            if not dim.values:
                raise ConfigError(f"empty search choice for {key}: give at least one value")
            values = tuple(coerce(key, v) for v in dim.values)
            configs = [base.replace(**{key: v}) for v in values]
            _one_graph(key, configs, base)
            for c in configs:
                validate(c)
            rows = [hparams(c)._asdict() for c in configs]
            changed = [n for n in base_row  # NaN (an adapter's 'its own value') equals NaN
                       if any(not np.array_equal(r[n], base_row[n], equal_nan=True) for r in rows)]
            cols = tuple((n, np.array([r[n] for r in rows], np.float32)) for n in changed)
            kinds.append(CHOICE), lows.append(0.0), highs.append(len(values) - 1.0), integer.append(True)
            choices.append(values)
        elif isinstance(dim, Range):
            _check_range(key, dim, f)
            values = (coerce(key, dim.low if f.value_type is float else int(np.ceil(dim.low))),
                      coerce(key, dim.high if f.value_type is float else int(np.floor(dim.high))))
            if not values[0] < values[1]:
                raise ConfigError(f"empty search range for {key}: [{dim.low:g}, {dim.high:g}] holds no two "
                                  "distinct whole numbers")
            configs = [base.replace(**{key: v}) for v in values]
            changed, cols = [key], ((key, None),)
            kinds.append(LOG if isinstance(dim, LogUniform) else UNIFORM), lows.append(float(values[0]))
            highs.append(float(values[1])), integer.append(f.value_type is int), choices.append(None)
        else:
            raise _error(key, f"expected Choice, Uniform or LogUniform, got {type(dim).__name__}")
        for n in changed:
            if n in owner:
                raise ConfigError(f"search keys {owner[n]!r} and {key!r} both set the per-agent value {n!r}")
            owner[n] = key
        _one_graph(key, configs, base)
        columns.append(cols)
        corners += configs
        extremes += [(key, getattr(c, key)) for c in configs]
    resolve_group([base] + corners)  # validates every corner: a bound outside the field's range exits 2
    coder = Coder(tuple(space.dims), np.array(kinds, np.int32), np.array(lows, np.float32),
                  np.array(highs, np.float32), np.array(integer), tuple(columns), tuple(choices))
    return coder, extremes
