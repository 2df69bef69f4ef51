"""Replay memories, the thesis's RM (2.1.9), each a Flashbax-style bundle of pure functions.

``init(example_transition, capacity) -> state``, ``add(state, transition) -> state``,
``sample(state, key, batch) -> (transitions, indices, importance_weights)`` and
``update(state, indices, td_error, mask) -> state`` (priorities of the sampled
slots that ``mask`` marks as used; a no-op for EXPR).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array


class Replay(NamedTuple):
    init: Any
    add: Any
    sample: Any
    update: Any


def get(name: str) -> Replay:
    from algorithms.replay.uniform import UNIFORM

    return {"expr": UNIFORM}[name]
