"""What a component declares about itself, and the typed interfaces of the four kinds (thesis eq. 3.3).

A component -- a learner (M), an exploration method (E), a replay memory (RM)
or an environment with its reward functions (RF) -- lists its hyperparameters
as :class:`Field` s in its own module (``FIELDS``), the per-agent values it
derives from a config as :class:`Derived` (``DERIVED``), and optionally a
``check(cfg) -> message | None`` for rules across fields.  The engine builds
the run configuration, its static part, the per-agent arrays, validation and
``--help`` from these declarations, so a new hyperparameter is written once,
next to the code that reads it.

*Static* fields fix array shapes or the program (agents that differ in one
compile separately); *dynamic* ones become one array entry per agent, so
agents that differ only in them share one compiled graph.

This module is the vocabulary the engine (``sles_jax.engine``), the learners,
memories and exploration (``algorithms/``) and the environments
(``envs_mjx/``) share: it imports nothing of the project, and the two
component packages import nothing of each other or of the rest of
``sles_jax`` (``tests/test_layering.py``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, NamedTuple, Optional, Protocol, runtime_checkable

import jax.numpy as jnp
import numpy as np

ArrayFn = Callable[[Any], Any]


@dataclass(frozen=True)
class Field:
    """One config field: ``--set name=value`` sets it, ``--help`` shows it."""

    name: str
    default: Any
    help: str
    static: bool = False  # fixes shapes/the program; else per-agent data
    type: Optional[type] = None  # int | float | str | bool | tuple (of ints); None: the default's type
    dtype: Any = "auto"  # the per-agent array's dtype; None: no array (a selector other fields derive from)
    check: Optional[Callable[[Any], Optional[str]]] = None  # value -> why it is invalid, or None
    choices: Optional[Callable[[Any], tuple]] = None  # config -> the allowed values
    data: Optional[ArrayFn] = None  # config -> the agent's array value, if not the field's own value
    resolve: Optional[ArrayFn] = None  # 'auto' (None) per agent: config -> value
    resolve_group: Optional[Callable[[list], Any]] = None  # 'auto' over a graph's configs -> value

    @property
    def value_type(self) -> type:
        return self.type or type(self.default)

    @property
    def auto(self) -> bool:
        return self.resolve is not None or self.resolve_group is not None

    @property
    def array_dtype(self):
        """The dtype of this field's per-agent array, or None if it has none."""
        if self.static or self.dtype is None:
            return None
        if self.dtype != "auto":
            return np.dtype(self.dtype)
        return np.dtype({float: np.float32, int: np.int32, bool: np.bool_}[self.value_type])


@dataclass(frozen=True)
class Derived:
    """A value computed from the config, not set by the user.

    Per agent (``group=False``): ``of(config)``, an array entry of ``dtype``
    (DDQN's ``double`` flag).  Per graph (``group=True``): ``of(configs)``,
    part of the graph's static config (``prioritized``: a sum tree if any agent
    prioritizes).
    """

    name: str
    dtype: Any
    of: Callable
    group: bool = False
    default: Any = None  # per graph: the value a run directory written before it existed ran with


@runtime_checkable
class LearnerModule(Protocol):
    """M: a learner module (``algorithms/dqn.py``) registered in ``algorithms.LEARNERS``.

    ``make(hidden, action_size, **static) -> Learner`` gives the pure functions
    (``algorithms.learner.Learner``; ``static``: the module's own static
    fields, e.g. ``critic_action_layer``); ``acting_network(params)`` the flax
    parameters of the acting MLP (export, serving), with ``"input_bounds": (low, high)`` where the network
    clips its inputs first (PPO's observation normalisation); ``PASSES`` the network
    passes per minibatch row of one update (the memory estimate).  Optional:
    ``DEFAULTS``, the learner's own defaults for fields every learner shares
    (``tau``, learning rates, exploration, ...; ``sles_jax/engine/config.py``),
    and ``CLONES = True`` when its update takes behaviour cloning of
    demonstrations (``bc_weight``).
    ``ROLLOUT = True``: an on-policy learner, whose ``update`` gets the agent's
    whole rollout (``[rollout_steps, actors]`` transitions, ``done`` marking episode
    ends) instead of replay minibatches (``sles_jax/engine/on_policy.py``).
    """

    ALGORITHMS: tuple  # the names ``algorithm=`` takes (DQN and DDQN share one learner)
    DISCRETE: bool | None  # acts by an index, or by a vector in [-1, 1]^d; None: as the environment's actions
    PASSES: int
    FIELDS: tuple

    def make(self, hidden: tuple, action_size: int, **static) -> Any: ...

    def acting_network(self, params) -> Any: ...


