"""The rover charging task (thesis chapter 4): find the charging station and stay on its pads.

Two rover kinds (``rover_agent``, static: they sense and act differently) and
two backends (``rover_backend``, static): ``mjx`` steps the MJCF model
(``simple.xml``, ``real.xml``) in MuJoCo MJX; ``kinematic`` moves the same
footprint by a planar model (``kinematic.py``) for fast sweeps.  Both share
the sensor models of ``sensors.py`` and the geometry of ``geometry.py``.

Observation (``float32``, thesis 4.3): the range finders (real: front, right;
simple: front, right, back, left; metres, capped at 2), the front IR
receiver's value (eq. 4.1, in [0, 1]), the body-frame velocity (vx, vy), the
compass's horizontal field (x, y) and the charging flag -- 8 values for the
real agent, 10 for the simple one.
Action: ``float32[2]`` in [-1, 1]: real -- left and right wheel torque (+1
full forward); simple -- forward/backward force and turn.
Reset: a uniformly random position and heading on the floor, clear of the
walls and never inside the station.  500 steps per episode, no terminal
state (a charging rover should stay charging).  Training episodes may
instead start from a curriculum with probability ``rover_curriculum``
(``training_params``, ``sensors.curriculum_pose``: anywhere from docked to
a thesis start; issue 16: the real rover's pads are otherwise almost never
found); evaluation always starts from the thesis's distribution.
Reward (agent side, thesis 3.1): ``hybrid`` (eq. 4.2); issue 16 adds ``docking`` (the same
less an energy cost).  Expert (demonstrations, issue 16): the real rover's scripted docking
controller (``expert.py``, true pose).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from sles_jax.declare import Field, positive, unit
from envs_mjx.rover import geometry as geo
from envs_mjx.rover import expert
from envs_mjx.rover import kinematic, sensors

OBS_DTYPE = jnp.float32
HAS_TERMINAL = False  # episodes end by time limit only; the loop skips reset-on-terminal
ACTION = "continuous"
AGENTS = ("simple", "real")
BACKENDS = ("kinematic", "mjx")
FIELDS = (
    Field("rover_agent", "simple", "rover: simple (round, 4 range finders) | real (two offset wheels)", static=True,
          choices=lambda cfg: AGENTS),
    Field("rover_backend", "kinematic", "rover physics: kinematic (planar, fast) | mjx (MuJoCo MJX)", static=True,
          choices=lambda cfg: BACKENDS),
    Field("rover_substeps", 5, "rover physics steps per 0.1 s control step", static=True, check=positive),
    Field("rover_slip", 0.8, "kinematic real rover: share of the turn lost to wheel slip", check=unit),
    Field("rover_curriculum", 0.0, "rover: share of training episodes that start between docked and a thesis "
          "start (0 = the thesis's resets; tests always use those)", check=unit),
)


@struct.dataclass
class Params:
    slip: jax.Array  # kinematic real agent's slip factor
    curriculum: jax.Array  # probability that a reset starts from the curriculum (0: the thesis's resets)
    agent: str = struct.field(pytree_node=False, default="simple")
    backend: str = struct.field(pytree_node=False, default="kinematic")
    substeps: int = struct.field(pytree_node=False, default=5)


class State(NamedTuple):
    pose: jax.Array  # (x, y, yaw)
    velocity: jax.Array  # body-frame (vx, vy) of the last step
    physics: Any  # the MJX Data (mjx backend) or None


def default_config() -> dict:
    """Config defaults for rover runs (thesis 4.4, table 4.1)."""
    return {"steps_per_episode": 500, "reward": "hybrid"}


def default_params(agent: str = "simple", backend: str = "kinematic", slip=0.8, substeps: int = 5,
                   curriculum=0.0) -> Params:
    return Params(jnp.asarray(slip, jnp.float32), jnp.asarray(curriculum, jnp.float32), agent, backend, substeps)


def params_from(static, hp) -> Params:
    return default_params(static.rover_agent, static.rover_backend, hp.rover_slip, static.rover_substeps)


def training_params(static, hp) -> Params:
    """The task as training episodes start it: from the curriculum with probability ``hp.rover_curriculum``."""
    return params_from(static, hp).replace(curriculum=hp.rover_curriculum)


def obs_size(static) -> int:
    return geo.BODIES[static.rover_agent].obs_size


def action_size(static) -> int:
    return 2


def action_bounds(params: Params):
    return -1.0, 1.0


def _mjx():
    """The MJX backend, imported on first use (importing MuJoCo is slow; kinematic runs never need it)."""
    from envs_mjx.rover import mjx_backend

    return mjx_backend


def _observe(params: Params, pose, velocity):
    body = geo.BODIES[params.agent]
    if params.backend == "mjx":
        ranges = _mjx().ranges(params.agent, pose)
        return jnp.concatenate([ranges, sensors.observe(pose, velocity, body)[len(body.rangers):]])
    return sensors.observe(pose, velocity, body)


def reset_to(params: Params, pose) -> tuple[State, jax.Array]:
    """The rover at rest at ``pose`` (x, y, yaw)."""
    velocity = jnp.zeros(2, jnp.float32)
    physics = None
    if params.backend == "mjx":
        physics = _mjx().reset(params.agent, pose)
    return State(pose, velocity, physics), _observe(params, pose, velocity)


CURRICULUM_COIN, CURRICULUM_POSE = 1, 2  # fold_in(reset key, .): whether a reset starts from the curriculum, where


def reset(params: Params, key) -> tuple[State, jax.Array]:
    body = geo.BODIES[params.agent]
    near = jax.random.uniform(jax.random.fold_in(key, CURRICULUM_COIN)) < params.curriculum
    pose = jnp.where(near, sensors.curriculum_pose(jax.random.fold_in(key, CURRICULUM_POSE), body),
                     sensors.random_pose(key, body))
    return reset_to(params, pose)


def step(params: Params, state: State, action, key):
    del key
    if params.backend == "mjx":
        physics, pose, velocity = _mjx().step(params.agent, state.physics, action, params.substeps)
    else:
        physics = None
        pose, velocity = kinematic.step(state.pose, action, params.agent, params.slip, params.substeps)
    return State(pose, velocity, physics), _observe(params, pose, velocity), jnp.bool_(False)


def charging_of(obs) -> jax.Array:
    return obs[-1] > 0.5


def goal_is_fixed(params: Params) -> bool:
    return True


def goal(params: Params, state: State) -> jax.Array:
    """The state to reach, as an observation: charging (only its last entry is tested)."""
    del state
    return jnp.zeros(geo.BODIES[params.agent].obs_size, OBS_DTYPE).at[-1].set(1.0)


def success(params: Params, achieved, goal) -> jax.Array:
    del params, goal
    return charging_of(achieved)


def solved(params: Params, steps_to_success) -> jax.Array:
    del params
    return steps_to_success > 0


def reward_hybrid(params: Params, obs, action, next_obs, goal) -> jax.Array:
    """Eq. 4.2: +100 while charging, else 10 (-1 + IR value): -10 when the LED is not seen."""
    ir = next_obs[len(geo.BODIES[params.agent].rangers)]
    return jnp.where(charging_of(next_obs), 100.0, 10.0 * (-1.0 + ir)).astype(jnp.float32)


ACTION_COST = 0.5  # reward per unit of squared wheel command: both wheels at full speed cost 1 per step


def reward_docking(params: Params, obs, action, next_obs, goal) -> jax.Array:
    """Eq. 4.2 less an energy cost ``ACTION_COST * |a|^2`` (issue 16): a rover that lives to charge its battery
    pays for driving.  The cost makes the critic concave in the action, so the actor need not saturate its
    wheels (the thesis's real agent drove bang-bang), and a charging rover does best standing still."""
    cost = ACTION_COST * jnp.sum(jnp.square(action))
    return (reward_hybrid(params, obs, action, next_obs, goal) - cost).astype(jnp.float32)


REWARDS = {"hybrid": reward_hybrid, "docking": reward_docking}


def has_expert(cfg) -> bool:
    """The scripted controller drives the real rover's wheels; the simple rover has none."""
    return cfg.rover_agent == "real"


def expert_action(params: Params, state: State, obs, memory, key):
    """The scripted docking controller (``expert.py``) from the true pose: ``(wheel commands, memory)``."""
    del key
    return expert.action(state.pose, obs, memory)
