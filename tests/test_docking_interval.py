"""benchmarks/docking_interval.py: the interval, the seed models and the calibrated bound, against references."""
import numpy as np
import pytest
import scipy.stats

from benchmarks import docking_interval as di

RATES = np.array([0.875, 0.965, 0.890, 0.755, 0.890, 0.885, 0.900, 0.945, 0.760])


def test_t_interval_is_scipys():
    mean, low, high = di.t_interval(RATES)
    ci = scipy.stats.ttest_1samp(RATES, 0.0).confidence_interval(0.95)
    assert mean == pytest.approx(RATES.mean()) and (low, high) == pytest.approx((ci.low, ci.high))


@pytest.mark.parametrize("model", [di.beta_rates, di.low_tail_rates])
def test_seed_models_have_the_mean_and_spread_asked_for(model):
    draws = model(np.random.default_rng(0), 0.9, 0.05, (400_000,))
    assert draws.mean() == pytest.approx(0.9, abs=1e-3) and draws.std() == pytest.approx(0.05, rel=0.01)
    assert ((0 <= draws) & (draws <= 1)).all()


def test_calibrated_bound_is_students_on_normal_seeds():
    """Where the seeds are normal (and the starts many), the bootstrap-t quantile is Student's t's."""
    rng = np.random.default_rng(1)
    normal = lambda shape: np.clip(rng.normal(0.5, 0.05, shape), 0, 1)  # noqa: E731
    low = di.calibrated_low(RATES, normal, 10**7, 200_000, rng)
    assert low == pytest.approx(di.t_interval(RATES)[1], abs=2e-3)


def test_the_t_interval_covers_normal_seeds_and_calls_skewed_ones_too_high_too_often():
    """At 9 seeds the t interval holds the mean of near-normal seeds 95 % of the time; on seeds with a low tail
    it says "wholly above" far more often than its nominal 2.5 % -- why the verdict takes the lowest bound."""
    rng = np.random.default_rng(2)
    _, share, above = di.coverage(lambda s: di.beta_rates(rng, 0.5, 0.05, s), 10**6, 9, 20_000, rng)
    assert share == pytest.approx(0.95, abs=0.01) and above == pytest.approx(0.025, abs=0.006)
    _, share, above = di.coverage(lambda s: di.low_tail_rates(rng, 0.86, 0.06, s), 200, 9, 20_000, rng)
    assert share < 0.9 and above > 0.08