@runtime_checkable
class ExplorationMethod(Protocol):
    """E: ``act(state, key, action, action_mask, hp, t) -> (action, state)`` on the learner's behaviour action."""

    name: str
    discrete: bool
    act: Callable


@runtime_checkable
class ReplayMemory(Protocol):
    """RM: a Flashbax-style bundle over a state pytree (``algorithms/replay/__init__.py`` lists the calls)."""

    init: Callable
    add: Callable
    sample: Callable
    update: Callable
    end_episode: Callable
    add_many: Callable


@runtime_checkable
class EnvironmentModule(Protocol):
    """An environment with its reward functions (RF, thesis 3.1), registered in ``envs_mjx.ENVS``.

    ``envs_mjx/__init__.py`` describes each call; the optional ones are :data:`ENV_HOOKS`.
    """

    FIELDS: tuple
    REWARDS: dict
    OBS_DTYPE: Any
    HAS_TERMINAL: bool
    ACTION: str

    def default_config(self) -> dict: ...

    def params_from(self, static, hp) -> Any: ...

    def obs_size(self, static) -> int: ...

    def reset(self, params, key) -> tuple: ...

    def step(self, params, state, action, key) -> tuple: ...  # (state, obs, terminated) or an EnvStep


def _no_expert(cfg) -> bool:
    return False


class EnvStep(NamedTuple):
    """What an environment's ``step`` may return instead of ``(state, obs, terminated)``."""

    state: Any
    obs: Any
    terminated: Any  # the task ended: no value beyond this step (the learners' target stops here)
    truncated: Any = None  # cut short by a limit of the environment's own (None: never): bootstrapped through
    reward: Any = None  # the environment's own reward, where it computes one (reward function ``env``)


def env_step(out) -> EnvStep:
    """An environment's ``step`` result, whichever of the two forms it returned."""
    return out if isinstance(out, EnvStep) else EnvStep(*out)


def own_reward(params, obs, action, next_obs, goal):
    """Stands in ``REWARDS`` for the reward an environment's ``step`` returns itself (``EnvStep.reward``);
    the loop passes that value on (it cannot be recomputed for another goal, so HER refuses it)."""
    raise TypeError("own_reward marks an environment's own reward; the loop reads EnvStep.reward")


def _no_goal(params, state):
    return jnp.zeros((), jnp.float32)


def _never(params, *_):
    return jnp.bool_(False)


ENV_HOOKS = {  # optional calls of an environment module: name -> what stands in where the module has none
    # (static, hp) -> params: the parameters training episodes are reset with (a curriculum); the tests always
    # use params_from
    "training_params": lambda env: env.params_from,
    # (params, state, obs, memory, key) -> (env action, memory): a scripted controller that may see the true
    # state (demonstrations, algorithms/demonstrations.py); None: the env has no expert
    "expert_action": lambda env: None,
    # (cfg) -> bool: whether expert_action covers a config (default: wherever the env has one)
    "has_expert": lambda env: (lambda cfg: True) if hasattr(env, "expert_action") else _no_expert,
    # (params, count, rng: numpy Generator) -> float32[count, obs_size]: observations over the env's whole
    # range (the int8 export's calibration, sles_jax/robot/quantize.py); None: no sampler
    "sample_observations": lambda env: None,
    # goals, success and solved (thesis 3.1, HER, the protocol's solved tests): an environment without them
    # reports returns only -- no goal, never a success
    "goal": lambda env: _no_goal,
    "goal_is_fixed": lambda env: (lambda params: True),
    "success": lambda env: _never,
    "solved": lambda env: _never,
    # (params, start, state, next_state, next_obs) -> {name: float per step}: what the greedy tests record of an
    # episode besides its return, each the mean over its steps (``eval_<name>`` in curves.npz: the pendulum's
    # share of steps upright, the rover's turning and distance from its start); None: nothing
    "test_stats": lambda env: None,
}


def env_hook(env, name: str):
    """Environment module ``env``'s optional hook ``name`` (:data:`ENV_HOOKS`), or what stands in for it."""
    return getattr(env, name) if hasattr(env, name) else ENV_HOOKS[name](env)


def positive(v):
    return None if v >= 1 else "must be >= 1"


def nonneg(v):
    return None if v >= 0 else "must be >= 0"


def unit(v):
    return None if 0.0 <= v <= 1.0 else "must be in [0, 1]"


def above_zero(v):
    return None if v > 0 else "must be > 0"


def positive_or_auto(v):
    return None if v is None or v >= 1 else "must be >= 1 or 'auto'"
