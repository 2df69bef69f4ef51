"""Verdict statistics for the thesis's claims: seeded bootstrap intervals and the verdict rule.

A measurement is a :class:`Sample`: a statistic over independent units (seeds,
attempts of the bit-flip protocol, repeated timings) that can be recomputed on
resampled units.  :func:`interval` gives the point value and a percentile
bootstrap 95 % interval of one sample, or of the difference of two; where both
samples are over the same seeds (agents sharing seeds) the draws are paired,
i.e. the same resampled seeds serve both.  Every draw comes from a
``numpy.random.Generator`` seeded from the claim's id (:func:`rng_for`), so a
report is reproducible and one claim's draws do not depend on the others.

The verdict (:func:`verdict`) compares the interval with the thesis's
direction: ``agrees`` when the whole interval lies on the thesis's side of
the threshold, ``disagrees`` when it lies wholly on the other side,
``undecided`` when it straddles.  "Similar" claims (``~``) agree when the
interval lies inside ``[-margin, margin]`` and disagree when it lies wholly
outside.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Callable

import numpy as np

N_BOOT = 4000
LEVEL = 0.95
AGREES, DISAGREES, UNDECIDED = "agrees", "disagrees", "undecided"
RELATIONS = (">", "<", "~")


def rng_for(name: str) -> np.random.Generator:
    """The generator of one claim's draws: seeded by the CRC-32 of its id."""
    return np.random.default_rng(zlib.crc32(name.encode()))


@dataclass(frozen=True)
class Sample:
    """A statistic over resamplable units.

    ``shape``: the unit index array one draw needs; the last axis is resampled
    with replacement, independently for every position of the leading axes
    (bit-flip: ``(n values, attempts)``; seeds or repeats: ``(count,)``).
    ``stat(idx)``: the statistic for index arrays ``idx`` of shape ``(B, *shape)``, one value per draw.
    ``units``: what the units are ("seed 0-4", ...): samples over equal units are paired.
    ``count``: how many units, as the report states it.
    """

    shape: tuple
    stat: Callable[[np.ndarray], np.ndarray]
    units: tuple
    count: str
    short_of: str = ""  # set where the run is shorter than the claim's horizon: it can confirm, not refute

    def identity(self) -> np.ndarray:
        return np.broadcast_to(np.arange(self.shape[-1]), (1, *self.shape))

    def point(self) -> float:
        return float(self.stat(self.identity())[0])

    def draw(self, rng: np.random.Generator, n_boot: int) -> np.ndarray:
        return rng.integers(0, self.shape[-1], size=(n_boot, *self.shape))


def mean_sample(values, units: tuple, what: str = "seeds") -> Sample:
    """The mean of per-unit values (one value per seed, run or repeat)."""
    v = np.asarray(values, np.float64)
    if v.ndim != 1 or len(v) == 0 or not np.isfinite(v).all():
        raise ValueError(f"need finite per-unit values, got {v!r}")
    return Sample((len(v),), lambda idx: v[idx].mean(axis=-1), tuple(units), f"{len(v)} {what}")


