"""Hindsight experience replay: HER (thesis 2.1.9.3; Andrychowicz et al. 2017) and HERGD (thesis 3.2.1).

Goal-conditioned networks see ``state || goal``.  What an agent feeds as the
goal is data (``hp.hindsight``):

* ``none``  -- a placeholder (no goal information; the thesis's EXPR/PPROP runs);
* ``goal``  -- the environment's goal, never relabelled (the HER paper's baseline);
* ``her``   -- the goal, and relabelling with strategy *future*;
* ``hergd`` -- the placeholder until the goal is *discovered* (the first state the
  agent's reward function pays as the goal: the environment's success test),
  then as ``her``.  Relabelled virtual goals are used from the start, as the
  thesis says ("the virtual goals are inserted as defined in standard HER").

The placeholder is a vector of -1: never a bit vector, nor a (cos, sin) pair.

Relabelling happens at *sample* time by default, as in OpenAI baselines' HER: each drawn
sample is relabelled with probability ``k / (k + 1)`` (k = ``hp.her_k``, 4) with
the achieved goal of a uniformly drawn transition of the same episode at or
after it, and its reward is recomputed by the run's reward function for that
goal.  Why not at store time: the memory keeps each transition once (k + 1
times less memory), every replay draws a fresh future goal, it composes with
any memory (EXPR, PPROP: a relabelled sample keeps its slot's priority), and
for HERGD a goal discovered later applies to everything already stored.
The same episode: each slot records its step in the episode, and the ring
holds every agent's steps in order, so the future of slot ``i`` at step ``t``
is slots ``i .. i + min(T - 1 - t, written after i)``; with ``E`` actors the
ring holds each step's ``E`` transitions side by side (``uniform.add_many``),
so the same actor's future is every ``E``-th slot: ``i + E k`` for
``k = 0 .. min(T - 1 - t, written after i // E)``.

At *store* time instead (``her_store_k = k > 0``, static; the HER paper's
Algorithm 1 with strategy *future*): at every episode's end each of its
transitions is written ``k`` more times, each copy with the achieved goal of
a uniformly drawn step of the same actor at or after it and its reward
recomputed, marked ``virtual`` (its goal is shown as it is, also to a HERGD
agent that has not discovered the goal); nothing is relabelled when sampled.
Each copy holds a slot of its own -- in PPROP its own priority, which the
sample-time variant cannot give -- so the memory holds ``k + 1`` times the
transitions per episode and the run's slots grow to match.

Both draw future goals from the rest of the episode *window*: where a terminal
state restarts the task inside it (``HAS_TERMINAL`` environments), a goal may
come from after the restart (as before this choice was made explicit; the
bit-flip and pendulum have no terminal states).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from sles_jax.declare import Derived, Field, nonneg
from algorithms.replay import uniform

MODES = ("none", "goal", "her", "hergd")  # hindsight=; hp.hindsight is the index
NONE, GOAL, HER, HERGD = range(len(MODES))
PLACEHOLDER = -1.0
RELABEL_COIN, FUTURE_OFFSET = 0, 1  # fold_in(relabel key, .): whether a sample is relabelled, which future step
FIELDS = (Field("her_k", 4, "HER: relabelled goals per real one (strategy future, table 3.1)", dtype="float32",
                check=nonneg),
          Field("her_store_k", 0, "HER/HERGD at store time: k copies of each transition with future goals, written "
                "at its episode's end (HER paper alg. 1); 0: relabel when sampled, with prob. her_k / (her_k + 1)",
                static=True, check=nonneg))
DERIVED = (  # networks see obs || goal if any agent of the graph has a goal input
    Derived("goal_input", bool, lambda configs: any(c.hindsight != "none" for c in configs), group=True),
)


def goal_input(goal: jax.Array, hp, discovered) -> jax.Array:
    """The goal the networks are fed: the goal itself, or the placeholder."""
    shown = (hp.hindsight == GOAL) | (hp.hindsight == HER) | ((hp.hindsight == HERGD) & discovered)
    return jnp.where(shown, goal.astype(jnp.float32), PLACEHOLDER)


def shown_goal(batch, hp, discovered) -> jax.Array:
    """Store-time HER: the goal a sampled batch is fed -- a virtual copy's own, else as :func:`goal_input`."""
    return jnp.where(batch.virtual[:, None], batch.goal.astype(jnp.float32), goal_input(batch.goal, hp, discovered))


def future_offsets(key, room: jax.Array) -> jax.Array:
    """A uniform draw of ``0 .. room`` per entry of ``room``: how many steps on a future goal lies."""
    u = uniform.uniforms(key, room.shape[0])
    return jnp.minimum((u * (room + 1)).astype(jnp.int32), room)


def store_copies(ring: uniform.State, key, k: int, steps_per_episode: int, actors: int, reward_fn):
    """The ``k`` virtual copies of every transition of the episode the ring ended with (its last ``T E``
    slots, step-major), step ``t`` of actor ``e`` given the next observation of its step ``t + offset``
    as goal and ``reward_fn(obs, action, next_obs, goal)`` for it; a leading axis of ``k T E``."""
    n = steps_per_episode * actors
    episode = jax.tree.map(lambda buf: buf[(ring.pos - n + jnp.arange(n)) % uniform.capacity_of(ring)], ring.data)
    step = jnp.tile(jnp.arange(n) // actors, k)
    offset = future_offsets(key, steps_per_episode - 1 - step)
    source = jnp.tile(jnp.arange(n), k)
    copies = jax.tree.map(lambda x: x[source], episode)
    goal = episode.next_obs[source + offset * actors]
    reward = jax.vmap(reward_fn)(copies.obs, copies.action, copies.next_obs, goal)
    return copies._replace(goal=goal.astype(copies.goal.dtype), reward=reward,
                           virtual=jnp.ones((k * n,), jnp.bool_))


def relabel(ring: uniform.State, batch, indices, key, hp, discovered, reward_fn, steps_per_episode: int,
            actors: int = 1):
    """``(batch, relabelled)``: sampled ``batch`` with its network goals, relabelled (future) or as stored, and
    relabelled rewards recomputed; ``relabelled`` says which samples were (n-step returns recompute their
    window's rewards too).

    ``reward_fn(obs, action, next_obs, goal) -> reward`` is the agent's RF for one sample; ``actors``: the
    transitions the ring holds per step (the same actor's next step is that many slots on).
    """
    capacity = uniform.capacity_of(ring)
    coin = uniform.uniforms(jax.random.fold_in(key, RELABEL_COIN), indices.shape[0])
    relabelled = (hp.hindsight >= HER) & (coin < hp.her_k / (hp.her_k + 1.0))
    room = jnp.minimum(steps_per_episode - 1 - batch.step, uniform.steps_after(ring, indices, actors))
    offset = future_offsets(jax.random.fold_in(key, FUTURE_OFFSET), room)
    if actors > 1:
        offset = offset * actors
    future_goal = ring.data.next_obs[(indices + offset) % capacity]  # achieved goal = observation
    goal = jnp.where(relabelled[:, None], future_goal.astype(jnp.float32), goal_input(batch.goal, hp, discovered))
    new_reward = jax.vmap(reward_fn)(batch.obs, batch.action, batch.next_obs, future_goal)
    return batch._replace(goal=goal, reward=jnp.where(relabelled, new_reward, batch.reward)), relabelled
