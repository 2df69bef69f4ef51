"""What every learner (the thesis's M) shares: its interface, its common fields and the update pieces."""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from sles_jax.declare import Field, positive, unit


class Learner(NamedTuple):
    """A learner as a bundle of pure functions."""

    init: Any  # (key, obs_example, hp) -> state
    greedy: Any  # (params, obs, action_mask) -> action: the greedy policy (tests, export, serving)
    act: Any  # (params, obs, action_mask, key) -> the behaviour action exploration starts from
    update: Any  # (state, batch, weights, mask, action_mask, hp, key) -> (state, td_error, loss); a learner
    # whose module derives an ``update_period`` p > 0 for a graph also takes ``phase=`` (static, 0..p-1): the
    # gradient step's count mod p, known from the step (TD3's shared policy delay)


def deterministic(greedy):
    """``act`` of a learner whose behaviour policy is its greedy one (exploration adds the randomness)."""
    return lambda params, obs, action_mask, key: greedy(params, obs, action_mask)


FIELDS = (  # every learner's (table 3.1); a learner may declare its own defaults for them (DEFAULTS)
    Field("hidden", (64, 128), "hidden layer sizes, e.g. 64,128 (table 3.1)", static=True, type=tuple,
          check=lambda v: None if all(h >= 1 for h in v) else "every layer needs >= 1 unit"),
    Field("batch_size", 64, "minibatch size (masked inside max_batch)", check=positive),
    Field("gamma", 0.98, "discount factor", check=unit),
    Field("tau", 1e-3, "soft target update factor (DDQN, DDPG, TD3, SAC)", check=unit),
)


def masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of ``x`` over the entries where ``mask`` is true (the agent's own minibatch)."""
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


@jax.custom_vjp
def chosen(values: jax.Array, action: jax.Array) -> jax.Array:
    """``values[..., action]``: each row's entry at its integer ``action``.  Its gradient is a select, where
    ``take_along_axis``'s is a scatter, which XLA's deterministic GPU mode sorts before scattering, every
    gradient step (issue 44: the sort in PPO's minibatch step, ``../shared/gpu/hlo_ppo_det``).  The values and
    the gradient's are those of ``take_along_axis``: its forward pass is kept."""
    return jnp.take_along_axis(values, action[..., None].astype(jnp.int32), axis=-1)[..., 0]


def _chosen_forward(values, action):
    return chosen(values, action), (action, values.shape[-1])


def _chosen_backward(residual, g):
    action, n = residual
    hit = jnp.arange(n) == action[..., None].astype(jnp.int32)
    return jnp.where(hit, g[..., None], 0.0).astype(g.dtype), None


chosen.defvjp(_chosen_forward, _chosen_backward)


def discount(batch, hp):
    """The discount of each sample's bootstrapped value: ``gamma``, or ``gamma^m`` for an m-step sample
    (``algorithms/replay/nstep.py``)."""
    return hp.gamma if batch.discount is None else batch.discount


def soft_update(target, online, tau):
    """``theta- <- (1 - tau) theta- + tau theta`` (thesis 2.1.6)."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


def warm_start(state, params):
    """A learner's fresh ``state`` with ``params`` as its networks (fine-tuning, ``engine/warm.py``): its
    target networks, where it keeps them (``state.target``: all of ``params`` or some of its networks),
    copies of them; optimiser moments and counters as initialised."""
    target = getattr(state, "target", None)
    if target is None:
        return state._replace(params=params)
    if jax.tree.structure(target) == jax.tree.structure(state.params):
        return state._replace(params=params, target=params)
    return state._replace(params=params, target={name: params[name] for name in target})


def when(pred, update, keep, operands):
    """``update(operands)`` where ``pred``, else ``keep`` (a pytree shaped like ``update``'s result).

    Per agent this is ``lax.cond``.  Under ``vmap`` over agents a cond turns
    into a select that always pays for ``update``; here it becomes a cond on
    "some agent's ``pred`` holds" around that select, so an update that no
    agent takes this step (TD3's delayed actor) costs nothing.  The values are
    exactly the select's.
    """
    @jax.custom_batching.custom_vmap
    def run(pred, keep, operands):
        return jax.lax.cond(pred, update, lambda _: keep, operands)

    @run.def_vmap
    def batched(axis_size, in_batched, pred, keep, operands):
        pred_batched, keep_batched, operands_batched = in_batched
        stack = lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x)))
        keep = jax.tree.map(stack, keep, keep_batched)
        axes = jax.tree.map(lambda b: 0 if b else None, operands_batched)
        new = lambda: jax.vmap(update, in_axes=(axes,), axis_size=axis_size)(operands)
        if pred_batched:
            chosen = lambda: jax.tree.map(lambda a, b: jnp.where(pred.reshape((-1,) + (1,) * (a.ndim - 1)), a, b),
                                          new(), keep)
            out = jax.lax.cond(jnp.any(pred), chosen, lambda: keep)
        else:
            out = jax.lax.cond(pred, new, lambda: keep)
        return out, jax.tree.map(lambda _: True, out)

    return run(pred, keep, operands)


def adam_step(optimizer, params, grads, opt_state, lr):
    """One step of ``optimizer`` (Adam's scaling) with a per-agent learning rate ``lr``: data, not a constant."""
    updates, opt_state = optimizer.update(grads, opt_state, params)
    params = jax.tree.map(lambda p, u: p - lr * u, params, updates)
    return params, opt_state
