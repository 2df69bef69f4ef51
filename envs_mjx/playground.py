"""MuJoCo Playground and Brax environments through the project's contract: ``--set env=playground:CartpoleBalance``,
``--set env=brax:inverted_pendulum``.

Both libraries' environments are ``MjxEnv``-like: ``reset(rng) -> State`` and
``step(state, action) -> State``, the state carrying ``obs``, ``reward`` and
``done`` (Playground: ``mujoco_playground.registry.load(name)``, run with its
JAX implementation of MJX; Brax: ``brax.envs.get_environment(name)``).  The
adapter keeps their reward (reward function ``env``) and their ``done`` as a
termination; neither library truncates an episode itself (its training
wrappers do), so the loop's episode window is the time limit (Playground's
``episode_length``, 1 000 steps, is the default ``steps_per_episode``).
Actions are boxes in [-1, 1]: the continuous learners (DDPG, TD3, SAC).  The
environments have no goal and no per-agent parameters; they report returns only.
Optional dependencies: ``pip install ".[playground]"`` (MuJoCo Playground, Brax).
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from sles_jax.declare import EnvStep, own_reward

FIELDS = ()
REWARDS = {"env": own_reward}
OBS_DTYPE = jnp.float32


class Adapted:
    """A Playground or Brax environment as an environment module of the project."""

    FIELDS = ()
    REWARDS = REWARDS
    OBS_DTYPE = OBS_DTYPE
    HAS_TERMINAL = True
    ACTION = "continuous"

    def __init__(self, name: str, env, episode_length: int):
        self.name, self.env, self.episode_length = name, env, episode_length
        self.__name__ = f"{__name__}:{name}"

    def default_config(self) -> dict:
        return {"steps_per_episode": self.episode_length, "reward": "env"}

    def params_from(self, static, hp):
        return ()

    def obs_size(self, static) -> int:
        size = self.env.observation_size
        return int(size if isinstance(size, int) else jnp.prod(jnp.asarray(size)))

    def action_size(self, static) -> int:
        return int(self.env.action_size)

    def action_bounds(self, params):
        return -1.0, 1.0

    def reset(self, params, key):
        state = self.env.reset(key)
        return state, jnp.reshape(state.obs, (-1,)).astype(OBS_DTYPE)

    def step(self, params, state, action, key):
        state = self.env.step(state, action)
        return EnvStep(state, jnp.reshape(state.obs, (-1,)).astype(OBS_DTYPE), state.done > 0.5, None,
                       jnp.asarray(state.reward, jnp.float32))


@functools.cache
def adapter(name: str) -> Adapted:
    """The Playground environment ``name``, on MJX's JAX implementation."""
    from mujoco_playground import registry

    config = registry.get_default_config(name)
    overrides = {"impl": "jax"} if "impl" in config else {}
    return Adapted(name, registry.load(name, config_overrides=overrides), int(config.episode_length))


def names() -> tuple:
    """The Playground environments one can name (``playground:NAME``); none without it installed."""
    try:
        from mujoco_playground import registry
    except ImportError:
        return ()
    return tuple(registry.ALL_ENVS)

