"""Verdict statistics for the thesis's claims: bootstrap-t intervals, one-sided p-values, Holm's correction and
leave-one-out robustness (issue 30).

A measurement is a :class:`Sample`: a statistic over ``k`` independent units (seeds, attempts of the bit-flip
protocol, repeated timings) that can be recomputed on resampled units and on the units less one.
:func:`interval` gives the point value and a 95 % interval of one sample, or of the difference of two:
``value +- t(0.975, k - 1) * se``, where ``se`` is the bootstrap standard deviation of the statistic times
``sqrt(k / (k - 1))`` -- for a mean this is the usual ``s / sqrt(k)``, so the interval is Student's t
interval, and any other statistic (the protocol's success rate and largest n, the OU study's late rise)
gets the same treatment.  A percentile bootstrap over 5 seeds covers about 85 % of the time, not 95
(``tests/test_claims.py`` simulates both); this interval covers >= 93 % of normal, skewed, 0/1 and
protocol data at 5 units.  Two refinements keep it honest where the data are degenerate:

* bit-flip protocol samples resample *outcomes*, not attempts: attempt ``a`` at ``n`` of a cell succeeds in a
  draw when its uniform falls below the Jeffreys-smoothed rate ``(s_n + 1/2) / (A + 1)`` of that cell, so an
  n that no attempt solved can be solved in a draw and one that every attempt solved can fail -- the largest
  solved n has an interval on both sides of what was observed.  Two arms over the same attempts (the same
  seeds of the same cells) redraw their outcomes *jointly* (:func:`protocol_difference`): at each cell and
  n, an attempt's pair of outcomes comes from the smoothed shares of the four joint outcomes the attempts
  showed, ``(c_xy + 1/4) / (A + 1)`` (each arm's own share is then its Jeffreys rate), so two arms move
  together in the draws as much as their real outcomes did.  Shared uniforms against each arm's own rate (before issue 45) made them move together
  far more than that: such a paired difference covered 0.87-0.88 in simulation.  The interval takes the
  normal quantile, as the standard error is the outcome model's (at 5 attempts a t(4) quantile covered
  0.99-1.0 in simulation, the normal 0.94-1.0).
* a proportion whose ``k`` units are all equal (every seed at 0, say) has zero spread, which is no evidence
  of zero spread: its standard error is floored at the Jeffreys one, ``sqrt(p (1 - p) / k)`` with
  ``p = (k x + 1/2) / (k + 1)``.

* per-seed values that fall into two clusters -- a few seeds learned, the rest not (the rover, pendulum
  returns) -- are flagged (:func:`bimodal`; the report shows it, ``--decide`` gives such a claim at least
  ``BIMODAL_UNITS`` seeds).  Where a sample shows both clusters the t interval covers >= 0.93 of the mixture's
  mean at 5 seeds (simulated: a share of 0.1-0.5 of seeds in the upper mode); where the rarer mode is in none
  of the 5 seeds no interval from those seeds can cover it (a t interval covered 0.42-0.67 unconditionally,
  issue 45), and nothing flags that: more seeds are the only remedy.

Where both samples are over the same seeds (agents sharing seeds) the seed draws are paired: resampling seeds
jointly keeps the two arms' real joint outcomes.  Every draw comes
from a ``numpy.random.Generator`` seeded from the claim's id (:func:`rng_for`), so a report is reproducible
and one claim's draws do not depend on the others.

The verdict (:func:`verdict`) compares the interval with the thesis's direction: ``agrees`` when the whole
interval lies on the thesis's side of the threshold, ``disagrees`` when it lies wholly on the other side,
``undecided`` when it straddles.  "Similar" claims (``~``) agree when the interval lies inside
``[-margin, margin]`` and disagree when it lies wholly outside.  :func:`p_values` gives the one-sided
p-values behind those two decisions (``agrees`` at level 95 % is ``p_agree < 0.025``), :func:`holm` Holm's
step-down adjustment over a family of tests.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

N_BOOT = 4000
LEVEL = 0.95
ROBUST = 0.8  # a verdict that fewer than this share of the leave-one-unit-out subsets keep is reported undecided
AGREES, DISAGREES, UNDECIDED = "agrees", "disagrees", "undecided"
RELATIONS = (">", "<", "~")
BIMODAL_GAP = 8.0  # a sample is bimodal when its largest gap exceeds this many within-cluster standard deviations
BIMODAL_UNITS = 20  # the seeds --decide gives a claim with a bimodal arm, at least


def rng_for(name: str) -> np.random.Generator:
    """The generator of one claim's draws: seeded by the CRC-32 of its id."""
    return np.random.default_rng(zlib.crc32(name.encode()))


