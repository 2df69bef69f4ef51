"""benchmarks/docking_interval.py: the interval, the seed models, the calibrated bound and the verdict, against
SciPy, hand-computed values and known distributions."""
import numpy as np
import pytest
import scipy.stats

from benchmarks import docking_interval as di

RATES = np.array([0.875, 0.965, 0.890, 0.940, 0.910, 0.965, 0.910, 0.915, 0.895])  # rover_mjx, fresh seeds 12-20


def test_t_interval_is_scipys():
    mean, low, high = di.t_interval(RATES)
    ci = scipy.stats.ttest_1samp(RATES, 0.0).confidence_interval(0.95)
    assert mean == pytest.approx(RATES.mean()) and (low, high) == pytest.approx((ci.low, ci.high))


@pytest.mark.parametrize("make", [di.beta_model, di.low_tail_model])
def test_seed_models_have_the_mean_and_spread_asked_for(make):
    model = make(np.random.default_rng(0), 0.9, 0.05)
    draws = model.draw((400_000,))
    assert model.mean == pytest.approx(0.9) and draws.mean() == pytest.approx(0.9, abs=1e-3)
    assert draws.std() == pytest.approx(0.05, rel=0.01) and ((0 <= draws) & (draws <= 1)).all()


def test_fitted_models_observe_the_spread_of_the_rates():
    """Between-seed spread plus each seed's binomial share of the starts gives back the rates' own spread."""
    rng = np.random.default_rng(1)
    for model in di.fitted_models(RATES, 200, rng).values():
        observed = di.observe(model, 200, (400_000,), rng)
        assert observed.mean() == pytest.approx(RATES.mean(), abs=1e-3)
        assert observed.std() == pytest.approx(RATES.std(ddof=1), rel=0.03)


def test_bootstrap_t_is_students_on_normal_seeds_and_wider_on_a_low_tail():
    """Normal seeds (and many starts): the bootstrap-t quantile is Student's t's.  Seeds with a low tail: the
    mean of a set without a bad seed overshoots, so the lower bound must sit further below than Student's."""
    rng = np.random.default_rng(2)
    normal = di.Model("normal", 0.5, lambda shape: np.clip(rng.normal(0.5, 0.05, shape), 0, 1))
    t_half = RATES.mean() - di.t_interval(RATES)[1]
    assert di.bootstrap_t_half(RATES, normal, 10**7, 200_000, rng) == pytest.approx(t_half, rel=0.02)
    tail = di.low_tail_model(rng, RATES.mean(), RATES.std(ddof=1))
    assert di.bootstrap_t_half(RATES, tail, 200, 50_000, rng) > 1.2 * t_half


def test_bounds_add_the_shared_starts_error_and_the_verdict_reads_them():
    rng = np.random.default_rng(3)
    lows, high = di.bounds(np.full(4, 0.9), 200, 2_000, rng)  # no spread between seeds: the starts' error alone
    p = (0.9 * 200 + 0.5) / 201
    half = 1.959964 * np.sqrt(p * (1 - p) / 200)
    assert all(v == pytest.approx(0.9 - half, abs=1e-5) for v in lows.values()) and high == pytest.approx(0.9 + half)
    lows, high = di.bounds(RATES, 200, 20_000, rng)
    assert max(lows.values()) < di.t_interval(RATES)[1] and high > di.t_interval(RATES)[2]
    assert di.verdict(lows, high, 0.85) == "above"
    assert di.verdict(lows, high, 0.95) == "undecided"
    assert di.verdict(lows, high, 0.99) == "below"
    assert di.verdict({"t": 0.86, "Beta": 0.84}, 0.95, 0.85) == "undecided"  # every lower bound must clear it


def test_the_t_interval_covers_normal_seeds_and_calls_skewed_ones_too_high_too_often():
    """At 9 seeds the t interval holds the mean of near-normal seeds 95 % of the time; on seeds with a low tail
    it says "wholly above" far more often than its nominal 2.5 % -- why the verdict takes more than its bound."""
    rng = np.random.default_rng(4)
    share, above = di.coverage(di.beta_model(rng, 0.5, 0.05), 10**6, 9, 20_000, rng)
    assert share == pytest.approx(0.95, abs=0.01) and above == pytest.approx(0.025, abs=0.006)
    share, above = di.coverage(di.low_tail_model(rng, 0.86, 0.06), 200, 9, 20_000, rng)
    assert share < 0.9 and above > 0.08


@pytest.mark.parametrize("argv, needle", [(["0.9"], "invalid rates [0.9]"),
                                          (["0.9", "1.2"], "invalid rates [0.9, 1.2]"),
                                          (["0.9", "0.8", "--starts", "0"], "invalid --starts 0")])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys):
    assert di.main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.startswith("error: ") and needle in err
