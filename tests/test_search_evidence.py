"""benchmarks/search_evidence.py decides a search method against random search on the report's tested interval."""
import numpy as np
from scipy import stats as scipy_stats

from benchmarks.search_evidence import paired_difference


def test_the_paired_difference_is_students_t_over_the_per_seed_differences():
    pbt, random = [0.180, 0.392, 0.532, 0.142, 0.392], [0.088, 0.392, 0.306, 0.108, 0.284]  # RESULTS.md, HER
    d = np.subtract(pbt, random)
    half = scipy_stats.t.ppf(0.975, 4) * d.std(ddof=1) / np.sqrt(5)  # by hand: 0.105
    iv = paired_difference(pbt, random, seed=0)
    assert iv.paired and abs(iv.value - d.mean()) < 1e-12
    assert abs((iv.high - iv.low) / 2 - half) < 0.05 * half  # the bootstrap's se, within its noise
    assert iv.low < 0 < iv.high  # undecided, where the 5-seed percentile bootstrap said "better"
    boot = np.random.default_rng(0).integers(0, 5, (10_000, 5))
    assert np.percentile(d[boot].mean(axis=1), 2.5) > 0