@dataclass(frozen=True)
class Sample:
    """A statistic over ``k`` resamplable units.

    ``value``: the statistic on the data as measured.  ``stat(draws)``: the statistic of each of ``B`` draws,
    ``draws`` of shape ``(B, *shape)`` made by :meth:`draw` -- unit indices drawn with replacement along the
    last axis (independently for every position of the leading axes), or, for ``kind="uniform"``, uniforms
    in ``[0, 1)`` that the statistic turns into outcomes (the bit-flip protocol).  ``units``: what the units
    are ("seed 0-4", ...): samples over equal units and shapes are paired.  ``count``: how many units, as the
    report states it.  ``without(j)``: the same sample with unit ``j`` left out (robustness).  ``floor``: a
    standard error the interval never goes below.
    """

    k: int
    value: float
    stat: Callable[[np.ndarray], np.ndarray]
    shape: tuple
    units: tuple
    count: str
    without: Callable[[int], "Sample"] | None = None
    floor: float = 0.0
    kind: str = "index"
    dof: float | None = None  # degrees of freedom of the interval's t quantile (None: k - 1)
    short_of: str = ""  # set where the run is shorter than the claim's horizon: it can confirm, not refute
    minus: Callable[["Sample", Callable], "Sample"] | None = None  # (other, op) -> op(self, other) drawn jointly
    outcomes: np.ndarray | None = None  # the protocol's bool outcomes [cells, N, A] (what ``minus`` pairs)
    bimodal: str = ""  # per-unit values in two clusters (:func:`bimodal`): what the report and --decide flag

    def point(self) -> float:
        return self.value

    def draw(self, rng: np.random.Generator, n_boot: int) -> np.ndarray:
        if self.kind == "uniform":
            return rng.random((n_boot, *self.shape))
        return rng.integers(0, self.k, size=(n_boot, *self.shape))

    def less(self, j: int) -> "Sample":
        """The sample without unit ``j``, still paired with any sample it was paired with."""
        if self.without is None:
            raise ValueError("this sample cannot leave a unit out")
        return replace(self.without(j), units=(*self.units, "without", j), short_of=self.short_of)


def jeffreys_floor(values: np.ndarray) -> float:
    """The standard error of ``k`` equal 0/1 units (all 0 or all 1), from the Jeffreys-smoothed proportion;
    0 for units that vary or lie strictly between 0 and 1."""
    k = len(values)
    if not (np.all(values == 0) or np.all(values == 1)):
        return 0.0
    p = (k * float(values[0]) + 0.5) / (k + 1)
    return math.sqrt(p * (1 - p) / k)


def bimodal(values) -> str:
    """A note where the per-unit values fall into two clusters, else ``""``: split at their largest gap, the
    gap is more than ``BIMODAL_GAP`` times the clusters' pooled standard deviation (or the clusters have no
    spread at all); fewer than 5 values are never flagged.  At 5 units normal values are flagged 3-4 % of the time, uniform 6 %, log-normal 18 %
    (simulated); a mixture whose modes lie 10 standard deviations apart, whenever the gap shows."""
    v = np.sort(np.asarray(values, np.float64))
    k = len(v)
    if k < 5:  # 3 or 4 values (timing sessions) leave the within-cluster spread all but unestimated
        return ""
    gaps = np.diff(v)
    j = int(gaps.argmax())
    low, high = v[: j + 1], v[j + 1:]
    within = math.sqrt((((low - low.mean()) ** 2).sum() + ((high - high.mean()) ** 2).sum()) / (k - 2))
    if gaps[j] == 0 or gaps[j] <= BIMODAL_GAP * within:
        return ""
    return f"bimodal: {len(high)} of {k} units at {high.mean():.4g}, {len(low)} at {low.mean():.4g}"


