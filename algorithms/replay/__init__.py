"""Replay memories, the thesis's RM (2.1.9), each a Flashbax-style bundle of pure functions.

``init(example_transition, capacity) -> state``
``add(state, transition, hp) -> state``
``add_many(state, transitions, hp, aligned) -> state``  a step's transitions of ``E`` actors (leading axis ``E``);
                                                          ``aligned=False``: a block that may wrap (HER copies)
``sample(state, key, batch, hp, progress) -> (transitions, indices, importance_weights)``
``update(state, indices, td_error, mask, hp) -> state``  priorities of the used samples
``end_episode(state, hp) -> state``                       periodic upkeep (PRANK's re-ranking)

``progress`` is the run's fraction done (PPROP anneals beta with it).  EXPR is
``uniform.py``; PPROP and PRANK are ``prioritized.py``; HER and HERGD relabel
goals of whichever memory's samples (``hindsight.py``).  The memory an agent
uses is data within its graph's structure: a sum tree if any agent of the
graph prioritizes (EXPR is PPROP with alpha 0), else the plain ring.
"""
from __future__ import annotations

import importlib
from typing import Any, NamedTuple

import jax


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array  # the learner's action (index or [-1, 1] vector)
    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array
    goal: jax.Array = None  # the environment's goal when stored (None without goal inputs)
    step: jax.Array = None  # int32 step within its episode (HER draws future goals from the same episode)
    demo: jax.Array = None  # bool: the environment's expert drove this step (None without demonstrations)
    expert_action: jax.Array = None  # a demonstration's action before exploration noise: the cloning target
    done: jax.Array = None  # bool: the episode ended after this step (a rollout's GAE, n-step returns; else None)
    virtual: jax.Array = None  # bool: a store-time HER copy, its goal an achieved one (None unless her_store_k)
    discount: jax.Array = None  # gamma^m of an m-step sample (sampled, never stored; None: one step, hp.gamma)


class Replay(NamedTuple):
    init: Any
    add: Any
    sample: Any
    update: Any
    end_episode: Any
    add_many: Any


STRUCTURES = ("uniform", "prioritized")  # modules of this package, each naming the memories it provides (NAMES)


def structure(name: str):
    return importlib.import_module(f"algorithms.replay.{name}")


def names() -> tuple:
    """Every memory an agent can choose (``replay=``): expr, pprop, prank."""
    return tuple(n for s in STRUCTURES for n in structure(s).NAMES)


def get(prioritized: bool) -> Replay:
    """The memory structure of a graph: a sum tree if any of its agents prioritizes, else the plain ring."""
    if prioritized:
        from algorithms.replay.prioritized import PRIORITIZED

        return PRIORITIZED
    from algorithms.replay.uniform import UNIFORM

    return UNIFORM
