"""Experience replay, EXPR (thesis 2.1.9.1; Mnih et al. 2013).

A ring buffer of the last ``capacity`` transitions: new ones go after the
newest, the oldest is overwritten once the buffer is full, and minibatches are
drawn uniformly (with replacement) from the filled slots only.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sles_jax.declare import Derived, Field, positive, positive_or_auto
from algorithms.replay import Replay

NAMES = ("expr",)
FIELDS = (
    Field("capacity", 500_000, "replay capacity (never more slots than steps)", static=True, check=positive),
    Field("max_batch", None, "slots sampled per step ('auto' = largest batch)", static=True, type=int,
          check=positive_or_auto, resolve_group=lambda configs: max(c.batch_size for c in configs)),
)
DERIVED = (  # replay slots actually allocated: never more than the run has steps
    Derived("slots", int, lambda configs: min(configs[0].capacity, configs[0].episodes * configs[0].steps_per_episode),
            group=True),
)


def check(cfg):
    slots = min(cfg.capacity, cfg.episodes * cfg.steps_per_episode)
    if cfg.batch_size > slots:
        return (f"invalid batch_size {cfg.batch_size}: must be <= the replay slots ({slots:,} = min(capacity "
                f"{cfg.capacity:,}, episodes x steps_per_episode {cfg.episodes * cfg.steps_per_episode:,}))")
    if cfg.max_batch is not None and cfg.batch_size > cfg.max_batch:
        return f"invalid batch_size {cfg.batch_size}: must be <= max_batch ({cfg.max_batch})"
    return None


class State(NamedTuple):
    data: NamedTuple  # a Transition pytree, every leaf with a leading capacity axis
    pos: jax.Array  # int32, slot the next transition goes to
    size: jax.Array  # int32, number of filled slots


def init(example, capacity: int) -> State:
    """An empty buffer with room for ``capacity`` transitions shaped like ``example``."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return State(data, jnp.int32(0), jnp.int32(0))


def capacity_of(state: State) -> int:
    return jax.tree.leaves(state.data)[0].shape[0]


def add(state: State, transition, hp=None) -> State:
    """Write ``transition`` at ``pos``, overwriting the oldest when full."""
    capacity = capacity_of(state)
    data = jax.tree.map(lambda buf, x: buf.at[state.pos].set(x), state.data, transition)
    return State(data, (state.pos + 1) % capacity, jnp.minimum(state.size + 1, capacity))


def uniforms(key: jax.Array, batch: int) -> jax.Array:
    """``batch`` U[0, 1) draws, draw ``j`` from ``fold_in(key, j)``.

    Draw ``j`` does not depend on ``batch``, so the first ``B`` of ``max_batch``
    draws are exactly the ``B`` draws a graph compiled for ``B`` makes: an
    agent's batch size can be masked data without changing its samples.
    """
    return jax.vmap(lambda j: jax.random.uniform(jax.random.fold_in(key, j)))(jnp.arange(batch))


def sample(state: State, key: jax.Array, batch: int, hp=None, progress=None):
    """``batch`` slots drawn uniformly from the filled ones; returns ``(transitions, indices, weights)``."""
    size = jnp.maximum(state.size, 1)
    indices = jnp.minimum((uniforms(key, batch) * size).astype(jnp.int32), size - 1)
    return gather(state, indices), indices, jnp.ones((batch,), jnp.float32)


def gather(state: State, indices: jax.Array):
    return jax.tree.map(lambda buf: buf[indices], state.data)


def update(state: State, indices, td_error, mask, hp=None) -> State:
    """Uniform replay keeps no priorities."""
    del indices, td_error, mask, hp
    return state


def end_episode(state: State, hp=None) -> State:
    return state


UNIFORM = Replay(init=init, add=add, sample=sample, update=update, end_episode=end_episode)
