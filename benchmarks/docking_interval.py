"""Is the MJX docking rate over seeds >= a mark, and does the interval that says so cover at this many seeds?

    python -m benchmarks.docking_interval 0.875 0.965 0.890 ... [--mark 0.85] [--starts 200] [--trials 20000]

Each value is one seed's docking rate from ``--starts`` held-out starts (``benchmarks/rover_docking.py``).
Prints their mean and 95 % Student t interval (mean +- t(0.975, k - 1) s / sqrt(k)), lower 97.5 % bounds
calibrated on the first two seed models below fitted to the values (a parametric bootstrap-t: Student's t is
too high on seeds skewed towards 1), and the verdict: above the mark when the lowest of the three lower bounds
is, below when the whole t interval is, else undecided.  Then the interval's
coverage at this k (and how often it lies wholly above the truth: a wrong "above"), on synthetic seeds with a known mean rate: each seed's rate drawn from a model of the
spread between seeds, its observed rate a binomial share of ``--starts`` starts, ``--trials`` sets of k
seeds each.  The models: a Beta with the observed mean and spread; the same spread with a long low tail (a
fifth of the seeds far below the rest, as two of nine seeds of the 1-update-per-step grid were); and a Beta
piled near 1 (mean 0.95, spread 0.03).
"""
from __future__ import annotations

import argparse

import numpy as np
import scipy.stats


def t_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: Student's t interval of the mean over the last axis."""
    k = values.shape[-1]
    mean, se = values.mean(-1), values.std(-1, ddof=1) / np.sqrt(k)
    half = scipy.stats.t.ppf(0.5 + level / 2, k - 1) * se
    return mean, mean - half, mean + half


def beta_rates(rng, mean: float, sd: float, shape) -> np.ndarray:
    """Per-seed rates from the Beta with this mean and standard deviation."""
    common = mean * (1 - mean) / sd**2 - 1
    return rng.beta(mean * common, (1 - mean) * common, shape)


def low_tail_rates(rng, mean: float, sd: float, shape) -> np.ndarray:
    """A fifth of the seeds ``2 sd`` below the rest, the mean and spread as given."""
    low = rng.random(shape) < 0.2
    gap = sd / np.sqrt(0.2 * 0.8)  # two points 0.2 / 0.8 apart by ``gap`` have standard deviation ``sd``
    return np.clip(np.where(low, mean - 0.8 * gap, mean + 0.2 * gap), 0.0, 1.0)


def coverage(rates, starts: int, k: int, trials: int, rng) -> tuple[float, float, float]:
    """``(true mean, share of trials whose t interval holds it, share whose interval lies wholly above it)``
    for seeds drawn by ``rates(shape)``: the last is how often "above the mark" would be said wrongly."""
    truth = rates((2_000_000,)).mean()
    observed = rng.binomial(starts, rates((trials, k))) / starts
    _, low, high = t_interval(observed)
    return truth, float(np.mean((low <= truth) & (truth <= high))), float(np.mean(low > truth))


def calibrated_low(values: np.ndarray, rates, starts: int, trials: int, rng) -> float:
    """A lower 97.5 % bound of the mean whose one-sided error is 2.5 % under the seed model ``rates`` (a
    parametric bootstrap-t): ``mean - q se``, ``q`` the 97.5 % quantile of ``(m - truth) / se`` over synthetic
    sets of as many seeds, in place of Student's t."""
    truth = rates((2_000_000,)).mean()
    observed = rng.binomial(starts, rates((trials, values.size))) / starts
    se = np.maximum(observed.std(-1, ddof=1), 1e-9) / np.sqrt(values.size)
    q = np.quantile((observed.mean(-1) - truth) / se, 0.975)
    return float(values.mean() - q * values.std(ddof=1) / np.sqrt(values.size))


def fitted_models(values: np.ndarray, rng) -> dict:
    """The two seed models fitted to ``values`` (their mean and spread): name -> ``rates(shape)``."""
    mean, sd = values.mean(), max(values.std(ddof=1), 1e-3)
    feasible = min(sd, 0.99 * np.sqrt(mean * (1 - mean)))  # a Beta's spread is below sqrt(m (1 - m))
    return {f"Beta, mean {mean:.3f}, sd {sd:.3f}": lambda s: beta_rates(rng, mean, feasible, s),
            f"low tail, mean {mean:.3f}, sd {sd:.3f}": lambda s: low_tail_rates(rng, mean, sd, s)}


def bounds(values: np.ndarray, starts: int, trials: int, rng) -> dict:
    """The verdict's lower bounds: the t interval's lower end and one calibrated on each fitted model."""
    return {"t": t_interval(values)[1], **{name.split(",")[0]: calibrated_low(values, rates, starts, trials, rng)
                                          for name, rates in fitted_models(values, rng).items()}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rates", nargs="+", type=float, help="each seed's docking rate")
    p.add_argument("--mark", type=float, default=0.85)
    p.add_argument("--starts", type=int, default=200)
    p.add_argument("--trials", type=int, default=20_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--check-bounds", type=int, default=0, metavar="SETS",
                   help="also check the verdict's bound on SETS synthetic sets per model (a double bootstrap)")
    a = p.parse_args()
    values = np.asarray(a.rates)
    if values.size < 2 or not ((0 <= values) & (values <= 1)).all():
        p.error(f"invalid rates {a.rates}: give two or more docking rates, each in [0, 1]")
    k, (mean, low, high) = values.size, t_interval(values)
    rng = np.random.default_rng(a.seed)
    lows = bounds(values, a.starts, a.trials, rng)
    verdict = "above" if min(lows.values()) > a.mark else "below" if high < a.mark else "undecided"
    print(f"{k} seeds: mean {mean:.3f}, 95 % t interval {low:.3f}..{high:.3f}, sd {values.std(ddof=1):.3f}; "
          "lower bounds: " + ", ".join(f"{n} {v:.3f}" for n, v in lows.items())
          + f": {verdict} the mark {a.mark} (above: the lowest bound is)")
    models = {**fitted_models(values, rng), "Beta, mean 0.950, sd 0.030": lambda s: beta_rates(rng, 0.95, 0.03, s)}
    print(f"coverage of the 95 % t interval at {k} seeds, {a.starts} starts each, {a.trials} trials:")
    for name, rates in models.items():
        truth, share, above = coverage(rates, a.starts, k, a.trials, rng)
        print(f"  {name}: true mean {truth:.3f}, covered {share:.3f}, wholly above it {above:.3f} (nominal 0.025)")
    if a.check_bounds:
        print(f"the lowest bound above the true mean, {a.check_bounds} synthetic sets of {k} seeds per model, each "
              "bound calibrated on its own set (nominal at most 0.025):")
        for name, rates in models.items():
            truth = rates((2_000_000,)).mean()
            sets = rng.binomial(a.starts, rates((a.check_bounds, k))) / a.starts
            wrong = np.mean([min(bounds(v, a.starts, 2_000, rng).values()) > truth for v in sets])
            print(f"  {name}: {wrong:.3f}")


if __name__ == "__main__":
    main()
