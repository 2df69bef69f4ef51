"""Between a learner's action and an environment's (thesis 3.4.2-3.4.3).

A learner acts either discretely (DQN/DDQN: an index into ``K`` Q-values) or
continuously (DDPG: a vector in ``[-1, 1]^d`` from its tanh output).  An
environment takes either an index (bit-flip) or a real vector in its own
bounds (pendulum: torque in N*m).  The four pairings:

* discrete learner, discrete env: the index itself; invalid indices masked.
* discrete learner, continuous env: ``K`` evenly spaced values over the bounds,
  index ``k`` -> ``low + k (high - low) / (K - 1)``; K = 21 on the thesis's
  pendulum gives torques -1.0, -0.9, ..., 1.0.
* continuous learner, continuous env: ``[-1, 1]`` scaled linearly onto the bounds.
* continuous learner, discrete env: ``[-1, 1]`` split into ``n`` equal sections,
  one per valid action (thesis 3.4.2); the top edge belongs to the last one.

Replay memories store the learner's action; rewards see the environment's.  An
expert's environment action (demonstrations, ``algorithms/demonstrations.py``)
maps back to the learner's by ``from_env`` in the two like pairings (the index
itself; the bounds scaled onto ``[-1, 1]``); the mixed pairings quantise, so
they have no inverse.  Which pairings a config may use is the engine's rule
(``sles_jax/engine/compose.py``): a discrete learner drives one actuator only.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from sles_jax.declare import Field

FIELDS = (Field("discrete_actions", 21, "DQN/DDQN outputs on a continuous env (3.4.3: 21 torques)", static=True,
                check=lambda v: None if v >= 2 else "must be >= 2"),)


class Actions(NamedTuple):
    discrete: bool  # the learner's side
    size: int  # K Q-values (discrete) or d action dimensions (continuous)
    dtype: Any  # how the learner's action is stored in replay
    mask: Any  # env params -> bool[K], the learner's valid actions (all true when continuous)
    to_env: Any  # (learner action, env params) -> environment action
    from_env: Any = None  # (environment action, env params) -> learner action, where the pairing is invertible


def unscale(x, low, high):
    """``[low, high]`` onto ``[-1, 1]``: the inverse of :func:`scale`."""
    return 2.0 * (x - low) / (high - low) - 1.0


def scale(a, low, high):
    """``[-1, 1]`` onto ``[low, high]``."""
    return low + (a + 1.0) * 0.5 * (high - low)


def section(a, n):
    """The index of the section of ``[-1, 1]`` split into ``n`` equal parts that holds ``a``."""
    return jnp.clip(jnp.floor((a + 1.0) * 0.5 * n), 0, n - 1).astype(jnp.int32)


def make(env, static, discrete_learner: bool) -> Actions:
    """The action mapping for a learner kind on environment module ``env``."""
    env_discrete = env.ACTION == "discrete"
    if discrete_learner:
        if env_discrete:
            k = env.num_actions(static)
            dtype = jnp.uint8 if k <= 256 else jnp.int32
            return Actions(True, k, dtype, env.action_mask, lambda a, params: a,
                           lambda a, params: jnp.asarray(a).astype(dtype))
        k = static.discrete_actions

        def to_env(a, params):
            low, high = env.action_bounds(params)
            return scale(jnp.atleast_1d(a * (2.0 / (k - 1)) - 1.0), low, high)

        return Actions(True, k, jnp.uint8 if k <= 256 else jnp.int32,
                       lambda params: jnp.ones((k,), jnp.bool_), to_env)
    if env_discrete:
        mask = lambda params: jnp.ones((1,), jnp.bool_)
        return Actions(False, 1, jnp.float32, mask,
                       lambda a, params: section(a[0], jnp.sum(env.action_mask(params))))
    d = env.action_size(static)
    mask = lambda params: jnp.ones((d,), jnp.bool_)
    return Actions(False, d, jnp.float32, mask, lambda a, params: scale(a, *env.action_bounds(params)),
                   lambda a, params: unscale(a, *env.action_bounds(params)).astype(jnp.float32))
