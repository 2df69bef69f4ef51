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

Domain randomisation (issue 25, the thesis's "the simulation model should be improved to be
even closer to the real agent"): with ``rover_randomize`` r > 0 every training reset draws the
rover's own physics from :data:`RANGES` scaled by r -- the kinematic slip, each wheel's gain
(motor strength), and the noise of its range finders, IR receiver and velocity sensing -- and
keeps them in its state for the episode (with E actors each draws its own).  The greedy tests
run the nominal model unless ``rover_eval_randomized``.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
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
    Field("rover_randomize", 0.0, "rover: each training reset draws its physics and sensor noise from RANGES "
          "scaled by this (0: the nominal model)", static=True, check=unit),
    Field("rover_eval_randomized", False, "rover: the greedy tests draw randomised physics too", static=True),
)
# Domain randomisation at rover_randomize = 1: slip (kinematic) nominal +- 0.15; each wheel's gain 1 +- 0.2;
# sensor noise (std, per step) up to 0.05 m on a range finder, 0.05 on the IR value, 0.05 m/s on a velocity.
RANGES = {"slip": 0.15, "wheel_gain": 0.2, "range_noise": 0.05, "ir_noise": 0.05, "velocity_noise": 0.05}


@struct.dataclass
class Params:
    slip: jax.Array  # kinematic real agent's slip factor
    curriculum: jax.Array  # probability that a reset starts from the curriculum (0: the thesis's resets)
    agent: str = struct.field(pytree_node=False, default="simple")
    backend: str = struct.field(pytree_node=False, default="kinematic")
    substeps: int = struct.field(pytree_node=False, default=5)
    randomize: float = struct.field(pytree_node=False, default=0.0)  # share of RANGES a reset draws from
    randomized: bool = struct.field(pytree_node=False, default=False)  # the state carries drawn physics


class Dynamics(NamedTuple):
    """A rover's own physics, drawn at a randomised reset (:data:`RANGES`)."""

    slip: jax.Array
    gains: jax.Array  # float32[2]: left and right wheel command scale
    noise: jax.Array  # float32[3]: std of range finder, IR and velocity readings


class State(NamedTuple):
    pose: jax.Array  # (x, y, yaw)
    velocity: jax.Array  # body-frame (vx, vy) of the last step
    physics: Any  # the MJX Data (mjx backend) or None
    dynamics: Any = None  # Dynamics where the graph randomises (``Params.randomized``), else None


def default_config() -> dict:
    """Config defaults for rover runs (thesis 4.4, table 4.1)."""
    return {"steps_per_episode": 500, "reward": "hybrid"}


def default_params(agent: str = "simple", backend: str = "kinematic", slip=0.8, substeps: int = 5,
                   curriculum=0.0) -> Params:
    return Params(jnp.asarray(slip, jnp.float32), jnp.asarray(curriculum, jnp.float32), agent, backend, substeps)


def params_from(static, hp) -> Params:
    """The task as the greedy tests run it: the nominal rover, unless ``rover_eval_randomized``."""
    randomized = static.rover_randomize > 0
    return default_params(static.rover_agent, static.rover_backend, hp.rover_slip, static.rover_substeps).replace(
        randomize=static.rover_randomize if static.rover_eval_randomized else 0.0, randomized=randomized)


def training_params(static, hp) -> Params:
    """The task as training episodes start it: from the curriculum with probability ``hp.rover_curriculum``, each
    reset drawing its physics with ``rover_randomize``."""
    return params_from(static, hp).replace(curriculum=hp.rover_curriculum, randomize=static.rover_randomize)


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


def _observe(params: Params, pose, velocity, dynamics=None, key=None):
    body = geo.BODIES[params.agent]
    if params.backend == "mjx":
        ranges = _mjx().ranges(params.agent, pose)
        obs = jnp.concatenate([ranges, sensors.observe(pose, velocity, body)[len(body.rangers):]])
    else:
        obs = sensors.observe(pose, velocity, body)
    if dynamics is None or key is None:
        return obs
    return sensors.noisy(obs, body, dynamics.noise, key)


def nominal_dynamics(params: Params) -> Dynamics:
    return Dynamics(params.slip, jnp.ones(2, jnp.float32), jnp.zeros(3, jnp.float32))


