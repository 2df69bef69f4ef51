"""What a search does between chunks, across the agent axis: PBT's exploit/explore and successive halving.

Pure functions of the agents' recent greedy-test scores and their points in
the search space (``sles_jax.engine.space``), compiled into the search's
chunk.  Each returns an :class:`Exchange`: for every agent the agent whose
learner and exploration state it continues (itself if nothing changes),
whether it starts afresh, and its hyperparameters from now on.
:func:`apply` carries that out on the training carry.

* **PBT** (Jaderberg et al. 2017, sec. 3-4, truncation selection): the agents
  in the bottom ``quantile`` by score each copy a uniformly drawn agent of the
  top ``quantile``, then perturb the copied hyperparameters
  (:meth:`Coder.perturb`).
* **Successive halving** (Jamieson & Talwalkar 2016; Li et al. 2017): at a
  rung all but the best ``1/eta`` are replaced, either by exact copies of a
  uniformly drawn survivor, learner and hyperparameters (``copy``, the
  default), or by fresh draws from the space with freshly initialised
  learners (``fresh``).  The population size is fixed in the graph, so the
  budget of the dropped agents goes to more runs of the surviving
  configurations (successive halving's eta-fold budget for survivors) or to
  new configurations (as Hyperband's next bracket would).

In both, an agent is replaced only where its source (for fresh samples: the
worst survivor) scored strictly higher: early in a hard task every greedy
test may read the same (no success yet), and replacing on a tie would
discard a configuration on no evidence.

**The replay memory is kept on a copy**: the recipient goes on learning from
its own memory.  The learners here are off-policy (DQN/DDQN, DDPG, TD3,
SAC), so the recipient's transitions are valid data for the copied learner,
and the memory holds as many steps as the source's, so the shared warm-up
schedule still holds.  Copying it would gather every agent's memory -- the
largest part of the carried state, the one the memory pre-check is about --
across the agent axis at every exchange (twice the memory for that step, and
cross-device traffic when the agent axis is sharded); clearing it would leave
the agent sampling an empty memory, since warm-up is a schedule shared by the
graph, not per agent.  HERGD's ``discovered`` flag stays with the memory: it
records what that agent's own experience has seen.  Exploration schedules
(epsilon, OUA's ``f(t)``) run on the shared step counter, so a fresh agent
explores as much as everyone else does at that step.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sles_jax.engine.space import Coder
from sles_jax.engine.agent_state import AgentState, tree_where


class Exchange(NamedTuple):
    source: jax.Array  # int32[N]: the agent whose learner and exploration each agent continues
    fresh: jax.Array  # bool[N]: starts a fresh learner (successive halving's fresh samples)
    point: jax.Array  # float32[N, D]: each agent's hyperparameters from now on


def nothing(point: jax.Array) -> Exchange:
    n = point.shape[0]
    return Exchange(jnp.arange(n, dtype=jnp.int32), jnp.zeros((n,), jnp.bool_), point)


def finite(score: jax.Array) -> jax.Array:
    """Scores for ranking: NaN (nothing measured) is the lowest."""
    return jnp.where(jnp.isnan(score), -jnp.inf, score)


def ranks(key, score: jax.Array) -> jax.Array:
    """int32[N]: 0 for the worst agent, N - 1 for the best; NaN scores rank lowest, ties at random."""
    order = jnp.lexsort((jax.random.uniform(key, score.shape), finite(score)))
    return jnp.zeros(score.shape, jnp.int32).at[order].set(jnp.arange(score.shape[0], dtype=jnp.int32))


def _copies(key, score, rank: jax.Array, replaced: jax.Array, best: int) -> jax.Array:
    """For each replaced agent a uniformly drawn agent among the ``best`` ranked ones, kept only where
    that source scored strictly higher (a tie is no evidence that it is better); others themselves."""
    n = rank.shape[0]
    drawn = jnp.argsort(rank)[n - best + jax.random.randint(key, (n,), 0, best)]
    better = finite(score)[drawn] > finite(score)
    return jnp.where(replaced & better, drawn, jnp.arange(n)).astype(jnp.int32)


def pbt(key, score, point, coder: Coder, quantile: float, resample: float, factors: tuple) -> Exchange:
    """Truncation selection: the bottom ``quantile`` copies from the top ``quantile`` and perturbs."""
    n = score.shape[0]
    cut = max(1, int(n * quantile))
    k_rank, k_pick, k_perturb = jax.random.split(key, 3)
    rank = ranks(k_rank, score)
    source = _copies(k_pick, score, rank, rank < cut, cut)
    copied = source != jnp.arange(n)
    moved = coder.perturb(k_perturb, point[source], resample, factors)
    return Exchange(source, jnp.zeros((n,), jnp.bool_), jnp.where(copied[:, None], moved, point))


def halving(key, score, point, coder: Coder, eta: int, fresh: bool) -> Exchange:
    """A rung: all but the best ``ceil(N / eta)`` replaced, by copies of survivors or fresh samples;
    an agent that ties the survivors (its source, or the worst survivor) stays."""
    n = score.shape[0]
    keep = -(-n // eta)
    k_rank, k_pick = jax.random.split(key)
    rank = ranks(k_rank, score)
    dropped = rank < n - keep
    if fresh:
        worst_kept = jnp.min(jnp.where(dropped, jnp.inf, finite(score)))
        dropped = dropped & (finite(score) < worst_kept)
        drawn = coder.sample(k_pick, n)
        return Exchange(jnp.arange(n, dtype=jnp.int32), dropped, jnp.where(dropped[:, None], drawn, point))
    source = _copies(k_pick, score, rank, dropped, keep)
    return Exchange(source, jnp.zeros((n,), jnp.bool_), point[source])


class Inherited(NamedTuple):
    """What an exchange hands on: the learner (networks, targets, optimizer), the exploration state, the
    divergence flag (a diverged agent that copies a healthy one is healthy again) and, with ``keep_best``,
    the best-tested parameters (the policy the copy's line has reached)."""

    learner: object
    explore: object
    diverged_at: jax.Array
    best: object = None

    @classmethod
    def of(cls, agents: AgentState) -> "Inherited":
        return cls(agents.learner, agents.explore, agents.diverged_at, agents.best)


def apply(exchange: Exchange, state: Inherited, fresh: Inherited | None = None) -> Inherited:
    """Every agent's inherited state from its source, or from ``fresh`` where it starts afresh.
    Replay memory, environment, ``discovered`` and keys are not inherited: they stay each agent's own."""
    out = jax.tree.map(lambda x: x[exchange.source], state)
    if fresh is None:
        return out
    out = jax.vmap(tree_where)(exchange.fresh, fresh, out)
    return out._replace(diverged_at=jnp.where(exchange.fresh, -1, out.diverged_at))