def mean_sample(values, units: tuple, what: str = "seeds", proportion: bool = False) -> Sample:
    """The mean of per-unit values (one value per seed, run or repeat); ``proportion``: the values are
    shares in [0, 1], so ``k`` equal 0/1 values get the Jeffreys floor."""
    v = np.asarray(values, np.float64)
    if v.ndim != 1 or len(v) == 0 or not np.isfinite(v).all():
        raise ValueError(f"need finite per-unit values, got {v!r}")
    return Sample(len(v), float(v.mean()), lambda idx: v[idx].mean(axis=-1), (len(v),), tuple(units),
                  f"{len(v)} {what}", lambda j: mean_sample(np.delete(v, j), units, what, proportion),
                  jeffreys_floor(v) if proportion else 0.0, bimodal=bimodal(v))


def resampled(values: np.ndarray, statistic: Callable[[np.ndarray], np.ndarray], units: tuple, count: str) -> Sample:
    """Any ``statistic(values[idx])`` over the first axis of ``values`` (units), resampled by index."""
    v = np.asarray(values)
    return Sample(len(v), float(statistic(v[None])[0]), lambda idx: statistic(v[idx]), (len(v),), tuple(units),
                  count, lambda j: resampled(np.delete(v, j, axis=0), statistic, units, count))


