"""Uniform experience replay (EXPR): ring-buffer order, wrap-around and the sampling distribution."""
import jax
import jax.numpy as jnp
import numpy as np

from algorithms.replay import Transition
from algorithms.replay import uniform


def item(i):
    return Transition(obs=jnp.full((3,), i, jnp.uint8), action=jnp.uint8(i % 7), reward=jnp.float32(i),
                      next_obs=jnp.full((3,), i + 1, jnp.uint8), terminal=jnp.bool_(i % 2))


def fill(capacity, count):
    state = uniform.init(item(0), capacity)
    for i in range(count):
        state = uniform.add(state, item(i))
    return state


def test_init_keeps_dtypes_and_shapes():
    state = uniform.init(item(0), 10)
    assert state.data.obs.shape == (10, 3) and state.data.obs.dtype == jnp.uint8
    assert state.data.action.dtype == jnp.uint8 and state.data.terminal.dtype == jnp.bool_
    assert int(state.size) == 0 and int(state.pos) == 0


def test_fills_in_order_then_overwrites_oldest():
    state = fill(5, 3)
    assert int(state.size) == 3 and int(state.pos) == 3
    np.testing.assert_array_equal(state.data.reward[:3], [0, 1, 2])
    state = fill(5, 8)  # 0..7 into 5 slots: 5, 6, 7 overwrote 0, 1, 2
    assert int(state.size) == 5 and int(state.pos) == 3
    np.testing.assert_array_equal(state.data.reward, [5, 6, 7, 3, 4])
    np.testing.assert_array_equal(state.data.next_obs[:, 0], [6, 7, 8, 4, 5])


def test_samples_only_filled_slots_uniformly():
    state = fill(50, 10)  # 10 of 50 slots filled
    batch, idx, w = jax.jit(uniform.sample, static_argnums=2)(state, jax.random.PRNGKey(0), 20000)
    idx = np.asarray(idx)
    assert idx.min() >= 0 and idx.max() <= 9
    np.testing.assert_array_equal(np.asarray(batch.reward), idx.astype(np.float32))
    counts = np.bincount(idx, minlength=10)
    expected = 20000 / 10
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 27.9  # chi-square, 9 degrees of freedom, p = 0.001
    np.testing.assert_array_equal(w, 1.0)


def test_sampling_after_wraparound_covers_whole_buffer():
    state = fill(8, 20)
    _, idx, _ = uniform.sample(state, jax.random.PRNGKey(1), 4000)
    assert set(np.asarray(idx).tolist()) == set(range(8))


def test_vmapped_buffers_are_independent():
    states = jax.vmap(lambda _: uniform.init(item(0), 4))(jnp.arange(3))
    add = jax.vmap(uniform.add)
    states = add(states, jax.vmap(item)(jnp.array([10, 20, 30])))
    np.testing.assert_array_equal(states.data.reward[:, 0], [10, 20, 30])
    np.testing.assert_array_equal(states.size, [1, 1, 1])


def test_first_draws_do_not_depend_on_batch():
    state = fill(64, 40)
    key = jax.random.PRNGKey(3)
    _, big, _ = uniform.sample(state, key, 128)
    _, small, _ = uniform.sample(state, key, 16)
    np.testing.assert_array_equal(big[:16], small)
