"""Any gymnax environment through the project's contract: ``--set env=gymnax:CartPole-v1``.

gymnax (Lange 2022) environments are pure functions of a key, a state and
their ``EnvParams``: ``reset_env(key, params) -> (obs, state)`` and
``step_env(key, state, action, params) -> (obs, state, reward, done, info)``.
The adapter (:func:`adapter`, one per registered name) uses those, not the
auto-resetting ``step``: the loop restarts a finished task itself and must see
its true last observation.  A step's ``done`` is split: **truncated** where the
episode reached ``max_steps_in_episode`` (the learners bootstrap through it),
**terminated** otherwise; the reward is the environment's own (reward function
``env``).  Observations are flattened to float32 vectors; a ``Discrete`` action
space is the discrete learners' (DQN/DDQN), a ``Box`` the continuous ones'
(DDPG, TD3, SAC), scaled onto its bounds.  The environments have no goal, so
they report returns only (no HER, no solved tests).

Per-agent parameters: the scalar fields of the classic-control environments'
``EnvParams`` are config fields ``gymnax_<field>`` (e.g. ``--set gymnax_length=0.6``
or a grid axis over the pole length), NaN meaning the environment's own value;
other environments run with their own parameters.  Derived fields are not
recomputed (CartPole's ``total_mass`` with ``masscart``): set them together.
gymnax is an optional dependency (``pip install ".[gymnax]"``); run with gymnax 0.0.9.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import jax
import jax.numpy as jnp
import numpy as np

from sles_jax.declare import EnvStep, Field, own_reward

PREFIX = "gymnax:"
CLASSIC = {  # gymnax.environments.classic_control module -> the float fields of its EnvParams (0.0.9 and 1.x)
    "cartpole": ("force_mag", "gravity", "length", "masscart", "masspole", "polemass_length", "tau",
                 "theta_threshold_radians", "total_mass", "x_threshold"),
    "pendulum": ("dt", "g", "l", "m", "max_speed", "max_torque"),
    "acrobot": ("dt", "link_com_pos_1", "link_com_pos_2", "link_length_1", "link_length_2", "link_mass_1",
                "link_mass_2", "link_moi", "max_vel_1", "max_vel_2", "torque_noise_max"),
    "mountain_car": ("force", "goal_position", "goal_velocity", "gravity", "max_position", "max_speed",
                     "min_position"),
    "continuous_mountain_car": ("goal_position", "goal_velocity", "gravity", "max_action", "max_position",
                                "max_speed", "min_action", "min_position", "power"),
}


def _classic_fields() -> tuple:
    """``gymnax_<field>`` for every float field of the classic-control environments' EnvParams.  Written out,
    not read from gymnax: importing gymnax 1.x starts JAX's backend, and the fields exist with or without it
    (``tests/test_contract.py`` checks the table against the installed gymnax)."""
    names = {}
    for module, fields in CLASSIC.items():
        for name in fields:
            names.setdefault(name, []).append(module)
    return tuple(Field(f"gymnax_{n}", math.nan, f"gymnax EnvParams {n} of {', '.join(envs)} (NaN: its own)")
                 for n, envs in sorted(names.items()))


FIELDS = _classic_fields()
REWARDS = {"env": own_reward}
OBS_DTYPE = jnp.float32
HAS_TERMINAL = True


class Adapted:
    """A gymnax environment as an environment module of the project (``sles_jax.declare.EnvironmentModule``)."""

    FIELDS = ()  # the gymnax_<field> fields are the adapter module's (FIELDS above)
    REWARDS = REWARDS
    OBS_DTYPE = OBS_DTYPE
    HAS_TERMINAL = HAS_TERMINAL

    def __init__(self, name: str, env, defaults):
        self.name, self.env, self.defaults = name, env, defaults  # the gymnax Environment and its EnvParams
        self.ACTION = "discrete" if hasattr(env.action_space(defaults), "n") else "continuous"
        self.__name__ = f"{__name__}:{name}"

    def default_config(self) -> dict:
        return {"steps_per_episode": int(self.defaults.max_steps_in_episode), "reward": "env"}

    def params_from(self, static, hp):
        """The EnvParams with every ``gymnax_<field>`` the agent sets (not NaN) in place of the default."""
        changes = {}
        for f in dataclasses.fields(self.defaults):
            value = getattr(hp, f"gymnax_{f.name}", None)
            if value is not None and isinstance(getattr(self.defaults, f.name), float):
                changes[f.name] = jnp.where(jnp.isnan(value), getattr(self.defaults, f.name), value)
        return self.defaults.replace(**changes)

    def obs_size(self, static) -> int:
        return int(np.prod(self.env.observation_space(self.defaults).shape))

    def num_actions(self, static) -> int:
        return int(self.env.action_space(self.defaults).n)

    def action_mask(self, params):
        return jnp.ones((self.env.action_space(self.defaults).n,), jnp.bool_)

    def action_size(self, static) -> int:
        return int(np.prod(self.env.action_space(self.defaults).shape))

    def action_bounds(self, params):
        space = self.env.action_space(params)
        return jnp.asarray(space.low, jnp.float32), jnp.asarray(space.high, jnp.float32)

    def reset(self, params, key):
        obs, state = self.env.reset_env(key, params)
        return state, jnp.reshape(obs, (-1,)).astype(OBS_DTYPE)

    def step(self, params, state, action, key):
        if self.ACTION == "continuous":
            action = jnp.reshape(action, self.env.action_space(self.defaults).shape)
        obs, state, reward, done, _ = self.env.step_env(key, state, action, params)
        truncated = state.time >= params.max_steps_in_episode
        return EnvStep(state, jnp.reshape(obs, (-1,)).astype(OBS_DTYPE), done & ~truncated, done & truncated,
                       jnp.reshape(reward, ()).astype(jnp.float32))


@functools.cache
def adapter(name: str) -> Adapted:
    """The environment registered in gymnax as ``name`` (``gymnax:`` dropped), adapted."""
    import gymnax

    env, defaults = gymnax.make(name)
    return Adapted(name, env, defaults)


def names() -> tuple:
    """The gymnax environments one can name (``gymnax:NAME``); none without gymnax."""
    try:
        import gymnax
    except ImportError:
        return ()
    return tuple(gymnax.registered_envs)