def combine(a: Sample, b: Sample, op: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Sample:
    """``op(a, b)`` of two samples over the same units as one sample (e.g. a difference inside a difference):
    seeds resampled jointly, or the protocol's outcomes drawn jointly (:func:`protocol_difference`)."""
    if not same_units(a, b):
        raise ValueError("combine needs samples over the same units")
    if a.kind != "index" and paired(a, b):
        return a.minus(b, op)
    value, less = float(op(np.float64(a.value), np.float64(b.value))), lambda j: combine(a.less(j), b.less(j), op)
    flag = "; ".join(x for x in (a.bimodal, b.bimodal) if x)
    if a.kind == "index":
        return Sample(a.k, value, lambda d: op(a.stat(d), b.stat(d)), a.shape, a.units, a.count, less,
                      math.hypot(a.floor, b.floor), a.kind, a.dof, bimodal=flag)
    # outcome draws with no joint model (a difference of differences): the two drawn independently
    return Sample(a.k, value, lambda d: op(a.stat(d[:, 0]), b.stat(d[:, 1])), (2, *a.shape), a.units, a.count,
                  less, math.hypot(a.floor, b.floor), a.kind, a.dof)


def same_units(a: Sample, b: Sample) -> bool:
    """Both over the same units and shapes (the same seeds, or the same attempts of the same cells)."""
    return a.shape == b.shape and a.units == b.units and a.kind == b.kind


def paired(a: Sample, b: Sample) -> bool:
    """Whether ``a - b`` is drawn jointly: seeds resampled together, or the protocol's outcomes drawn from the
    arms' joint outcomes (module docstring)."""
    return same_units(a, b) and (a.kind == "index" or (a.minus is not None and b.outcomes is not None))


@dataclass(frozen=True)
class Interval:
    value: float  # the statistic (or difference) on the data as measured
    low: float
    high: float
    paired: bool
    se: float = math.nan
    df: float = math.nan


def _variance(sample: Sample, boot: np.ndarray) -> float:
    """The bootstrap variance; for index resampling with the small-sample factor ``k / (k - 1)`` (a mean's is
    then ``s^2 / k``)."""
    if sample.kind == "uniform":
        return float(boot.var(ddof=1))
    return float(boot.var(ddof=1)) * sample.k / (sample.k - 1) if sample.k > 1 else math.inf


def _t():
    """scipy's t distribution (scipy is a dependency of jax), imported when a report needs it: every sweep
    imports this module through the thesis's task hooks, and scipy.stats takes about half a second to import."""
    from scipy import stats as scipy_stats

    return scipy_stats.t


def t_half_width(s, k):
    """Half the width of the 95 % Student's t interval of a mean of ``k`` values with sample std ``s``
    (arrays broadcast; 0 where ``k`` < 2): the interval :func:`interval` gives a mean."""
    k = np.asarray(k)
    return np.where(k > 1, _t().ppf(0.5 + LEVEL / 2, np.maximum(k - 1, 1)) * np.asarray(s) / np.sqrt(np.maximum(k, 1)),
                    0.0)


def _dof(sample: Sample) -> float:
    return sample.k - 1 if sample.dof is None else sample.dof


def interval(a: Sample, b: Sample | None, rng: np.random.Generator, n_boot: int | None = None) -> Interval:
    """Point value and 95 % interval of ``a`` or, with ``b``, of ``a - b`` (paired where :func:`paired`):
    ``value +- t(0.975, df) se``, ``se`` from ``n_boot`` bootstrap draws (default ``N_BOOT``; module
    docstring), ``df = k - 1`` for index resampling (unpaired: the smaller), the normal quantile for the
    protocol's outcome draws."""
    n_boot = N_BOOT if n_boot is None else n_boot
    if b is not None and paired(a, b):
        return replace(interval(combine(a, b, np.subtract), None, rng, n_boot), paired=True)
    draws_a = a.draw(rng, n_boot)
    floor2 = a.floor ** 2 + (b.floor ** 2 if b is not None else 0.0)
    if b is None:
        var = _variance(a, a.stat(draws_a))
        df = _dof(a)
    else:
        var = _variance(a, a.stat(draws_a)) + _variance(b, b.stat(b.draw(rng, n_boot)))
        df = min(_dof(a), _dof(b))
    value = a.value - (b.value if b is not None else 0.0)
    se = math.sqrt(var + floor2)
    half = _t().ppf(0.5 + LEVEL / 2, df) * se if df >= 1 else math.inf
    return Interval(float(value), float(value - half), float(value + half), False, se, df)


def percentile_bounds(values: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOT,
                      level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """The percentile bootstrap interval of the mean over the last axis (the report's interval until issue
    30: kept to show, in the coverage test, that it is too narrow)."""
    v = np.asarray(values, np.float64)
    idx = rng.integers(0, v.shape[-1], size=(*v.shape[:-1], n_boot, v.shape[-1]))
    boot = np.take_along_axis(v[..., None, :], idx, axis=-1).mean(axis=-1)
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(boot, [tail, 100 - tail], axis=-1)
    return low, high


def coverage(bounds: Callable, n: int, trials: int, seed: int, draw=None, truth: float = 0.0) -> float:
    """The share of ``trials`` synthetic samples of ``n`` units whose interval ``bounds(values [trials, n],
    rng) -> (low, high)`` holds ``truth``; ``draw(rng, shape)`` makes the units (default: standard normal,
    whose mean is the default truth 0)."""
    rng = np.random.default_rng(seed)
    values = (draw or (lambda r, shape: r.standard_normal(shape)))(rng, (trials, n))
    low, high = bounds(values, rng)
    return float(np.mean((low <= truth) & (truth <= high)))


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


def p_values(iv: Interval, relation: str, threshold: float = 0.0, margin: float = 0.0) -> tuple[float, float]:
    """One-sided p-values ``(p_agree, p_disagree)`` of the t statistic behind :func:`verdict`: the interval
    agrees exactly when ``p_agree < (1 - LEVEL) / 2`` (for ``~``, both one-sided tests of the two one-sided
    tests procedure), disagrees exactly when ``p_disagree`` is."""
    def tail(c, side):  # p of "the truth is beyond c on ``side``" (+1 above, -1 below)
        if not math.isfinite(iv.se) or iv.df < 1:
            return 1.0
        if iv.se == 0:
            return 0.0 if side * (iv.value - c) > 0 else 1.0
        return float(_t().sf(side * (iv.value - c) / iv.se, iv.df))

    above, below = (lambda c: tail(c, 1)), (lambda c: tail(c, -1))

    if relation == ">":
        return above(threshold), below(threshold)
    if relation == "<":
        return below(threshold), above(threshold)
    if relation == "~":
        return (max(above(threshold - margin), below(threshold + margin)),
                min(above(threshold + margin), below(threshold - margin)))
    raise ValueError(f"unknown relation {relation!r}: allowed are {', '.join(RELATIONS)}")


def holm(p: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values: the i-th smallest times ``m - i`` (i from 0), made monotone, at most
    1; rejecting where the adjusted value is below ``alpha`` keeps the family-wise error at most ``alpha``."""
    p = np.asarray(p, np.float64)
    m = len(p)
    order = np.argsort(p, kind="stable")
    adjusted = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adjusted
    return out.tolist()


def overall(verdicts: list[str]) -> str:
    """A claim of several tests: agrees if all agree, disagrees if any disagrees, else undecided."""
    if verdicts and all(v == AGREES for v in verdicts):
        return AGREES
    return DISAGREES if DISAGREES in verdicts else UNDECIDED


def protocol_outcome(s: np.ndarray, statistic: str) -> np.ndarray:
    """The bit-flip protocol's ``success_rate`` or ``max_n`` (thesis 3.4.2) of outcomes ``s``: bool
    ``[cells, B, N, A]``, per (method, batch size) cell and draw, whether attempt ``a`` at ``n = 1 .. N``
    solved (at least one attempt).  The protocol goes on to ``n + 1`` while some attempt of ``n`` succeeded;
    the visited n's attempts all count.  Returns ``[B]``: the statistic averaged over cells."""
    # successes per n, laid out as ``s`` (so the means below add in the same order), summed attempt by attempt:
    # numpy's reduction along the short last axis was the slow part of a claim's interval
    count = np.zeros_like(s[..., 0], np.int32)
    for a in range(s.shape[-1]):
        count += s[..., a]
    leading = np.cumprod(count > 0, axis=-1)  # n solved with every smaller n solved
    if statistic == "max_n":
        return leading.sum(axis=-1).mean(axis=0)
    if statistic != "success_rate":
        raise ValueError(f"unknown protocol statistic {statistic!r}")
    visited = np.concatenate([np.ones_like(leading[..., :1]), leading[..., :-1]], axis=-1)
    solved = (count * visited).sum(axis=-1)
    return (solved / (visited.sum(axis=-1) * s.shape[-1])).mean(axis=0)


def _joint_rates(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[cells, N, 4]``: the smoothed shares ``(c + 1/4) / (A + 1)`` of the joint outcomes (a, b) = (0, 0),
    (0, 1), (1, 0), (1, 1) over the attempts, cumulated (a uniform below entry j draws outcome j or an earlier
    one).  Each arm's own share is then its Jeffreys rate ``(s + 1/2) / (A + 1)``, as :func:`protocol_sample`
    draws it alone."""
    codes = 2 * a.astype(int) + b.astype(int)  # [cells, N, A]
    counts = np.stack([(codes == c).sum(axis=-1) for c in range(4)], axis=-1)
    return np.cumsum((counts + 0.25) / (a.shape[-1] + 1), axis=-1)


def protocol_difference(a: np.ndarray, b: np.ndarray, statistic: str, op, units: tuple, count: str) -> Sample:
    """``op(statistic of a, statistic of b)`` of two protocol arms over the same attempts (bool ``[cells, N,
    A]`` each), drawn jointly: attempt ``t`` of cell ``c`` at ``n`` gets the joint outcome its uniform picks
    from :func:`_joint_rates`."""
    cum = _joint_rates(a, b)

    def stat(u):
        u = np.moveaxis(u, 1, 0)  # [cells, B, N, A]
        at = lambda j: u >= cum[:, None, :, None, j]  # noqa: E731  (the bounds increase: u passes 0..3 of them)
        first = at(1)  # the joint outcome is (1, .): u passed two bounds or three
        return op(protocol_outcome(first, statistic), protocol_outcome((at(0) & ~first) | at(2), statistic))

    value = float(op(protocol_outcome(a[:, None], statistic)[0], protocol_outcome(b[:, None], statistic)[0]))
    less = lambda j: protocol_difference(np.delete(a, j, axis=2), np.delete(b, j, axis=2), statistic, op, units,
                                         count)
    return Sample(a.shape[-1], value, stat, a.shape, tuple(units), count, less, kind="uniform", dof=math.inf)


def protocol_sample(success: np.ndarray, statistic: str, units: tuple, count: str) -> Sample:
    """The protocol's statistic over ``success`` (bool ``[cells, N, A]``) as a sample whose draws are
    outcomes: attempt ``a`` of cell ``c`` at ``n`` succeeds when its own uniform is below the cell's
    Jeffreys-smoothed rate ``(s_n + 1/2) / (A + 1)`` (module docstring); its interval takes the normal
    quantile (the standard error is the model's, not estimated from ``k`` values)."""
    success = np.asarray(success, bool)
    cells, n_values, attempts = success.shape
    rate = (success.sum(axis=-1) + 0.5) / (attempts + 1)  # [cells, N]
    value = float(protocol_outcome(success[:, None], statistic)[0])
    return Sample(attempts, value,
                  lambda u: protocol_outcome(np.moveaxis(u, 1, 0) < rate[:, None, :, None], statistic),
                  (cells, n_values, attempts), tuple(units), count,
                  lambda j: protocol_sample(np.delete(success, j, axis=2), statistic, units, count),
                  kind="uniform", dof=math.inf,
                  minus=lambda other, op: protocol_difference(success, other.outcomes, statistic, op, units, count),
                  outcomes=success)