def combine(a: Sample, b: Sample, op: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Sample:
    """``op(a, b)`` of two paired samples as one sample (e.g. a difference inside a difference)."""
    if not paired(a, b):
        raise ValueError("combine needs samples over the same units")
    return Sample(a.shape, lambda idx: op(a.stat(idx), b.stat(idx)), a.units, a.count)


def paired(a: Sample, b: Sample) -> bool:
    return a.shape == b.shape and a.units == b.units


@dataclass(frozen=True)
class Interval:
    value: float  # the statistic (or difference) on the data as measured
    low: float
    high: float
    paired: bool


def interval(a: Sample, b: Sample | None, rng: np.random.Generator, n_boot: int = N_BOOT) -> Interval:
    """Point value and bootstrap interval of ``a`` or, with ``b``, of ``a - b`` (paired where units match)."""
    draws_a = a.draw(rng, n_boot)
    if b is None:
        boot, value, pair = a.stat(draws_a), a.point(), False
    else:
        pair = paired(a, b)
        draws_b = draws_a if pair else b.draw(rng, n_boot)
        boot, value = a.stat(draws_a) - b.stat(draws_b), a.point() - b.point()
    tail = 100 * (1 - LEVEL) / 2
    low, high = np.percentile(boot, [tail, 100 - tail])
    return Interval(float(value), float(low), float(high), pair)


def t_bounds(values: np.ndarray, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """Student-t interval of the mean over the last axis: ``mean +- t(1 - a/2, n - 1) s / sqrt(n)``."""
    from scipy import stats as scipy_stats  # a dependency of jax

    v = np.asarray(values, np.float64)
    n = v.shape[-1]
    half = scipy_stats.t.ppf(0.5 + level / 2, n - 1) * v.std(axis=-1, ddof=1) / np.sqrt(n)
    return v.mean(axis=-1) - half, v.mean(axis=-1) + half


def percentile_bounds(values: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOT,
                      level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """The percentile bootstrap interval of the mean over the last axis (what :func:`interval` gives a mean)."""
    v = np.asarray(values, np.float64)
    idx = rng.integers(0, v.shape[-1], size=(*v.shape[:-1], n_boot, v.shape[-1]))
    boot = np.take_along_axis(v[..., None, :], idx, axis=-1).mean(axis=-1)
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(boot, [tail, 100 - tail], axis=-1)
    return low, high


def coverage(bounds: Callable, n: int, trials: int, seed: int, draw=None) -> float:
    """The share of ``trials`` synthetic samples of ``n`` units whose interval ``bounds(values [trials, n],
    rng) -> (low, high)`` holds the true mean; ``draw(rng, shape)`` makes the units (default: standard
    normal, mean 0) and must have mean 0."""
    rng = np.random.default_rng(seed)
    values = (draw or (lambda r, shape: r.standard_normal(shape)))(rng, (trials, n))
    low, high = bounds(values, rng)
    return float(np.mean((low <= 0.0) & (0.0 <= high)))


def verdict(iv: Interval, relation: str, threshold: float = 0.0, margin: float = 0.0) -> str:
    """agrees / disagrees / undecided: where the interval lies against the thesis's ``relation``."""
    lo, hi = iv.low, iv.high
    if relation == ">":
        return AGREES if lo > threshold else DISAGREES if hi < threshold else UNDECIDED
    if relation == "<":
        return AGREES if hi < threshold else DISAGREES if lo > threshold else UNDECIDED
    if relation == "~":
        if threshold - margin <= lo and hi <= threshold + margin:
            return AGREES
        return DISAGREES if lo > threshold + margin or hi < threshold - margin else UNDECIDED
    raise ValueError(f"unknown relation {relation!r}: allowed are {', '.join(RELATIONS)}")


def overall(verdicts: list[str]) -> str:
    """A claim of several tests: agrees if all agree, disagrees if any disagrees, else undecided."""
    if verdicts and all(v == AGREES for v in verdicts):
        return AGREES
    return DISAGREES if DISAGREES in verdicts else UNDECIDED


def protocol_statistic(success: np.ndarray, idx: np.ndarray, statistic: str) -> np.ndarray:
    """The bit-flip protocol's ``success_rate`` or ``max_n`` (thesis 3.4.2) on resampled attempts.

    ``success``: bool ``[cells, N, A]`` -- per (method, batch size) cell, whether attempt ``a``
    at ``n = 1 .. N`` solved; ``idx``: ``[B, N, A]`` attempt indices per n.  The protocol goes on
    to ``n + 1`` while some attempt of ``n`` succeeded; the visited n's attempts all count.
    Returns ``[B]``: the statistic averaged over cells.
    """
    n_values = np.arange(success.shape[1])
    s = success[:, n_values[None, :, None], idx]  # [cells, B, N, A]
    any_n = s.any(axis=-1)
    leading = np.cumprod(any_n, axis=-1)  # n solved with every smaller n solved
    if statistic == "max_n":
        return leading.sum(axis=-1).mean(axis=0)
    if statistic != "success_rate":
        raise ValueError(f"unknown protocol statistic {statistic!r}")
    visited = np.concatenate([np.ones_like(leading[..., :1]), leading[..., :-1]], axis=-1)
    solved = (s.sum(axis=-1) * visited).sum(axis=-1)
    return (solved / (visited.sum(axis=-1) * success.shape[2])).mean(axis=0)
