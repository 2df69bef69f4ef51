"""TD3 (Fujimoto et al. 2018, algorithm 1): DDPG with twin critics, delayed actor updates and
target-policy smoothing.

Networks as DDPG's (``algorithms/ddpg.py``: tanh actor; critics with the action
joining at the second hidden layer), the two critics stacked on a leading axis.
Per gradient step, on the agent's masked minibatch:

* target action ``a' = clip(mu'(s') + clip(eps, -noise_clip, noise_clip), -1, 1)``,
  ``eps ~ N(0, target_noise^2)`` (target-policy smoothing, sec. 5.3);
* ``y = r + gamma (1 - terminal) min(Q1'(s', a'), Q2'(s', a'))`` (clipped double Q,
  sec. 4.2); with ``twin_q`` off, ``Q1'`` alone, DDPG's target;
* both critics: ``mean w (y - Qi(s, a))^2`` plus ``l2 * sum ||W||^2`` over their kernels;
* every ``policy_delay``-th step (sec. 5.2): the actor ascends ``Q1(s, mu(s))``
  through the just-updated critic, and all targets move by ``tau``.

``policy_delay``, ``target_noise``, ``noise_clip`` and ``twin_q`` are per-agent
data, so TD3 variants share one graph; ``policy_delay=1, target_noise=0,
twin_q=false`` is DDPG's update exactly (the second critic trains, unused).
Exploration: the actor-critic methods of ``algorithms/exploration.py``; the
paper's i.i.d. Gaussian noise N(0, 0.1^2) is ``ou`` with ``ou_theta=1, ou_sigma=0.1``.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from algorithms import ddpg
from algorithms.declare import Field, nonneg, positive
from algorithms.learner import Learner, adam_step, deterministic, masked_mean, soft_update, when
from algorithms.networks import MLP

ALGORITHMS = ("td3",)
DISCRETE = False
PASSES = 24  # DDPG's 16, plus the second critic's forward and backward passes and its target
FIELDS = ddpg.FIELDS + (
    Field("policy_delay", 2, "TD3: critic updates per actor and target update", check=positive),
    Field("target_noise", 0.2, "TD3: std of the target-policy smoothing noise", check=nonneg),
    Field("noise_clip", 0.5, "TD3: the smoothing noise is clipped to +-noise_clip", check=nonneg),
    Field("twin_q", True, "TD3: target from the min of both critics (false: critic 1 alone, DDPG's)"),
)
check = ddpg.check


class State(NamedTuple):
    params: Any  # {"actor": ..., "critic": two critics stacked on axis 0}
    target: Any
    actor_opt: Any
    critic_opt: Any
    updates: jax.Array  # int32, gradient steps taken (the actor moves when updates % policy_delay == 0)


class Twins(NamedTuple):
    """Two of DDPG's critics stacked on a leading axis (TD3, SAC)."""

    critic: ddpg.Critic
    init: Any  # (key, obs_example, action_size) -> stacked params
    apply: Any  # (stacked params, obs, action) -> [2, batch]
    step: Any  # (optimizer, params, opt_state, batch, y, weights, mask, hp) -> (params, opt_state, td of Q1, loss)


def twins(hidden) -> Twins:
    critic = ddpg.Critic(hidden=tuple(hidden))
    apply = jax.vmap(critic.apply, in_axes=(0, None, None))

    def init(key, obs_example, action_size):
        return jax.vmap(lambda k: critic.init(k, obs_example, jnp.zeros((action_size,))))(jax.random.split(key))

    def step(optimizer, params, opt_state, batch, y, weights, mask, hp):
        """Both critics descend ``mean w (y - Qi(s, a))^2 + l2 sum ||W||^2``."""
        def loss_fn(p):
            td = y - apply(p, batch.obs, batch.action)
            loss = sum(masked_mean(weights * td[i] ** 2, mask) for i in range(2))
            return loss + hp.l2 * ddpg.l2_penalty(p), td[0]

        (loss, td), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        params, opt_state = adam_step(optimizer, params, grads, opt_state, hp.critic_lr)
        return params, opt_state, td, loss

    return Twins(critic, init, apply, step)


def make(hidden, action_size: int) -> Learner:
    """TD3 learner with ``hidden`` layers in all networks and an ``action_size``-dim action."""
    actor = MLP(hidden=tuple(hidden), out=action_size, tanh_output=True)
    critics = twins(hidden)
    optimizer = optax.scale_by_adam()

    def init(key, obs_example, hp) -> State:
        del hp
        k_actor, k_critic = jax.random.split(key)
        twin_params = critics.init(k_critic, obs_example, action_size)
        params = {"actor": actor.init(k_actor, obs_example), "critic": twin_params}
        return State(params, params, optimizer.init(params["actor"]), optimizer.init(twin_params), jnp.int32(0))

    def greedy(params, obs, action_mask):
        del action_mask
        return actor.apply(params["actor"], obs)

    def update(state: State, batch, weights, mask, action_mask, hp, key):
        del action_mask
        noise = jnp.clip(hp.target_noise * jax.random.normal(key, batch.action.shape), -hp.noise_clip, hp.noise_clip)
        next_action = jnp.clip(actor.apply(state.target["actor"], batch.next_obs) + noise, -1.0, 1.0)
        next_q = critics.apply(state.target["critic"], batch.next_obs, next_action)
        next_q = jnp.where(hp.twin_q, jnp.min(next_q, axis=0), next_q[0])
        y = jax.lax.stop_gradient(batch.reward + hp.gamma * (1.0 - batch.terminal.astype(jnp.float32)) * next_q)
        critic_params, critic_opt, td, loss = critics.step(optimizer, state.params["critic"], state.critic_opt, batch,
                                                           y, weights, mask, hp)

        def delayed_update(x):
            """The actor's step through critic 1, then both targets (every ``policy_delay``-th update)."""
            critic_params, actor_params, actor_opt, target, obs, mask, actor_lr, tau = x
            first = jax.tree.map(lambda w: w[0], critic_params)

            def actor_loss(p):
                return -masked_mean(critics.critic.apply(first, obs, actor.apply(p, obs)), mask)

            grads = jax.grad(actor_loss)(actor_params)
            actor_params, actor_opt = adam_step(optimizer, actor_params, grads, actor_opt, actor_lr)
            params = {"actor": actor_params, "critic": critic_params}
            return actor_params, actor_opt, soft_update(target, params, tau)

        delayed = state.updates % jnp.maximum(hp.policy_delay, 1) == 0
        actor_params, actor_opt, target = when(
            delayed, delayed_update, (state.params["actor"], state.actor_opt, state.target),
            (critic_params, state.params["actor"], state.actor_opt, state.target, batch.obs, mask, hp.actor_lr, hp.tau))
        params = {"actor": actor_params, "critic": critic_params}
        return State(params, target, actor_opt, critic_opt, state.updates + 1), td, loss

    return Learner(init, greedy, deterministic(greedy), update)


def acting_network(params):
    """The actor (tanh output)."""
    return params["actor"]
