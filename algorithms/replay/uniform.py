"""Experience replay, EXPR (thesis 2.1.9.1; Mnih et al. 2013).

A ring buffer of the last ``capacity`` transitions: new ones go after the
newest, the oldest is overwritten once the buffer is full, and minibatches are
drawn uniformly (with replacement) from the filled slots only (an adaptive
size, ``adaptive.py``, holds only the newest of them).  With ``E``
actors an agent adds its ``E`` transitions of a step together (``add_many``):
a block of ``E`` consecutive slots, actor ``e`` at ``block + e``; the slots are a
multiple of ``E``, so a block never wraps and actor ``e``'s transitions sit at
slots ``e, e + E, e + 2 E, ...`` (HER finds an episode's future there).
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
def slots_of(cfg) -> int:
    """Replay slots actually allocated: never more than the run writes (its transitions and store-time HER
    copies), a multiple of the actors."""
    n = min(cfg.capacity, cfg.episodes * cfg.steps_per_episode * cfg.actors * (1 + cfg.her_store_k))
    return n - n % cfg.actors


DERIVED = (Derived("slots", int, lambda configs: slots_of(configs[0]), group=True),)


def check(cfg):
    slots = slots_of(cfg)
    if cfg.capacity < cfg.actors:
        return f"invalid capacity {cfg.capacity}: must be >= actors ({cfg.actors}), a step's transitions"
    if cfg.her_store_k and slots < (cfg.her_store_k + 1) * cfg.steps_per_episode * cfg.actors:
        return (f"invalid her_store_k {cfg.her_store_k}: an episode and its copies, (her_store_k + 1) x "
                f"steps_per_episode x actors = {(cfg.her_store_k + 1) * cfg.steps_per_episode * cfg.actors:,}, "
                f"must fit the replay slots ({slots:,})")
    if cfg.batch_size > slots:
        written = cfg.episodes * cfg.steps_per_episode * cfg.actors * (1 + cfg.her_store_k)
        return (f"invalid batch_size {cfg.batch_size}: must be <= the replay slots ({slots:,} = min(capacity "
                f"{cfg.capacity:,}, episodes x steps_per_episode x actors x (1 + her_store_k) {written:,}))")
    if cfg.max_batch is not None and cfg.batch_size > cfg.max_batch:
        return f"invalid batch_size {cfg.batch_size}: must be <= max_batch ({cfg.max_batch})"
    return None


class State(NamedTuple):
    data: NamedTuple  # a Transition pytree, every leaf with a leading capacity axis
    pos: jax.Array  # int32, slot the next transition goes to
    size: jax.Array  # int32, number of filled slots
    window: NamedTuple = None  # adaptive.Window: the newest slots held (replay_adapt), else None (all filled)


def _written(state: State, count: int):
    """The window after ``count`` transitions are written (None without one)."""
    return None if state.window is None else state.window.added(count)


def init(example, capacity: int) -> State:
    """An empty buffer with room for ``capacity`` transitions shaped like ``example``."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return State(data, jnp.int32(0), jnp.int32(0))


def capacity_of(state: State) -> int:
    return jax.tree.leaves(state.data)[0].shape[0]


def add(state: State, transition, hp=None) -> State:
    """Write ``transition`` at ``pos``, overwriting the oldest when full (one slot: under ``vmap`` a scatter
    marked unique and in bounds, which a GPU writes without atomics)."""
    capacity = capacity_of(state)
    data = jax.tree.map(lambda buf, x: buf.at[state.pos].set(x, unique_indices=True, mode="promise_in_bounds"),
                        state.data, transition)
    return State(data, (state.pos + 1) % capacity, jnp.minimum(state.size + 1, capacity), _written(state, 1))


def slots(state: State, count: int) -> jax.Array:
    """The ``count`` slots the next ``count`` transitions go to (wrapping at the end)."""
    return (state.pos + jnp.arange(count)) % capacity_of(state)


def add_many(state: State, transitions, hp=None, aligned: bool = True) -> State:
    """Write ``count`` transitions (a leading axis: a step's ``E``, or an episode's HER copies) after the newest.

    ``aligned``: ``pos`` is a multiple of ``count`` -- true of a step's ``E`` actors, since the slots and every
    block written are multiples of ``E`` -- so the block never wraps and is one slice; else (an episode's
    copies) the block may wrap and is scattered."""
    capacity, count = capacity_of(state), jax.tree.leaves(transitions)[0].shape[0]
    if aligned:
        write = lambda buf, x: jax.lax.dynamic_update_slice_in_dim(buf, x, state.pos, 0)  # noqa: E731
    else:
        write = lambda buf, x: buf.at[slots(state, count)].set(x)  # noqa: E731
    data = jax.tree.map(lambda buf, x: write(buf, x.astype(buf.dtype)), state.data, transitions)
    return State(data, (state.pos + count) % capacity, jnp.minimum(state.size + count, capacity),
                 _written(state, count))


def steps_after(state: State, indices: jax.Array, actors: int = 1) -> jax.Array:
    """How many later steps of the same actor the ring holds after each slot in ``indices`` (with ``actors``
    transitions a step, actor e's next step is ``actors`` slots on)."""
    return (state.pos - 1 - indices) % capacity_of(state) // actors


def uniforms(key: jax.Array, batch: int) -> jax.Array:
    """``batch`` U[0, 1) draws, draw ``j`` from ``fold_in(key, j)``.

    Draw ``j`` does not depend on ``batch``, so the first ``B`` of ``max_batch``
    draws are exactly the ``B`` draws a graph compiled for ``B`` makes: an
    agent's batch size can be masked data without changing its samples.
    """
    return jax.vmap(lambda j: jax.random.uniform(jax.random.fold_in(key, j)))(jnp.arange(batch))


def sample(state: State, key: jax.Array, batch: int, hp=None, progress=None):
    """``batch`` slots drawn uniformly from the held ones (the filled ones, or an adaptive window's newest);
    returns ``(transitions, indices, weights)``."""
    u = uniforms(key, batch)
    size = jnp.maximum(state.size, 1)
    indices = jnp.minimum((u * size).astype(jnp.int32), size - 1)
    if state.window is not None:  # the newest ``held`` slots; all filled ones (drawn as above) until one is forgotten
        held = jnp.maximum(state.window.held, 1)
        newest = (state.pos - held + jnp.minimum((u * held).astype(jnp.int32), held - 1)) % capacity_of(state)
        indices = jnp.where(state.window.held == state.size, indices, newest)
    return gather(state, indices), indices, jnp.ones((batch,), jnp.float32)


def gather(state: State, indices: jax.Array):
    return jax.tree.map(lambda buf: buf[indices], state.data)


def update(state: State, indices, td_error, mask, hp=None) -> State:
    """Uniform replay keeps no priorities."""
    del indices, td_error, mask, hp
    return state


def end_episode(state: State, hp=None) -> State:
    return state


UNIFORM = Replay(init=init, add=add, sample=sample, update=update, end_episode=end_episode, add_many=add_many)
