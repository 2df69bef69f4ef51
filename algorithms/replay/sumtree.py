"""Sum and min tree over ``capacity`` leaves for prioritized replay (Schaul et al. 2015, app. B.2.1).

A ``K``-ary tree (``K = 32``) stored level by level: level 0 holds the
leaves, level ``l + 1`` one node per group of ``K`` nodes of level ``l``; each
node keeps ``(sum, min)`` of its subtree (min over positive leaves, +inf if
none).  A binary tree needs 17 levels for 75 000 slots, this one 4: every
level is one gather and one scatter per update or query, so the depth is what
costs on an accelerator.

Drift guard: a parent is always *recomputed* from its ``K`` children -- never
incremented by a delta -- so every node is exactly the float32 reduction of its
children at all times, however many updates were made (an incrementally
updated float32 tree drifts away from its leaves and can end up sampling only
zero-priority slots; Flashbax issue #52).  Descent never enters a subtree
whose sum is 0.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

K = 32


def level_sizes(capacity: int) -> list[int]:
    """Padded node counts per level, leaves first; the last level has exactly ``K`` entries."""
    sizes, n = [], capacity
    while True:
        padded = K * math.ceil(max(n, 1) / K)
        sizes.append(padded)
        if padded == K:
            return sizes
        n = padded // K


def empty(capacity: int) -> tuple:
    """Levels of ``float32[size, 2]`` = (sum, min) per node, all absent."""
    return tuple(jnp.stack([jnp.zeros((s,)), jnp.full((s,), jnp.inf)], -1) for s in level_sizes(capacity))


def _reduce(children):
    """(sum, min) of groups of K children, ``children`` shaped [..., K, 2]."""
    return jnp.stack([jnp.sum(children[..., 0], -1), jnp.min(children[..., 1], -1)], -1)


def set_leaves(trees: tuple, index: jax.Array, value: jax.Array) -> tuple:
    """Set leaves ``index`` to ``value`` (0 = absent), then recompute their ancestors from their children."""
    leaf = jnp.stack([value, jnp.where(value > 0, value, jnp.inf)], -1).astype(jnp.float32)
    levels = [trees[0].at[index].set(leaf)]
    node = index
    for level in trees[1:]:
        node = node // K
        children = levels[-1].reshape(-1, K, 2)[node]
        levels.append(level.at[node].set(_reduce(children)))
    return tuple(levels)


def from_leaves(values: jax.Array) -> tuple:
    """Both trees built from all leaf values at once (``values`` padded to the leaf level's size)."""
    levels = [jnp.stack([values, jnp.where(values > 0, values, jnp.inf)], -1).astype(jnp.float32)]
    while levels[-1].shape[0] > K:
        reduced = _reduce(levels[-1].reshape(-1, K, 2))
        pad = K * math.ceil(reduced.shape[0] / K) - reduced.shape[0]
        filler = jnp.stack([jnp.zeros((pad,)), jnp.full((pad,), jnp.inf)], -1)
        levels.append(jnp.concatenate([reduced, filler]))
    return tuple(levels)


def leaves(trees: tuple) -> jax.Array:
    return trees[0][:, 0]


def total(trees: tuple) -> jax.Array:
    return jnp.sum(trees[-1][:, 0])


def smallest(trees: tuple) -> jax.Array:
    return jnp.min(trees[-1][:, 1])


def find(trees: tuple, mass: jax.Array) -> jax.Array:
    """The leaf where the cumulative sum first exceeds ``mass`` (vectorised over ``mass``).

    Masses at or beyond the total land on the last positive leaf.
    """
    node = jnp.zeros(mass.shape, jnp.int32)
    for level in reversed(trees):
        sums = level[:, 0].reshape(-1, K)[node]  # [..., K] the children of each current node
        before = jnp.cumsum(sums, -1) - sums  # mass of the children left of each
        eligible = (sums > 0) & (before <= mass[..., None])
        child = K - 1 - jnp.argmax(eligible[..., ::-1], -1)  # the rightmost eligible child
        mass = mass - jnp.take_along_axis(before, child[..., None], -1)[..., 0]
        node = node * K + child
    return node
