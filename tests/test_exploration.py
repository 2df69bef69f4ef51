"""epsilon-greedy (eq. 2.20) with linear annealing 1.0 -> 0.1 over episodes x steps (thesis 3.3)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms import exploration
from sles_jax.config import Config, hparams


def hp(**kw):
    return hparams(Config(**{"explore_steps": 1000, **kw}))


@pytest.mark.parametrize("t, eps", [(0, 1.0), (250, 0.775), (500, 0.55), (1000, 0.1), (5000, 0.1)])
def test_linear_schedule(t, eps):
    assert float(exploration.epsilon(hp(), t)) == pytest.approx(eps, abs=1e-6)


def test_auto_horizon_is_episodes_times_steps():
    from sles_jax.config import resolve_group

    _, [cfg] = resolve_group([Config(episodes=7, steps_per_episode=30)])
    assert cfg.explore_steps == 210


def act_many(eps, mask, greedy=2, count=20000):
    p = hp(eps_start=eps, eps_end=eps)
    keys = jax.random.split(jax.random.PRNGKey(0), count)
    act = jax.vmap(lambda k: exploration.EPSILON_GREEDY.act((), k, jnp.int32(greedy), mask, p, 0)[0])
    return np.asarray(act(keys))


def test_full_exploration_is_uniform_over_valid_actions_only():
    mask = jnp.arange(8) < 5
    a = act_many(1.0, mask)
    assert a.max() <= 4
    counts = np.bincount(a, minlength=5)
    chi2 = ((counts - 4000) ** 2 / 4000).sum()
    assert chi2 < 18.5  # 4 degrees of freedom, p = 0.001


def test_no_exploration_is_greedy():
    np.testing.assert_array_equal(act_many(0.0, jnp.ones(6, bool)), 2)


def test_random_fraction_matches_epsilon():
    # a random action equals the greedy one with probability 1/5, so P(not greedy) = 0.3 * 4/5
    a = act_many(0.3, jnp.arange(8) < 5)
    assert np.mean(a != 2) == pytest.approx(0.24, abs=0.015)
