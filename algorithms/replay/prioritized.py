"""Prioritized experience replay: PPROP and PRANK (thesis 2.1.9.2; Schaul et al. 2015).

The transitions live in the same ring buffer as EXPR (``uniform.py``); a sum
tree and a min tree (``sumtree.py``) hold each slot's sampling weight ``q_i``:

* PPROP: ``q_i = p_i^alpha`` with ``p_i = |delta_i| + eps``;
* PRANK: ``q_i = (1 / rank(i))^alpha``, rank 1 = largest ``p_i``.  Ranks are
  recomputed over the whole memory at every episode end (Schaul et al. re-sort
  their heap periodically too); between re-sorts new transitions enter at
  rank 1 and sampled ones keep their weight while their ``p_i`` is updated.

``P(i) = q_i / sum_k q_k``.  Samples are drawn independently (``mass = U *
total``, ``U`` from ``uniform.uniforms``, so the first ``B`` of ``max_batch``
draws are a graph-for-``B``'s draws); with ``alpha = 0`` every filled slot
weighs 1, the tree sums are exact integers and the descent returns exactly
EXPR's ``floor(U * size)``: EXPR is PPROP with alpha 0, so both share a graph.
New transitions get the largest ``p`` seen so far (initially 1).  After
every learning step the sampled slots' ``p`` is set from their TD errors.
Importance weights ``w_i = (N P(i))^-beta / max_k w_k = (q_min / q_i)^beta``
with ``beta`` annealed linearly ``beta0 -> 1`` over the run (SPEC decision:
0.4 -> 1).  ``alpha``, ``beta0`` and the PPROP/PRANK switch are data
(``hp.per_alpha``, ``hp.per_beta0``, ``hp.rank_based``).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sles_jax.declare import Derived, Field, nonneg, unit
from algorithms.replay import Replay, uniform
from algorithms.replay import sumtree

EPS = 1e-6
NAMES = ("pprop", "prank")
FIELDS = (
    Field("per_alpha", 0.6, "PPROP/PRANK prioritization exponent alpha (table 3.1)", check=nonneg,
          data=lambda cfg: cfg.per_alpha if cfg.replay in NAMES else 0.0),  # EXPR is PPROP with alpha 0
    Field("per_beta0", 0.4, "importance-sampling beta at the start (annealed to 1)", check=unit),
)
DERIVED = (
    Derived("rank_based", bool, lambda cfg: cfg.replay == "prank"),
    Derived("prioritized", bool, lambda configs: any(c.replay in NAMES for c in configs), group=True),
)


class State(NamedTuple):
    ring: uniform.State
    trees: sumtree.Trees
    priority: jax.Array  # float32[capacity], p_i = |delta_i| + eps of every slot
    max_priority: jax.Array  # float32, largest p seen


def init(example, capacity: int) -> State:
    return State(uniform.init(example, capacity), sumtree.empty(capacity),
                 jnp.zeros((capacity,), jnp.float32), jnp.float32(1.0))


def _weight(p, hp):
    """Sampling weight of priority ``p`` for a PPROP agent (PRANK weights come from ranks)."""
    return jnp.power(p, hp.per_alpha)


def add(state: State, transition, hp) -> State:
    pos = state.ring.pos
    q = jnp.where(hp.rank_based, 1.0, _weight(state.max_priority, hp))
    return State(uniform.add(state.ring, transition, hp), sumtree.set_leaves(state.trees, pos[None], q[None]),
                 state.priority.at[pos].set(state.max_priority), state.max_priority)


def add_many(state: State, transitions, hp, aligned: bool = True) -> State:
    """``count`` transitions (a step's ``E``, an episode's HER copies) into the ring after the newest, each at the
    largest priority seen so far (``aligned``: as ``uniform.add_many``)."""
    count = jax.tree.leaves(transitions)[0].shape[0]
    slots = uniform.slots(state.ring, count)
    q = jnp.where(hp.rank_based, 1.0, _weight(state.max_priority, hp))
    return State(uniform.add_many(state.ring, transitions, hp, aligned),
                 sumtree.set_leaves(state.trees, slots, jnp.broadcast_to(q, (count,))),
                 state.priority.at[slots].set(state.max_priority), state.max_priority)


def beta(hp, progress):
    """Importance-sampling exponent, linear from ``beta0`` to 1 over the run."""
    return hp.per_beta0 + (1.0 - hp.per_beta0) * jnp.clip(progress, 0.0, 1.0)


def sample(state: State, key: jax.Array, batch: int, hp, progress):
    """``batch`` slots drawn with ``P(i)``; returns ``(transitions, indices, importance_weights)``."""
    mass = uniform.uniforms(key, batch) * sumtree.total(state.trees)
    indices = jnp.minimum(sumtree.find(state.trees, mass), jnp.maximum(state.ring.size, 1) - 1)
    q = sumtree.leaves(state.trees)[indices]
    weights = jnp.power(sumtree.smallest(state.trees) / q, beta(hp, progress))
    return uniform.gather(state.ring, indices), indices, weights


def update(state: State, indices, td_error, mask, hp) -> State:
    """Priorities of the used samples from their TD errors (PRANK: only ``p``; weights at the next re-rank).

    ``mask`` is a prefix (the agent's batch of the graph's ``max_batch`` draws) or all False.  A scatter's
    order among repeated indices is unspecified (on a GPU without deterministic ops it varies run to run), so
    every draw outside the mask writes what draw 0 writes, at draw 0's slot.  Draws of one slot inside the mask
    hold the same transition, so their writes agree too -- unless sample-time HER relabelled them with other
    goals (then the CPU keeps the last, a GPU in fast mode any).  Before, a slot drawn both inside and outside
    the mask could keep its old weight (the CPU's last write was the unused draw's) and the GPU's fast mode
    gave different runs (RESULTS.md, issue 44)."""
    p = jnp.abs(td_error) + EPS
    current = sumtree.leaves(state.trees)[indices]
    q = jnp.where(mask & (~hp.rank_based), _weight(p, hp), current)
    new_p = jnp.where(mask, p, state.priority[indices])
    indices, q, new_p = (jnp.where(mask, x, x[..., :1]) for x in (indices, q, new_p))
    priority = state.priority.at[indices].set(new_p)
    max_priority = jnp.maximum(state.max_priority, jnp.max(jnp.where(mask, p, 0.0)))
    return State(state.ring, sumtree.set_leaves(state.trees, indices, q), priority, max_priority)


def end_episode(state: State, hp) -> State:
    """PRANK: recompute every filled slot's rank and rebuild the trees (PPROP agents unchanged)."""
    filled = jnp.arange(state.priority.shape[0]) < state.ring.size
    order = jnp.argsort(jnp.where(filled, -state.priority, jnp.inf))
    rank = jnp.zeros_like(order).at[order].set(jnp.arange(1, order.shape[0] + 1))
    q = jnp.where(filled, jnp.power(1.0 / rank, hp.per_alpha), 0.0)
    leaves = sumtree.leaves(state.trees)
    q = jnp.zeros_like(leaves).at[: q.shape[0]].set(q)
    rebuilt = sumtree.from_leaves(q)
    return state._replace(trees=jax.tree.map(lambda a, b: jnp.where(hp.rank_based, a, b), rebuilt, state.trees))


PRIORITIZED = Replay(init=init, add=add, sample=sample, update=update, end_episode=end_episode, add_many=add_many)
