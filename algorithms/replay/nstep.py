"""n-step returns for the off-policy learners (thesis ch. 5: "the n-step loss [VHS+17] ... should help to
propagate the Q-values"; Sutton & Barto 7.1, Rainbow's multi-step targets).

A sampled transition at step ``t`` becomes

    R = sum_{j < m} gamma^j r_{t+j},   next_obs = s_{t+m},   terminal = terminal_{t+m-1},   discount = gamma^m

and the learners bootstrap ``y = R + discount (1 - terminal) Q(next_obs)``
(``learner.discount``).  ``m = min(n, steps to the first episode end at or
after t, inclusive, steps written)``: an episode ends at a terminal state, at
the environment's own truncation and at the end of the episode window (the
stored ``done``), so no return crosses into another episode; after a
truncation the value of ``s_{t+m}`` is bootstrapped as usual.  ``n`` is
``hp.n_step``, per-agent data below the graph's static ``max_n_step``.

The window is read from the ring when a sample is drawn: the same actor's
next steps are every ``E``-th slot (as HER's future, ``hindsight.py``).  A
sample HER relabels has every reward of its window recomputed for its new
goal; PPROP's priorities come from the n-step TD errors (Ape-X).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sles_jax.declare import Derived, Field, positive
from algorithms.replay import uniform

FIELDS = (Field("n_step", 1, "n-step returns: rewards of up to n steps summed before bootstrapping (1: the "
                "thesis's one-step targets)", dtype=np.int32, check=positive),)
DERIVED = (Derived("max_n_step", int, lambda configs: max(c.n_step for c in configs), group=True, default=1),)


def returns(ring: uniform.State, batch, indices, hp, max_n: int, actors: int = 1, relabelled=None, reward_fn=None):
    """``batch`` (its slots ``indices``) as n-step samples: reward ``R``, ``next_obs``, ``terminal`` and
    ``discount`` as in the module docstring.  With ``relabelled`` (a bool per sample), those samples' window
    rewards are ``reward_fn(obs, action, next_obs, goal)`` for the sample's goal ``batch.goal``."""
    capacity = uniform.capacity_of(ring)
    j = jnp.arange(1, max_n)
    slots = (indices[:, None] + actors * j[None, :]) % capacity  # [B, n - 1]: the actor's next steps
    later = jax.tree.map(lambda buf: buf[slots], ring.data)
    written_after = uniform.steps_after(ring, indices, actors)
    ended = jnp.cumsum(jnp.concatenate([batch.done[:, None], later.done[:, :-1]], axis=1), axis=1) > 0
    valid = (j[None, :] <= written_after[:, None]) & ~ended & (j[None, :] < hp.n_step)  # a prefix of j
    reward = later.reward
    if relabelled is not None:
        goal = jnp.broadcast_to(batch.goal[:, None], later.next_obs.shape[:2] + batch.goal.shape[1:])
        again = jax.vmap(jax.vmap(reward_fn))(later.obs, later.action, later.next_obs, goal)
        reward = jnp.where(relabelled[:, None], again, reward)
    powers = hp.gamma ** j.astype(jnp.float32)
    total = batch.reward + jnp.sum(jnp.where(valid, powers * reward, 0.0), axis=1)
    m = 1 + jnp.sum(valid, axis=1)  # steps summed
    last = jnp.clip(m - 2, 0, max_n - 2)  # index into ``later`` of step t + m - 1 where m > 1
    pick = lambda first, rest: jnp.where((m > 1).reshape((-1,) + (1,) * (first.ndim - 1)),  # noqa: E731
                                         jnp.take_along_axis(rest, last.reshape((-1, 1) + (1,) * (first.ndim - 1)),
                                                             axis=1)[:, 0], first)
    return batch._replace(reward=total, next_obs=pick(batch.next_obs, later.next_obs),
                          terminal=pick(batch.terminal, later.terminal),
                          discount=hp.gamma ** m.astype(jnp.float32))
