"""The OU study's two other readings of eq. 3.2 (thesis 3.4.1), against NumPy recursions on the same draws."""
import jax
import numpy as np
import pytest

from sles_jax.engine.config import Config, stack_hparams
from sles_jax.thesis import ou_study

STEPS, THETA, SIGMA = 300, 0.5, 1.0


def draws(seed: int) -> np.ndarray:
    """The standard normals the study's step t uses (its key: fold_in(PRNGKey(seed), t))."""
    return np.array([float(jax.random.normal(jax.random.fold_in(jax.random.PRNGKey(seed), t))) for t in range(STEPS)])


@pytest.fixture(scope="module")
def hp():
    cfgs = [Config(algorithm="ddpg", exploration="oua", ou_theta=THETA, ou_sigma=SIGMA, explore_steps=STEPS, seed=s)
            for s in (3, 4)]
    return stack_hparams(cfgs)


def test_fed_back_reading_is_the_annealed_clipped_value_as_the_process_state(hp):
    out = np.asarray(ou_study.reading_series(hp, STEPS, "oua_feedback"))
    for row, seed in zip(out, (3, 4)):
        a, expected = 0.0, []
        for t, eps in enumerate(draws(seed)):
            a = float(np.clip((1 - t / STEPS) * (a + THETA * (0 - a) + SIGMA * eps), -1, 1))
            expected.append(a)
        np.testing.assert_allclose(row, expected, atol=1e-5)


def test_overrun_reading_lets_f_turn_negative_after_half_the_run(hp):
    out = np.asarray(ou_study.reading_series(hp, STEPS, "oua_overrun"))
    x, expected = 0.0, []
    for t, eps in enumerate(draws(3)):
        x = x + THETA * (0 - x) + SIGMA * eps
        expected.append(float(np.clip((1 - 2 * t / STEPS) * x, -1, 1)))
    np.testing.assert_allclose(out[0], expected, atol=1e-5)
    assert np.abs(out[:, -20:]).mean() > 5 * np.abs(out[:, STEPS // 2 - 10: STEPS // 2 + 10]).mean()
