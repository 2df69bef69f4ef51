"""Pendulum swing-up (thesis 3.4.3): the dynamics of Gymnasium's ``Pendulum-v1``.

Observation: ``float32[3]`` = ``(cos phi, sin phi, phi_dot)``, phi = 0 upright.
Action: ``float32[1]``, a torque in N*m, clipped to ``[-max_torque, max_torque]``
as Gymnasium does.  ``max_torque`` is data: the thesis uses 1.0 ("to make this
environment more difficult"), Gymnasium 2.0.  Mapping a learner's [-1, 1]
output (or one of 21 discrete torques) onto that range is the learner's side
(``algorithms/actions.py``).
Reset: phi ~ U(-pi, pi), phi_dot ~ U(-1, 1), as Gymnasium.
Dynamics (g = 10, m = l = 1, dt = 0.05, |phi_dot| <= 8), semi-implicit Euler:
``phi_dot' = clip(phi_dot + (3 g / (2 l) sin phi + 3 / (m l^2) u) dt, -8, 8)``,
``phi' = phi + phi_dot' dt``.  No terminal states; episodes are time limits.
The arithmetic follows its inputs' dtype, so in float64 it equals Gymnasium's
NumPy code to rounding (tested).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sles_jax.declare import Field, above_zero

G, M, L, DT, MAX_SPEED = 10.0, 1.0, 1.0, 0.05, 8.0
OBS_DTYPE = jnp.float32
HAS_TERMINAL = False  # episodes end by time limit only; the loop skips reset-on-terminal
ACTION = "continuous"


FIELDS = (Field("max_torque", 1.0, "pendulum torque limit, N*m (thesis 1.0, Gymnasium 2.0)", check=above_zero),)


class Params(NamedTuple):
    max_torque: jax.Array  # float32, N*m


class State(NamedTuple):
    theta: jax.Array  # unwrapped angle, 0 = upright
    theta_dot: jax.Array


def default_config() -> dict:
    """Config defaults for pendulum runs (thesis 3.4.3)."""
    return {"steps_per_episode": 300, "reward": "shaped", "max_torque": 1.0}


def default_params(max_torque=1.0) -> Params:
    return Params(max_torque=jnp.asarray(max_torque, jnp.float32))


def params_from(static, hp) -> Params:
    del static
    return default_params(hp.max_torque)


def obs_size(static) -> int:
    return 3


def action_size(static) -> int:
    return 1


def action_bounds(params: Params):
    """The torque range a learner's normalised action is scaled onto."""
    return -params.max_torque, params.max_torque


def observe(state: State) -> jax.Array:
    return jnp.stack([jnp.cos(state.theta), jnp.sin(state.theta), state.theta_dot]).astype(OBS_DTYPE)


def sample_observations(params: Params, count: int, rng) -> np.ndarray:
    """``count`` observations at a uniform angle and angular velocity in [-8, 8] rad/s (Gymnasium's bound)."""
    theta, dot = rng.uniform(-np.pi, np.pi, count), rng.uniform(-MAX_SPEED, MAX_SPEED, count)
    return np.stack([np.cos(theta), np.sin(theta), dot], 1).astype(np.float32)


def reset(params: Params, key: jax.Array) -> tuple[State, jax.Array]:
    k_theta, k_dot = jax.random.split(key)
    state = State(jax.random.uniform(k_theta, (), minval=-jnp.pi, maxval=jnp.pi),
                  jax.random.uniform(k_dot, (), minval=-1.0, maxval=1.0))
    return state, observe(state)


def dynamics(state: State, torque, max_torque) -> State:
    """One Gymnasium ``Pendulum-v1`` step, in the dtype of ``state``."""
    u = jnp.clip(torque, -max_torque, max_torque)
    theta_dot = state.theta_dot + (3 * G / (2 * L) * jnp.sin(state.theta) + 3.0 / (M * L**2) * u) * DT
    theta_dot = jnp.clip(theta_dot, -MAX_SPEED, MAX_SPEED)
    return State(state.theta + theta_dot * DT, theta_dot)


def step(params: Params, state: State, action: jax.Array, key: jax.Array):
    del key
    state = dynamics(state, action[0], params.max_torque)
    return state, observe(state), jnp.bool_(False)


def angle(obs: jax.Array) -> jax.Array:
    """phi normalised to (-pi, pi] from the sensed (cos phi, sin phi)."""
    return jnp.arctan2(obs[1], obs[0])


def goal_is_fixed(params: Params) -> bool:
    return True


def goal(params: Params, state: State) -> jax.Array:
    """Upright and at rest, as an observation (an achieved goal is the observation itself)."""
    del params, state
    return jnp.array([1.0, 0.0, 0.0], OBS_DTYPE)


def success(params: Params, achieved: jax.Array, goal: jax.Array) -> jax.Array:
    """Within 1 degree of the goal's angle (the rewarded region of eq. 3.7 for the upright goal).

    Only the angle counts, so a goal discovered while swinging through the top
    (HERGD, thesis 3.4.3) still means "upright", whatever its velocity.
    """
    del params
    diff = jnp.arctan2(jnp.sin(angle(achieved) - angle(goal)), jnp.cos(angle(achieved) - angle(goal)))
    return jnp.abs(diff) <= jnp.deg2rad(1.0)


def solved(params: Params, steps_to_success: jax.Array) -> jax.Array:
    del params
    return steps_to_success > 0


def test_stats(params: Params, start: State, state: State, next_state: State, next_obs) -> dict:
    """Per test step: ``upright``, the reached state within 1 degree of upright (eq. 3.7's +1), so its
    episode mean is the share of steps upright whatever the reward trained on (eq. 3.7's return rescaled)."""
    del start, state, next_state
    return {"upright": success(params, next_obs, goal(params, None)).astype(jnp.float32)}


def reward_shaped(params: Params, obs, action, next_obs, goal) -> jax.Array:
    """Eq. 3.6 with tau^2 (SPEC decision): ``-(phi^2 + 0.1 phi_dot^2 + 0.001 u^2)``.

    Computed, as Gymnasium does, from the state the torque was applied in and
    the clipped torque, so returns equal Pendulum-v1's.
    """
    u = jnp.clip(action[0], -params.max_torque, params.max_torque)
    return -(angle(obs) ** 2 + 0.1 * obs[2] ** 2 + 0.001 * u**2)


def reward_nonshaped(params: Params, obs, action, next_obs, goal) -> jax.Array:
    """Eq. 3.7: +1 if the reached state is within 1 degree of the goal (upright), else -1."""
    return jnp.where(success(params, next_obs, goal), 1.0, -1.0)


REWARDS = {"shaped": reward_shaped, "nonshaped": reward_nonshaped}
