"""Demonstrations in the replay memory (DDPG from demonstrations: Vecerik et al. 2017, Nair et al. 2018).

An environment may declare an *expert*, a scripted controller that may see
the true state (``envs_mjx/__init__.py``)::

    expert_action(params, state, obs, memory, key) -> (environment action, memory)

``memory`` is an int32 scalar of the expert's own, 0 at an episode's start.
With probability :func:`share` -- ``demo_prob``, falling linearly to 0 over
the first ``demo_episodes`` episodes if that is > 0 -- a training episode is
driven by the expert instead of the learner (decided per episode and agent,
from the agent's key): the expert's action, mapped into the learner's action
space (``algorithms.actions.Actions.from_env``), replaces the learner's
behaviour action, and the agent's exploration perturbs it as it would the
learner's.  The noise makes the demonstrations show how the expert recovers
from states it would never reach itself (DART, Laskey et al. 2017).  The
transitions -- observation, executed action, the agent's reward, next
observation -- enter the same replay memory as the learner's own, so the
critic learns what the expert's actions are worth; each is marked
``Transition.demo`` and keeps the expert's action before the noise
(``Transition.expert_action``).  Optionally (``bc_weight`` > 0, a learner that
declares ``CLONES``: DDPG, TD3) the actor
is also pulled towards those actions (behaviour cloning, Nair et al. 2018, without their Q-filter:
``algorithms/actor_critic.py``).  Cloning the executed actions instead
would copy the OU noise, which the state reveals (``benchmarks/rover_probes.py
clone``: a clone of the real rover's expert fitted on its OU-noised runs docks
from 91 % of held-out thesis starts with its clean actions as targets and from
58 % with the executed ones; fitted on its noiseless runs, from 14 %).  The greedy
tests always drive the learner.  Which configs may use demonstrations is the
engine's rule (``sles_jax/engine/compose.py``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from sles_jax.declare import Derived, Field, env_hook, nonneg, unit

FIELDS = (
    Field("demo_prob", 0.0, "share of training episodes the env's expert drives (demonstrations into replay)",
          check=unit),
    Field("demo_episodes", 0, "demo_prob falls linearly to 0 over this many episodes (0: constant)",
          check=nonneg),
    Field("bc_weight", 0.0, "behaviour cloning of the expert's actions, weighed against mean |Q| (learners "
          "that declare CLONES: DDPG, TD3)", check=nonneg),
)
DERIVED = (Derived("demos", bool, lambda configs: any(c.demo_prob > 0 for c in configs), group=True),)
STREAM = 0x0DE3  # folded into an episode's reset key for its draw


def has_expert(env, cfg) -> bool:
    """Whether environment module ``env`` has an expert for this config (its optional ``has_expert(cfg)``)."""
    return env_hook(env, "expert_action") is not None and env_hook(env, "has_expert")(cfg)


def share(hp, episode) -> jax.Array:
    """The probability that training episode ``episode`` (from 0) is a demonstration."""
    fall = jnp.clip(1.0 - episode / jnp.maximum(hp.demo_episodes, 1), 0.0, 1.0)
    return hp.demo_prob * jnp.where(hp.demo_episodes > 0, fall, 1.0)


def start(key, hp, episode) -> jax.Array:
    """The expert's memory at an episode's start: 0 if it drives this episode, else -1 (the learner does)."""
    drives = jax.random.uniform(jax.random.fold_in(key, STREAM)) < share(hp, episode)
    return jnp.where(drives, 0, -1).astype(jnp.int32)


def act(env, actions, params, memory, state, obs, action, key):
    """``(behaviour, memory)``: the expert's action (in the learner's space) where ``memory >= 0``, else ``action``."""
    demo = memory >= 0
    chosen, next_memory = env.expert_action(params, state, obs, jnp.maximum(memory, 0), key)
    chosen = actions.from_env(chosen, params).astype(action.dtype)
    return jnp.where(demo, chosen, action), jnp.where(demo, next_memory, memory).astype(jnp.int32)
