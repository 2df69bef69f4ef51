"""The maps between learner and environment actions (thesis 3.4.2, 3.4.3)."""
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms import actions
from envs_mjx import bitflip, pendulum
from sles_jax.engine.config import Config, resolve_group


def static_of(**kw):
    static, _ = resolve_group([Config(**kw)])
    return static


def test_dqn_on_pendulum_uses_21_torques_from_minus_one_to_one():
    a = actions.make(pendulum, static_of(env="pendulum", algorithm="dqn"), discrete_learner=True)
    assert a.discrete and a.size == 21
    params = pendulum.default_params(max_torque=1.0)
    torques = np.array([float(a.to_env(jnp.int32(k), params)[0]) for k in range(21)])
    np.testing.assert_allclose(torques, np.round(np.arange(-1.0, 1.01, 0.1), 1), atol=1e-6)
    two = pendulum.default_params(max_torque=2.0)
    assert float(a.to_env(jnp.int32(15), two)[0]) == pytest.approx(1.0)


def test_ddpg_on_pendulum_scales_tanh_output_to_torque():
    a = actions.make(pendulum, static_of(env="pendulum", algorithm="ddpg"), discrete_learner=False)
    params = pendulum.default_params(max_torque=2.0)
    for x, torque in [(-1.0, -2.0), (0.0, 0.0), (0.25, 0.5), (1.0, 2.0)]:
        assert float(a.to_env(jnp.array([x]), params)[0]) == pytest.approx(torque)


def test_ddpg_on_bitflip_splits_minus_one_one_into_n_sections():
    a = actions.make(bitflip, static_of(env="bitflip", algorithm="ddpg", n=4, n_max=8), discrete_learner=False)
    params = bitflip.default_params(n=4, n_max=8)
    cases = [(-1.0, 0), (-0.51, 0), (-0.5, 1), (-0.01, 1), (0.0, 2), (0.49, 2), (0.5, 3), (0.99, 3), (1.0, 3)]
    for x, index in cases:
        assert int(a.to_env(jnp.array([x]), params)) == index, x


def test_dqn_on_bitflip_is_the_index_with_invalid_bits_masked():
    a = actions.make(bitflip, static_of(env="bitflip", algorithm="dqn", n=3, n_max=5), discrete_learner=True)
    params = bitflip.default_params(n=3, n_max=5)
    assert a.size == 5 and int(a.to_env(jnp.int32(2), params)) == 2
    np.testing.assert_array_equal(a.mask(params), [1, 1, 1, 0, 0])
