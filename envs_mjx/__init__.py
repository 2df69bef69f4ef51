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
``REWARDS``                     name -> reward function (thesis 3.1: the agent's side)
``OBS_DTYPE, obs_size``          observations
``HAS_TERMINAL``                whether ``step`` can report a terminal state (then the loop resets there)
``ACTION``                      "discrete" (``num_actions``, ``action_mask``) or
                                "continuous" (``action_size``, ``action_bounds``)

Environments of other libraries run through an adapter module, ``env=ADAPTER:NAME``
(``ADAPTERS``: ``gymnax:CartPole-v1`` through ``envs_mjx/gymnax.py``, ``playground:CartpoleBalance``
and ``brax:inverted_pendulum`` through ``envs_mjx/playground.py``).  ``step`` may return an
``EnvStep`` (``sles_jax.declare``) instead of ``(state, obs, terminated)``: terminated
and truncated apart (the learners bootstrap through a truncation), and the
environment's own reward where its ``REWARDS`` name ``own_reward``.

Optional hooks, each with what stands in without it (``sles_jax.declare.ENV_HOOKS``, read through
``env_hook``): ``training_params(static, hp)`` (the parameters training episodes are reset with: a
curriculum; default ``params_from``, which the tests always use), ``expert_action(params, state, obs,
memory, key)`` and ``has_expert(cfg)`` (a scripted controller for demonstrations,
``algorithms/demonstrations.py``), ``sample_observations(params, count, rng)`` (observations over the
environment's range for the int8 export's calibration), ``goal / success / solved`` (what the
reward functions and the evaluation test; without them: no goal, never a success -- returns
only), ``goal_is_fixed(params)`` (whether the goal is the task's own, else a policy needs it given),
``test_stats(params, start, state, next_state, next_obs)`` (per-step values the greedy tests average over
each episode, recorded as ``eval_<name>``: the pendulum's share of steps upright, the rover's turning and
distance from its start; default none).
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
ADAPTERS = {"gymnax": "gymnax", "playground": "playground", "brax": "brax_envs"}  # env=ADAPTER:NAME -> module


def get(name: str) -> ModuleType:
    """The environment ``name``: a module of this package, or ``ADAPTER:NAME`` adapted (``ADAPTERS``)."""
    adapter, _, inner = name.partition(":")
    if inner and adapter in ADAPTERS:
        return importlib.import_module(f"envs_mjx.{ADAPTERS[adapter]}").adapter(inner)
    if name not in ENVS:
        raise KeyError(name)
    return importlib.import_module(f"envs_mjx.{name}")


def known(name: str) -> str | None:
    """Why ``name`` names no environment, or None."""
    adapter, _, inner = str(name).partition(":")
    if inner and adapter in ADAPTERS:
        available = importlib.import_module(f"envs_mjx.{ADAPTERS[adapter]}").names()
        if not available:
            extra = "gymnax" if adapter == "gymnax" else "playground"
            return f"{adapter} is not installed (pip install \".[{extra}]\")"
        return None if inner in available else f"{adapter} has no {inner!r}: it has {', '.join(available)}"
    if name in ENVS:
        return None
    return f"allowed are {', '.join(ENVS)}, or {' / '.join(a + ':NAME' for a in ADAPTERS)}"
