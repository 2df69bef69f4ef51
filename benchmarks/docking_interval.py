"""Is the MJX docking rate over seeds >= a mark, and does the interval that says so cover at this many seeds?

    python -m benchmarks.docking_interval RATE RATE ... [--mark 0.85] [--starts 200] [--trials 20000]
        [--seed 0] [--check-bounds SETS]

Each RATE is one seed's docking rate from the same ``--starts`` held-out start poses
(``benchmarks/rover_docking.py``: every policy is judged from the poses of one ``--pose-seed``).  Printed:

* the mean and its 95 % Student t interval over the seeds, ``mean +- t(0.975, k - 1) s / sqrt(k)``;
* three lower bounds of the mean, each widened for the shared start poses (below): the t interval's lower
  end and two parametric bootstrap-t bounds, ``mean - q s / sqrt(k)`` with ``q`` the 97.5 % quantile of
  ``(m - truth) / se`` over synthetic sets of k seeds drawn from a seed model fitted to the rates, in
  place of Student's t, which is too high on seeds skewed towards 1;
* the verdict: *above* the mark when all three lower bounds are (so no one seed model decides it alone),
  *below* when the t interval's upper end is (widened the same way), else *undecided*;
* the t interval's coverage at this k on synthetic seeds: each seed's true rate drawn from a seed model, its
  observed rate a binomial share of ``--starts`` starts, ``--trials`` sets of k seeds; and how often the
  interval lies wholly above the truth (a wrong "above"; nominal 2.5 %);
* with ``--check-bounds SETS``: how often the verdict's lowest bound lies above the truth, on SETS synthetic
  sets per model, each bound calibrated on its own set with 2 000 trials (a double bootstrap).

The seed models, fitted to the rates' mean and their spread between seeds (the observed variance less the
binomial share's, ``mean (1 - mean) / starts``): *Beta* with that mean and spread; *low tail*, two points
with that mean and spread, the lower one drawn for each seed with probability 0.2 (as two of nine seeds of
the 1-update-per-step grid were far below the rest); and, for coverage only, a Beta piled near 1 (mean 0.95,
spread 0.03).

Shared start poses: every seed meets the same starts, so the mean over seeds also carries the starts' own
sampling error, which more seeds do not shrink.  At most (when a start alone decides whether any policy docks
from it) it is the binomial's, ``sqrt(p (1 - p) / starts)`` (``p`` the mean, Jeffreys-smoothed so that all starts
docked still has one); every bound's half-width is combined with 1.96 of it in quadrature -- conservative where
policies differ on the same start.
"""
from __future__ import annotations

import argparse
import sys
from typing import Callable, NamedTuple

import numpy as np
import scipy.stats

Z = scipy.stats.norm.ppf(0.975)


class Model(NamedTuple):
    label: str
    mean: float  # the true mean rate of a seed drawn from it
    draw: Callable  # shape -> per-seed true rates


def t_interval(values: np.ndarray) -> tuple[float, float, float]:
    """``(mean, low, high)``: Student's 95 % t interval of the mean over the last axis."""
    k = values.shape[-1]
    mean, se = values.mean(-1), values.std(-1, ddof=1) / np.sqrt(k)
    half = scipy.stats.t.ppf(0.975, k - 1) * se
    return mean, mean - half, mean + half


def beta_model(rng, mean: float, sd: float) -> Model:
    """Per-seed rates from the Beta with this mean and standard deviation (``sd`` cut to what a Beta allows)."""
    mean = float(np.clip(mean, 1e-3, 1 - 1e-3))
    sd = float(np.clip(sd, 1e-4, 0.99 * np.sqrt(mean * (1 - mean))))
    common = mean * (1 - mean) / sd**2 - 1
    return Model(f"Beta, mean {mean:.3f}, sd {sd:.3f}", mean,
                 lambda shape: rng.beta(mean * common, (1 - mean) * common, shape))


def low_tail_model(rng, mean: float, sd: float) -> Model:
    """Two points with this mean and standard deviation, the lower one (``2 sd`` below the mean, ``2.5 sd``
    below the upper) drawn for each seed with probability 0.2; both cut to [0, 1], the mean computed after."""
    gap = sd / np.sqrt(0.2 * 0.8)  # points 0.2 / 0.8 apart by ``gap`` have standard deviation ``sd``
    low, high = np.clip(mean - 0.8 * gap, 0.0, 1.0), np.clip(mean + 0.2 * gap, 0.0, 1.0)
    return Model(f"low tail, mean {mean:.3f}, sd {sd:.3f}", float(0.2 * low + 0.8 * high),
                 lambda shape: np.where(rng.random(shape) < 0.2, low, high))


def fitted_models(values: np.ndarray, starts: int, rng) -> dict:
    """The two seed models fitted to ``values``: their mean, and their spread between seeds."""
    mean = float(values.mean())
    between = np.sqrt(max(values.var(ddof=1) - mean * (1 - mean) / starts, 0.0))
    return {"Beta": beta_model(rng, mean, between), "low tail": low_tail_model(rng, mean, between)}


