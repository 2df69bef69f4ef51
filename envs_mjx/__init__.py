"""Environments as pure functions over pytrees (thesis 3.4, chapter 4).

Every environment module exposes the same small interface
(``sles_jax.declare.EnvironmentModule``), so the training loop never
special-cases one, and registers with one line in ``ENVS``:

``FIELDS``, ``check(cfg)``      its own config fields (``sles_jax.declare.Field``) and cross-field rule
``default_config()``            config defaults for runs on it (steps per episode, ...)
``default_params(...)``         parameters of one task instance
``params_from(static, hp)``     the same from a run's static config and dynamic hparams
``reset(params, key)``          -> ``(state, obs)``
``step(params, state, a, key)`` -> ``(state, obs, done)``; ``done`` = terminal
``goal / success / solved``     what the reward functions and the evaluation test
``goal_is_fixed(params)``       whether the goal is the task's own (else a policy needs its goal given)
``REWARDS``                     name -> reward function (thesis 3.1: the agent's side)
``OBS_DTYPE, obs_size``          observations
``HAS_TERMINAL``                whether ``step`` can report a terminal state (then the loop resets there)
``ACTION``                      "discrete" (``num_actions``, ``action_mask``) or
                                "continuous" (``action_size``, ``action_bounds``)

Optional hooks, each with what stands in without it (``sles_jax.declare.ENV_HOOKS``, read through
``env_hook``): ``training_params(static, hp)`` (the parameters training episodes are reset with: a
curriculum; default ``params_from``, which the tests always use), ``expert_action(params, state, obs,
memory, key)`` and ``has_expert(cfg)`` (a scripted controller for demonstrations,
``algorithms/demonstrations.py``), ``sample_observations(params, count, rng)`` (observations over the
environment's range for the int8 export's calibration).
"""
from __future__ import annotations

import importlib
from types import ModuleType

ENVS = (
    "bitflip",
    "pendulum",
    "rover",
    "chain",
)


def get(name: str) -> ModuleType:
    if name not in ENVS:
        raise KeyError(name)
    return importlib.import_module(f"envs_mjx.{name}")
