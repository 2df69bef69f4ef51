"""Exploration methods, the thesis's E (2.1.10, 3.2.2-3.2.3).

An exploration method is a bundle of pure functions over its own state:
``init(hp) -> state``, ``reset(state) -> state`` at every episode start, and
``act(state, key, greedy_action, action_mask, hp, t) -> (action, state)``.
Its schedule parameters are data in ``hp``, so agents with different
schedules share one graph.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


class Exploration(NamedTuple):
    init: Any
    reset: Any
    act: Any


def linear_schedule(start, end, horizon, t):
    """Linear annealing from ``start`` at t = 0 to ``end`` at t = ``horizon``, then flat (3.3)."""
    frac = jnp.clip(t / jnp.maximum(horizon, 1), 0.0, 1.0)
    return start + frac * (end - start)


def epsilon(hp, t):
    """The epsilon of eq. 2.20 at global step ``t``: ``eps_start -> eps_end`` over ``explore_steps``."""
    return linear_schedule(hp.eps_start, hp.eps_end, hp.explore_steps, t)


def random_action(key, action_mask):
    """A uniform draw among the valid discrete actions."""
    return jax.random.categorical(key, jnp.where(action_mask, 0.0, -jnp.inf))


def _eg_act(state, key, greedy_action, action_mask, hp, t):
    """epsilon-greedy (eq. 2.20): a random valid action with probability epsilon."""
    k_coin, k_action = jax.random.split(key)
    explore = jax.random.uniform(k_coin) < epsilon(hp, t)
    return jnp.where(explore, random_action(k_action, action_mask), greedy_action), state


EPSILON_GREEDY = Exploration(init=lambda hp: (), reset=lambda state: state, act=_eg_act)

EXPLORATIONS = {"eg": EPSILON_GREEDY}
