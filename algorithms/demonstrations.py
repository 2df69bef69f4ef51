"""Demonstrations in the replay memory (DDPG from demonstrations: Vecerik et al. 2017, Nair et al. 2018).

An environment may declare an *expert*, a scripted controller that may see
the true state (``envs_mjx/__init__.py``)::

    expert(params, state, obs, memory, key) -> (environment action, memory)

``memory`` is an int32 scalar of the expert's own, 0 at an episode's start.
With probability :func:`share` -- ``demo_prob``, falling linearly to 0 over
the first ``demo_episodes`` episodes if that is > 0 -- a training episode is
driven by the expert instead of the learner and its exploration (decided per
episode and agent, from the agent's key).  Its transitions -- observation,
the expert's action mapped into the learner's action space
(``algorithms.actions.Actions.from_env``), the agent's reward, next
observation -- enter the same replay memory as the learner's own, so the
critic learns what the expert's actions are worth; nothing else changes
(the greedy tests always drive the learner).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

import algorithms
import envs_mjx
from algorithms.declare import Derived, Field, nonneg, unit

FIELDS = (
    Field("demo_prob", 0.0, "share of training episodes the env's expert drives (demonstrations into replay)",
          check=unit),
    Field("demo_episodes", 0, "demo_prob falls linearly to 0 over this many episodes (0: constant)",
          check=nonneg),
)
DERIVED = (Derived("demos", bool, lambda configs: any(c.demo_prob > 0 for c in configs), group=True),)
STREAM = 0x0DE3  # folded into an episode's reset key for its draw


def has_expert(env, cfg) -> bool:
    """Whether environment module ``env`` has an expert for this config (its optional ``has_expert(cfg)``)."""
    return hasattr(env, "expert") and getattr(env, "has_expert", lambda cfg: True)(cfg)


def check(cfg):
    if cfg.demo_prob == 0:
        return None
    env = envs_mjx.get(cfg.env)
    if not has_expert(env, cfg):
        return f"invalid demo_prob {cfg.demo_prob}: {cfg.env} has no expert for this config (demo_prob must be 0)"
    if algorithms.get(algorithms.family_of(cfg.algorithm)).DISCRETE != (env.ACTION == "discrete"):
        return (f"invalid demo_prob {cfg.demo_prob}: {cfg.algorithm}'s actions cannot hold {cfg.env}'s "
                f"{env.ACTION} expert actions (demo_prob must be 0)")
    return None


def share(hp, episode) -> jax.Array:
    """The probability that training episode ``episode`` (from 0) is a demonstration."""
    fall = jnp.clip(1.0 - episode / jnp.maximum(hp.demo_episodes, 1), 0.0, 1.0)
    return hp.demo_prob * jnp.where(hp.demo_episodes > 0, fall, 1.0)


def start(key, hp, episode) -> jax.Array:
    """The expert's memory at an episode's start: 0 if it drives this episode, else -1 (the learner does)."""
    drives = jax.random.uniform(jax.random.fold_in(key, STREAM)) < share(hp, episode)
    return jnp.where(drives, 0, -1).astype(jnp.int32)


def act(env, actions, params, memory, state, obs, action, key):
    """``(action, memory)``: the expert's action (in the learner's space) where ``memory >= 0``, else ``action``."""
    demo = memory >= 0
    expert_action, next_memory = env.expert(params, state, obs, jnp.maximum(memory, 0), key)
    expert_action = actions.from_env(expert_action, params).astype(action.dtype)
    return jnp.where(demo, expert_action, action), jnp.where(demo, next_memory, memory).astype(jnp.int32)
