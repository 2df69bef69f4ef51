"""DQN (thesis algorithm 3) and Double DQN (algorithm 4) as one learner.

Whether an agent is DQN or DDQN is *data* (``hp.double``), so both run in one
graph:

* DQN:  ``y = r + gamma * max_a' Q(s', a'; theta)`` -- the online network itself,
  no target network (algorithm 3 as printed).
* DDQN: ``a* = argmax_a' Q(s', a'; theta)``, ``y = r + gamma * Q(s', a*; theta-)``,
  and ``theta- <- (1 - tau) theta- + tau theta`` after every gradient step.

``y = r`` at terminal ``s'``.  The loss is the mean of ``w (y - Q(s, a))^2`` over
the agent's own minibatch: the replay samples ``max_batch`` slots and ``mask``
marks the first ``batch_size`` of them, so batch size is data too.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sles_jax.declare import Derived, Field, nonneg
from algorithms.learner import Learner, adam_step, chosen, deterministic, discount, masked_mean, soft_update
from algorithms.networks import MLP

ALGORITHMS = ("dqn", "ddqn")
DISCRETE = True
PASSES = 8  # network passes per minibatch row of one update (memory estimate)
FIELDS = (Field("lr", 1e-3, "Adam learning rate (DQN/DDQN)", check=nonneg),)
DEFAULTS = {"exploration": "eg"}  # the rest is table 3.1 (the shared fields' own defaults)
DERIVED = (Derived("double", np.float32, lambda cfg: cfg.algorithm == "ddqn"),)  # DDQN: 1, DQN: 0


class State(NamedTuple):
    params: Any  # online network theta
    target: Any  # target network theta- (used by DDQN only)
    opt: Any  # Adam moments


def masked_q(q: jax.Array, action_mask: jax.Array) -> jax.Array:
    """Q-values with invalid actions pushed to -inf, for argmax and max."""
    return jnp.where(action_mask, q, -jnp.inf)


def td_targets(q_next_online, q_next_target, reward, terminal, action_mask, gamma, double):
    """Bootstrapped targets ``y`` of algorithms 3 (double=0) and 4 (double=1)."""
    q_online = masked_q(q_next_online, action_mask)
    dqn_value = jnp.max(q_online, axis=-1)
    best = jnp.argmax(q_online, axis=-1)
    ddqn_value = jnp.take_along_axis(q_next_target, best[..., None], axis=-1)[..., 0]
    next_value = jnp.where(double > 0.5, ddqn_value, dqn_value)
    return reward + gamma * (1.0 - terminal.astype(jnp.float32)) * next_value


def make(hidden, num_actions: int) -> Learner:
    """DQN/DDQN learner for a Q-network with ``hidden`` layers and ``num_actions`` outputs."""
    net = MLP(hidden=tuple(hidden), out=num_actions)
    optimizer = optax.scale_by_adam()

    def init(key, obs_example, hp) -> State:
        del hp
        params = net.init(key, obs_example)
        return State(params, params, optimizer.init(params))

    def greedy(params, obs, action_mask):
        return jnp.argmax(masked_q(net.apply(params, obs), action_mask), axis=-1)

    def update(state: State, batch, weights, mask, action_mask, hp, key):
        del key
        q_next_online = net.apply(state.params, batch.next_obs)
        q_next_target = net.apply(state.target, batch.next_obs)
        y = td_targets(q_next_online, q_next_target, batch.reward, batch.terminal,
                       action_mask, discount(batch, hp), hp.double)
        y = jax.lax.stop_gradient(y)

        def loss_fn(params):
            q = net.apply(params, batch.obs)
            q_sa = chosen(q, batch.action)
            td = y - q_sa
            return masked_mean(weights * td**2, mask), td

        (loss, td), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        params, opt = adam_step(optimizer, state.params, grads, state.opt, hp.lr)
        target = soft_update(state.target, params, hp.tau)
        return State(params, target, opt), td, loss

    return Learner(init, greedy, deterministic(greedy), update)


def acting_network(params):
    """The Q-network: its greedy action is the argmax over the valid actions."""
    return params
