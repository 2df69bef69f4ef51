"""Bit-flip semantics (thesis 3.4.2) against hand-computed values and a NumPy re-implementation."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs_mjx import bitflip

M32 = 0xFFFFFFFF


def np_mix32(x: int) -> int:
    x ^= x >> 16
    x = (x * 0x7FEB352D) & M32
    x ^= x >> 15
    x = (x * 0x846CA68B) & M32
    return x ^ (x >> 16)


def np_target(n: int, seed: int, n_max: int) -> np.ndarray:
    row = np_mix32(np_mix32(seed) ^ n)
    bits = np.array([np_mix32(row ^ i) >> 31 if i < n else 0 for i in range(n_max)], np.uint8)
    if not bits.any():
        bits[0] = 1
    return bits


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_target_table_matches_documented_generator(seed):
    for n in range(1, 33):
        got = np.asarray(bitflip.target_bits(n, seed, 40))
        np.testing.assert_array_equal(got, np_target(n, seed, 40))
        assert got[:n].any() and not got[n:].any()


def test_targets_differ_between_table_seeds():
    a = np.asarray(bitflip.target_bits(20, 0, 20))
    b = np.asarray(bitflip.target_bits(20, 1, 20))
    assert (a != b).any()


def test_reset_is_zero_and_step_flips_one_bit():
    params = bitflip.default_params(n=5, n_max=8)
    state, obs = bitflip.reset(params, jax.random.PRNGKey(0))
    assert obs.dtype == jnp.uint8 and obs.shape == (8,) and not obs.any()
    state, obs, done = bitflip.step(params, state, jnp.int32(2), None)
    np.testing.assert_array_equal(obs, [0, 0, 1, 0, 0, 0, 0, 0])
    state, obs, done = bitflip.step(params, state, jnp.int32(2), None)
    assert not obs.any() and not done
    # an index beyond n is a no-op, and the learner never gets to pick it
    _, obs, _ = bitflip.step(params, state, jnp.int32(6), None)
    assert not obs.any()
    np.testing.assert_array_equal(bitflip.action_mask(params), [1, 1, 1, 1, 1, 0, 0, 0])


def test_rewards_by_hand():
    # n = 4, target 1010 (padded to 6)
    params = bitflip.Params(n=jnp.int32(4), target=jnp.array([1, 0, 1, 0, 0, 0], jnp.uint8), random_goal=jnp.bool_(False))
    goal = params.target
    at_goal = goal
    two_equal = jnp.array([1, 1, 0, 0, 0, 0], jnp.uint8)  # bits 0 and 3 equal
    shaped = lambda s: float(bitflip.reward_shaped(params, None, None, s, goal))
    nonshaped = lambda s: float(bitflip.reward_nonshaped(params, None, None, s, goal))
    assert shaped(at_goal) == 1.0 and nonshaped(at_goal) == 1.0
    assert shaped(two_equal) == pytest.approx(2 / 3) and nonshaped(two_equal) == -1.0
    assert shaped(jnp.zeros(6, jnp.uint8)) == pytest.approx(2 / 3)
    assert bool(bitflip.success(params, at_goal, goal)) and not bool(bitflip.success(params, two_equal, goal))


def test_shaped_reward_n1_is_finite():
    params = bitflip.default_params(n=1, n_max=3)
    r = bitflip.reward_shaped(params, None, None, jnp.zeros(3, jnp.uint8), params.target)
    assert float(r) == 0.0


def test_different_n_side_by_side_under_vmap():
    ns = jnp.array([1, 3, 7, 8])
    params = jax.vmap(lambda n: bitflip.default_params(n, 0, 8))(ns)
    state, obs = jax.vmap(bitflip.reset, in_axes=(0, None))(params, jax.random.PRNGKey(0))
    # flip every bit 0..7 once: only the first n may change
    for a in range(8):
        state, obs, _ = jax.vmap(bitflip.step, in_axes=(0, 0, None, None))(params, state, jnp.int32(a), None)
    np.testing.assert_array_equal(np.asarray(obs).sum(1), ns)
    for row, n in zip(np.asarray(params.target), [1, 3, 7, 8]):
        np.testing.assert_array_equal(row, np_target(n, 0, 8))


def test_solved_means_within_n_flips():
    params = bitflip.default_params(n=4, n_max=4)
    assert bool(bitflip.solved(params, jnp.int32(4))) and bool(bitflip.solved(params, jnp.int32(1)))
    assert not bool(bitflip.solved(params, jnp.int32(5))) and not bool(bitflip.solved(params, jnp.int32(-1)))
