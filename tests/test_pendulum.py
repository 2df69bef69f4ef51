"""The pendulum against Gymnasium's own Pendulum-v1 (dynamics and shaped reward) and by hand."""
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs_mjx import pendulum


def gym_rollout(th, thdot, torques, max_torque):
    env = gymnasium.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    env.max_torque = max_torque
    env.state = np.array([th, thdot])
    obs, rewards, states = [], [], []
    for u in torques:
        o, r, *_ = env.step(np.array([u]))
        obs.append(o)
        rewards.append(r)
        states.append(env.state.copy())
    return np.array(obs), np.array(rewards), np.array(states)


def jax_rollout(th, thdot, torques, max_torque, dtype):
    params = pendulum.Params(jnp.asarray(max_torque, dtype))

    def step(state, u):
        obs = pendulum.observe(state)
        action = jnp.reshape(u, (1,))
        state, next_obs, done = pendulum.step(params, state, action, None)
        r = pendulum.reward_shaped(params, obs, action, next_obs, None)
        return state, (next_obs, r, jnp.stack([state.theta, state.theta_dot]))

    start = pendulum.State(jnp.asarray(th, dtype), jnp.asarray(thdot, dtype))
    return jax.lax.scan(step, start, jnp.asarray(torques, dtype))[1]


@pytest.mark.parametrize("max_torque", [1.0, 2.0])
def test_each_of_1000_random_steps_equals_gymnasium_float64(max_torque):
    """Along Gymnasium's own trajectory: from each of its states, our step lands on its next state."""
    rng = np.random.default_rng(7)
    th, thdot = rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1)
    torques = rng.uniform(-3, 3, 1000)  # beyond the limit too: both clip
    g_obs, g_rew, g_state = gym_rollout(th, thdot, torques, max_torque)
    before = np.vstack([[th, thdot], g_state[:-1]])
    with jax.enable_x64(True):
        params = pendulum.Params(jnp.float64(max_torque))
        one = jax.vmap(lambda s, u: pendulum.dynamics(pendulum.State(s[0], s[1]), u, params.max_torque))
        after = one(jnp.asarray(before), jnp.asarray(torques))
        obs = jax.vmap(lambda s: pendulum.observe(pendulum.State(s[0], s[1])))(jnp.asarray(before))
        act = jnp.asarray(torques)[:, None]
        rew = jax.vmap(lambda o, a: pendulum.reward_shaped(params, o, a, o, None))(obs, act)
        np.testing.assert_allclose(np.stack([after.theta, after.theta_dot], 1), g_state, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(rew), g_rew, rtol=1e-6, atol=1e-6)  # obs are float32, as Gym's


@pytest.mark.parametrize("max_torque", [1.0, 2.0])
def test_free_rollout_of_an_episode_equals_gymnasium_float64(max_torque):
    """300 steps run on their own from the same start: equal to rounding (the swing is chaotic, so
    1-ulp differences from fused multiply-adds grow over longer horizons; the stepwise test covers 1000)."""
    rng = np.random.default_rng(11)
    th, thdot = rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1)
    torques = rng.uniform(-3, 3, 300)
    g_obs, g_rew, g_state = gym_rollout(th, thdot, torques, max_torque)
    with jax.enable_x64(True):
        obs, rew, state = jax_rollout(th, thdot, torques, max_torque, jnp.float64)
        np.testing.assert_allclose(np.asarray(state), g_state, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(obs), g_obs, rtol=1e-6, atol=1e-6)


def test_float32_tracks_gymnasium_over_200_steps():
    rng = np.random.default_rng(3)
    torques = rng.uniform(-2, 2, 200)
    g_obs, g_rew, _ = gym_rollout(0.5, -0.3, torques, 2.0)
    obs, rew, _ = jax_rollout(0.5, -0.3, torques, 2.0, jnp.float32)
    np.testing.assert_allclose(np.asarray(obs), g_obs, atol=2e-3)
    np.testing.assert_allclose(np.asarray(rew), g_rew, atol=1e-2)


def test_reset_draws_angle_and_velocity_uniformly():
    params = pendulum.default_params()
    keys = jax.random.split(jax.random.PRNGKey(0), 20000)
    states, obs = jax.vmap(pendulum.reset, in_axes=(None, 0))(params, keys)
    th, dot = np.asarray(states.theta), np.asarray(states.theta_dot)
    assert th.min() >= -np.pi and th.max() <= np.pi and np.abs(dot).max() <= 1
    assert abs(th.mean()) < 0.05 and th.var() == pytest.approx(np.pi**2 / 3, rel=0.03)
    assert dot.var() == pytest.approx(1 / 3, rel=0.03)
    np.testing.assert_allclose(np.asarray(obs)[:, 0], np.cos(th), atol=1e-6)


def test_rewards_by_hand():
    params = pendulum.default_params(max_torque=1.0)
    upright = jnp.array([1.0, 0.0, 0.0])
    tilted = jnp.array([np.cos(0.5), np.sin(0.5), 2.0], jnp.float32)
    # shaped, eq. 3.6 with tau^2: the torque is clipped to +-1 first
    r = pendulum.reward_shaped(params, tilted, jnp.array([3.0]), upright, None)
    assert float(r) == pytest.approx(-(0.25 + 0.1 * 4 + 0.001 * 1.0), rel=1e-5)
    # non-shaped, eq. 3.7: +1 within 1 degree of upright in the reached state
    in_1deg = jnp.array([np.cos(np.deg2rad(0.9)), np.sin(np.deg2rad(0.9)), 0.0], jnp.float32)
    out_1deg = jnp.array([np.cos(np.deg2rad(1.1)), -np.sin(np.deg2rad(1.1)), 0.0], jnp.float32)
    up = pendulum.goal(params, None)
    assert float(pendulum.reward_nonshaped(params, tilted, jnp.zeros(1), in_1deg, up)) == 1.0
    assert float(pendulum.reward_nonshaped(params, tilted, jnp.zeros(1), out_1deg, up)) == -1.0
    # a relabelled (HER) goal at 90 degrees: rewarded near 90 degrees, whatever the velocity
    side = jnp.array([0.0, 1.0, 5.0])
    near_side = jnp.array([np.cos(np.deg2rad(90.5)), np.sin(np.deg2rad(90.5)), -3.0], jnp.float32)
    assert float(pendulum.reward_nonshaped(params, tilted, jnp.zeros(1), near_side, side)) == 1.0
    assert float(pendulum.reward_nonshaped(params, tilted, jnp.zeros(1), in_1deg, side)) == -1.0