def observe(model: Model, starts: int, shape, rng) -> np.ndarray:
    """Observed rates: each seed's binomial share of ``starts`` starts at its drawn true rate."""
    return rng.binomial(starts, model.draw(shape)) / starts


def coverage(model: Model, starts: int, k: int, trials: int, rng) -> tuple[float, float]:
    """``(share of trials whose t interval holds the true mean, share whose interval lies wholly above it)``."""
    _, low, high = t_interval(observe(model, starts, (trials, k), rng))
    return float(np.mean((low <= model.mean) & (model.mean <= high))), float(np.mean(low > model.mean))


def bootstrap_t_half(values: np.ndarray, model: Model, starts: int, trials: int, rng) -> float:
    """``q s / sqrt(k)``: the half-width of the bootstrap-t lower bound calibrated on ``model``."""
    k = values.size
    observed = observe(model, starts, (trials, k), rng)
    se = np.maximum(observed.std(-1, ddof=1), 1e-9) / np.sqrt(k)
    q = np.quantile((observed.mean(-1) - model.mean) / se, 0.975)
    return float(q * values.std(ddof=1) / np.sqrt(k))


def bounds(values: np.ndarray, starts: int, trials: int, rng) -> tuple[dict, float]:
    """``({name: lower bound}, upper bound)``, every half-width combined with the shared starts' 1.96 se."""
    mean, low, high = t_interval(values)
    smoothed = (mean * starts + 0.5) / (starts + 1)  # Jeffreys: all docked (or none) still has an error
    starts_half = Z * np.sqrt(smoothed * (1 - smoothed) / starts)
    widen = lambda half: float(np.hypot(half, starts_half))  # noqa: E731
    halves = {"t": mean - low, **{name: bootstrap_t_half(values, m, starts, trials, rng)
                                  for name, m in fitted_models(values, starts, rng).items()}}
    return {name: float(mean) - widen(h) for name, h in halves.items()}, float(mean) + widen(high - mean)


def verdict(lows: dict, high: float, mark: float) -> str:
    """*above* when every lower bound is above ``mark``, *below* when the upper bound is under it."""
    return "above" if min(lows.values()) > mark else "below" if high < mark else "undecided"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rates", nargs="+", type=float, help="each seed's docking rate")
    p.add_argument("--mark", type=float, default=0.85)
    p.add_argument("--starts", type=int, default=200, help="start poses each rate was judged on")
    p.add_argument("--trials", type=int, default=20_000, help="synthetic sets per calibration and coverage")
    p.add_argument("--seed", type=int, default=0, help="of the synthetic draws")
    p.add_argument("--check-bounds", type=int, default=0, metavar="SETS",
                   help="check the lowest bound on SETS synthetic sets per model (each calibrated with 2 000 trials)")
    a = p.parse_args(argv)
    values = np.asarray(a.rates)
    if values.size < 2 or not ((0 <= values) & (values <= 1)).all():
        print(f"error: invalid rates {a.rates}: give two or more docking rates, each in [0, 1]", file=sys.stderr)
        return 2
    if a.starts < 1 or a.trials < 100:
        print(f"error: invalid --starts {a.starts} / --trials {a.trials}: need >= 1 start and >= 100 trials",
              file=sys.stderr)
        return 2
    rng = np.random.default_rng(a.seed)
    k, (mean, low, high) = values.size, t_interval(values)
    lows, upper = bounds(values, a.starts, a.trials, rng)
    print(f"{k} seeds: mean {mean:.3f}, sd {values.std(ddof=1):.3f}, 95 % t interval {low:.3f}..{high:.3f}; "
          f"lower bounds with the shared starts: " + ", ".join(f"{n} {v:.3f}" for n, v in lows.items())
          + f", upper {upper:.3f}; verdict against {a.mark}: {verdict(lows, upper, a.mark)} "
          "(above: every lower bound is; below: the upper bound is)")
    models = {**fitted_models(values, a.starts, rng), "near 1": beta_model(rng, 0.95, 0.03)}
    print(f"the t interval at {k} seeds, {a.starts} starts each, {a.trials} synthetic sets per model:")
    for m in models.values():
        share, above = coverage(m, a.starts, k, a.trials, rng)
        print(f"  {m.label}: covers {share:.3f}, wholly above the truth {above:.3f} (nominal 0.025)")
    if a.check_bounds:
        print(f"the lowest bound above the truth, {a.check_bounds} synthetic sets of {k} seeds per model "
              "(nominal at most 0.025; 95 % binomial interval of the share):")
        for m in models.values():
            sets = observe(m, a.starts, (a.check_bounds, k), rng)
            wrong = sum(min(bounds(v, a.starts, 2_000, rng)[0].values()) > m.mean for v in sets)
            ci = scipy.stats.binomtest(int(wrong), a.check_bounds).proportion_ci()
            print(f"  {m.label}: {wrong / a.check_bounds:.3f} ({ci.low:.3f}..{ci.high:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
