"""A corridor with a terminal goal: the smallest environment with terminal states.

The thesis's three environments never terminate (bit-flip and the pendulum
run a fixed number of steps, a docked rover should stay docked), so this one
exists to exercise the training loop's terminal branch (``y = r`` at a
terminal state; the episode window restarts the task there) and the
environment contract on an environment unlike the others.

Cells ``0 .. chain_length - 1``; the agent starts at cell 0.  Action 0 steps
left, 1 right (a wall at both ends).  Reaching the last cell is terminal and
a success.  With ``chain_time_limit`` T > 0 the corridor also has a time limit
of its own: its episode is truncated after T steps (an ``EnvStep`` with
``truncated``; the learners bootstrap through it, not through the goal).
Observation: ``uint8[chain_length]``, the one-hot of the cell.
Rewards (agent side, thesis 3.1): ``sparse`` +1 on reaching the end, else 0;
``step_cost`` -1 per step that does not reach it, 0 when it does.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sles_jax.declare import EnvStep, Field, nonneg

OBS_DTYPE = jnp.uint8
HAS_TERMINAL = True
ACTION = "discrete"
FIELDS = (Field("chain_length", 8, "chain: cells of the corridor (observation size)", static=True,
                check=lambda v: None if v >= 2 else "must be >= 2"),
          Field("chain_time_limit", 0, "chain: its own episodes are truncated after this many steps (0: never)",
                static=True, check=nonneg))


class Params(NamedTuple):
    length: int  # static: the observation's size
    time_limit: int = 0  # static: steps before the corridor truncates its episode (0: never)


class State(NamedTuple):
    cell: jax.Array  # int32
    t: jax.Array = None  # int32 steps of the corridor's own episode (with a time limit)


def default_config() -> dict:
    return {"steps_per_episode": 50, "reward": "sparse"}


def default_params(length: int = 8, time_limit: int = 0) -> Params:
    return Params(length, time_limit)


def params_from(static, hp) -> Params:
    del hp
    return default_params(static.chain_length, static.chain_time_limit)


def obs_size(static) -> int:
    return static.chain_length


def num_actions(static) -> int:
    return 2


def action_mask(params: Params) -> jax.Array:
    return jnp.ones((2,), jnp.bool_)


def observe(params: Params, cell) -> jax.Array:
    return (jnp.arange(params.length) == cell).astype(OBS_DTYPE)


def reset(params: Params, key) -> tuple[State, jax.Array]:
    del key
    return State(jnp.int32(0), jnp.int32(0) if params.time_limit else None), observe(params, 0)


def step(params: Params, state: State, action, key):
    del key
    cell = jnp.clip(state.cell + 2 * jnp.asarray(action, jnp.int32) - 1, 0, params.length - 1)
    terminated = cell == params.length - 1
    if not params.time_limit:
        return State(cell), observe(params, cell), terminated
    t = state.t + 1
    return EnvStep(State(cell, t), observe(params, cell), terminated, (t >= params.time_limit) & ~terminated)


def goal_is_fixed(params: Params) -> bool:
    return True


def goal(params: Params, state: State) -> jax.Array:
    """The last cell, as an observation."""
    del state
    return observe(params, params.length - 1)


def success(params: Params, achieved, goal) -> jax.Array:
    del params
    return jnp.all(achieved == goal)


def solved(params: Params, steps_to_success) -> jax.Array:
    del params
    return steps_to_success > 0


def reward_sparse(params: Params, obs, action, next_obs, goal) -> jax.Array:
    return jnp.where(success(params, next_obs, goal), 1.0, 0.0).astype(jnp.float32)


def reward_step_cost(params: Params, obs, action, next_obs, goal) -> jax.Array:
    return jnp.where(success(params, next_obs, goal), 0.0, -1.0).astype(jnp.float32)


REWARDS = {"sparse": reward_sparse, "step_cost": reward_step_cost}
