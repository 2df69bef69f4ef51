"""Exploration methods, the thesis's E (2.1.10, 3.2.2-3.2.3).

An exploration method is a bundle of pure functions over its own state:
``init(action_size) -> state``, ``reset(state) -> state`` at every episode
start, and ``act(state, key, greedy_action, action_mask, hp, t) -> (action,
state)``.  Within a learner kind the method itself is data (``hp.exploration``
indexes the kind's tuple of names), so e.g. EGC and OU agents share a graph.

* discrete learners: ``eg`` -- epsilon-greedy (eq. 2.20).
* continuous learners (actions in ``[-1, 1]^d``):
  ``egc`` -- epsilon-greedy continuous (eq. 3.1): with probability epsilon
  every dimension is replaced by a uniform draw from ``[-1, 1]``;
  ``ou`` -- Ornstein-Uhlenbeck noise added to the action (eq. 2.21/2.22),
  Euler-Maruyama with dt = 1 (SPEC decision), ``X_0 = 0`` at every episode
  start, result clipped to ``[-1, 1]``; not annealed (thesis 3.3);
  ``oua`` -- OU annealed (eq. 3.2): the noise times ``f(t)``, linear 1 -> 0
  over ``explore_steps``.

epsilon anneals linearly ``eps_start -> eps_end`` over ``explore_steps``
(thesis 3.3: e = episodes x steps per episode).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

DISCRETE = ("eg",)
CONTINUOUS = ("egc", "ou", "oua")


class Exploration(NamedTuple):
    names: tuple  # the methods hp.exploration indexes
    init: Any
    reset: Any
    act: Any


def linear_schedule(start, end, horizon, t):
    """Linear annealing from ``start`` at t = 0 to ``end`` at t = ``horizon``, then flat (3.3)."""
    frac = jnp.clip(t / jnp.maximum(horizon, 1), 0.0, 1.0)
    return start + frac * (end - start)


def epsilon(hp, t):
    """The epsilon of eqs. 2.20 and 3.1 at global step ``t``."""
    return linear_schedule(hp.eps_start, hp.eps_end, hp.explore_steps, t)


def annealing(hp, t):
    """``f(t)`` of eq. 3.2: 1 at t = 0, linearly down to 0 at ``explore_steps``."""
    return linear_schedule(1.0, 0.0, hp.explore_steps, t)


def ou_step(x, key, theta, mu, sigma):
    """One Euler-Maruyama step (dt = 1) of ``dX = theta (mu - X) dt + sigma dW`` (eq. 2.21)."""
    return x + theta * (mu - x) + sigma * jax.random.normal(key, jnp.shape(x))


def random_action(key, action_mask):
    """A uniform draw among the valid discrete actions."""
    return jax.random.categorical(key, jnp.where(action_mask, 0.0, -jnp.inf))


def _eg_act(state, key, greedy_action, action_mask, hp, t):
    """epsilon-greedy (eq. 2.20): a random valid action with probability epsilon."""
    k_coin, k_action = jax.random.split(key)
    explore = jax.random.uniform(k_coin) < epsilon(hp, t)
    return jnp.where(explore, random_action(k_action, action_mask), greedy_action), state


def _continuous_act(noise, key, greedy_action, action_mask, hp, t):
    """EGC, OU or OUA by ``hp.exploration``; the OU state advances every step whichever is used."""
    del action_mask
    k_coin, k_uniform, k_noise = jax.random.split(key, 3)
    noise = ou_step(noise, k_noise, hp.ou_theta, hp.ou_mu, hp.ou_sigma)
    egc = jnp.where(jax.random.uniform(k_coin) < epsilon(hp, t),
                    jax.random.uniform(k_uniform, greedy_action.shape, minval=-1.0, maxval=1.0), greedy_action)
    ou = jnp.clip(greedy_action + noise, -1.0, 1.0)
    oua = jnp.clip(greedy_action + noise * annealing(hp, t), -1.0, 1.0)
    return jnp.select([hp.exploration == 0, hp.exploration == 1], [egc, ou], oua), noise


EPSILON_GREEDY = Exploration(DISCRETE, init=lambda size: (), reset=lambda state: state, act=_eg_act)
CONTINUOUS_NOISE = Exploration(CONTINUOUS, init=lambda size: jnp.zeros((size,), jnp.float32),
                               reset=jnp.zeros_like, act=_continuous_act)


def for_learner(discrete: bool) -> Exploration:
    return EPSILON_GREEDY if discrete else CONTINUOUS_NOISE
