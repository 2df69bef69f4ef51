"""Parameter-space noise (Plappert et al. 2017; thesis ch. 5: "instead of applying noise only to the output
neurons, it is applied to the entire Q-network"): exploration method ``param``, for every learner kind.

At each training episode's start an actor draws a perturbation ``eps ~ N(0, I)``
of the shape of the learner's parameters and acts greedily with
``theta~ = theta + sigma eps`` -- the current parameters, so the learner's
updates during the episode are followed, with the episode's fixed direction of
noise.  At the episode's end ``sigma`` adapts (the paper's sec. 3, adaptive
noise scaling): over ``PARAM_STATES`` states drawn from the replay memory,
the distance ``d`` between the greedy actions of ``theta`` and ``theta~``
against its target ``delta``,

    sigma <- sigma * alpha  if d < delta,  else  sigma / alpha      (alpha = ``param_alpha``, 1.01)

* continuous actions: ``d = sqrt(mean((mu(s) - mu~(s))^2))`` in the learner's
  ``[-1, 1]`` space, ``delta = param_delta`` (the paper's DDPG: 0.2);
* discrete actions: ``d`` = the share of states whose greedy action the
  perturbation changes, ``delta = epsilon(t) (1 - 1/|A|)`` -- the share of
  non-greedy actions epsilon-greedy takes at this point of its schedule.  The
  paper matches the KL divergence of the two Q-softmaxes to
  ``-log(1 - eps + eps/|A|)``; this is the same match on the greedy actions
  the learner interface exposes (our reading).

Every leaf of the learner's parameters is perturbed (for an actor-critic the
critic's perturbation is unused: the actor alone acts); no layer
normalisation (the paper adds it to keep perturbations comparable across
layers).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sles_jax.declare import Field, above_zero, nonneg, positive

PARAM_STATES = 64  # replay states the distance is measured on
FIELDS = (
    Field("param_sigma0", 0.1, "parameter noise: the perturbation's initial std (Plappert et al. 2017)",
          check=nonneg),
    Field("param_delta", 0.2, "parameter noise: the target distance of perturbed from greedy continuous actions",
          check=above_zero),
    Field("param_alpha", 1.01, "parameter noise: sigma's adaptation factor per episode (>= 1)", check=positive),
)


class State(NamedTuple):
    key: jax.Array  # this episode's perturbation
    sigma: jax.Array  # float32: its scale


def init(key, hp) -> State:
    return State(key, jnp.float32(hp.param_sigma0))


def next_episode(state: State) -> State:
    """A fresh direction of noise for the next episode, the scale kept."""
    return state._replace(key=jax.random.split(state.key)[1])


def perturbed(params, state: State):
    """``theta + sigma eps``, ``eps`` from the episode's key (one normal draw per leaf of ``params``)."""
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(state.key, len(leaves))
    return tree.unflatten([x + state.sigma * jax.random.normal(k, x.shape, x.dtype) for x, k in zip(leaves, keys)])


def distance(greedy, params, noisy, obs, action_mask, discrete: bool) -> jax.Array:
    """``d`` of the module docstring over the states ``obs`` (a leading batch axis)."""
    a, b = greedy(params, obs, action_mask), greedy(noisy, obs, action_mask)
    if discrete:
        return jnp.mean((a != b).astype(jnp.float32))
    return jnp.sqrt(jnp.mean((a - b) ** 2))


def target(hp, eps, action_count: int, discrete: bool) -> jax.Array:
    """``delta`` of the module docstring; ``eps``: epsilon-greedy's epsilon now."""
    return eps * (1.0 - 1.0 / action_count) if discrete else hp.param_delta


def adapt(state: State, d, delta, hp) -> State:
    """Adaptive scaling: ``sigma`` up by ``alpha`` while the perturbation moves the actions less than
    ``delta``, else down."""
    return state._replace(sigma=jnp.where(d < delta, state.sigma * hp.param_alpha, state.sigma / hp.param_alpha))