def draw_dynamics(params: Params, key) -> Dynamics:
    """A rover's physics for one episode: nominal, perturbed within ``params.randomize`` x :data:`RANGES`."""
    r, u = params.randomize, jax.random.uniform(key, (6,), minval=-1.0, maxval=1.0)
    slip = jnp.clip(params.slip + r * RANGES["slip"] * u[0], 0.0, 1.0)
    gains = 1.0 + r * RANGES["wheel_gain"] * u[1:3]
    noise = r * (u[3:] + 1.0) / 2 * jnp.asarray([RANGES["range_noise"], RANGES["ir_noise"],
                                                  RANGES["velocity_noise"]], jnp.float32)
    return Dynamics(slip.astype(jnp.float32), gains.astype(jnp.float32), noise.astype(jnp.float32))


def reset_to(params: Params, pose, dynamics=None) -> tuple[State, jax.Array]:
    """The rover at rest at ``pose`` (x, y, yaw), with ``dynamics`` where the graph randomises (else nominal)."""
    velocity = jnp.zeros(2, jnp.float32)
    physics = None
    if params.backend == "mjx":
        physics = _mjx().reset(params.agent, pose)
    if params.randomized and dynamics is None:
        dynamics = nominal_dynamics(params)
    return State(pose, velocity, physics, dynamics), _observe(params, pose, velocity)


CURRICULUM_COIN, CURRICULUM_POSE, DYNAMICS = 1, 2, 3  # fold_in(reset key, .): curriculum or not, where, physics


def reset(params: Params, key) -> tuple[State, jax.Array]:
    body = geo.BODIES[params.agent]
    near = jax.random.uniform(jax.random.fold_in(key, CURRICULUM_COIN)) < params.curriculum
    pose = jnp.where(near, sensors.curriculum_pose(jax.random.fold_in(key, CURRICULUM_POSE), body),
                     sensors.random_pose(key, body))
    dynamics = draw_dynamics(params, jax.random.fold_in(key, DYNAMICS)) if params.randomize > 0 else None
    return reset_to(params, pose, dynamics)


def step(params: Params, state: State, action, key):
    if state.dynamics is not None:  # randomised: this rover's slip and wheel gains
        action = action * state.dynamics.gains
    if params.backend == "mjx":
        physics, pose, velocity = _mjx().step(params.agent, state.physics, action, params.substeps)
    else:
        physics = None
        slip = params.slip if state.dynamics is None else state.dynamics.slip
        pose, velocity = kinematic.step(state.pose, action, params.agent, slip, params.substeps)
    obs = _observe(params, pose, velocity, state.dynamics, key)
    return State(pose, velocity, physics, state.dynamics), obs, jnp.bool_(False)


def sample_observations(params: Params, count: int, rng):
    """``count`` kinematic observations over the rover's range (the int8 export's calibration inputs): half at
    thesis start poses, half on the curriculum's way to the pads (where docking is decided), each moving at
    the body velocity of a uniform action in [-1, 1]^2 (the sensors' noise-free readings)."""
    body = geo.BODIES[params.agent]
    keys = jax.random.split(jax.random.PRNGKey(int(rng.integers(2**31))), count)
    near = jnp.arange(count) % 2 == 1
    poses = jax.vmap(lambda k, c: jnp.where(c, sensors.curriculum_pose(k, body), sensors.random_pose(k, body)))(
        keys, near)
    actions = jnp.asarray(rng.uniform(-1.0, 1.0, (count, 2)), jnp.float32)
    velocity = jax.vmap(lambda a: kinematic.body_velocity(params.agent, a, params.slip)[0])(actions)
    return np.asarray(jax.vmap(lambda p, v: sensors.observe(p, v, body))(poses, velocity), np.float32)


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


def test_stats(params: Params, start: State, state: State, next_state: State, next_obs) -> dict:
    """Per test step: ``turn``, the heading's change (rad, + to the left, wrapped to (-pi, pi]), and ``away``, the
    distance (m) from the episode's start position -- a rover spinning in place (thesis 4.4) turns one way
    and stays near its start; one that dithers left and right nets no turn."""
    del params, next_obs
    dyaw = next_state.pose[2] - state.pose[2]
    return {"turn": jnp.arctan2(jnp.sin(dyaw), jnp.cos(dyaw)),
            "away": jnp.linalg.norm(next_state.pose[:2] - start.pose[:2])}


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
