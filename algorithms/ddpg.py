"""DDPG (thesis algorithm 5, 2.1.7; Lillicrap et al. 2015).

Actor ``mu(s)``: ``hidden`` ReLU layers, tanh output in ``[-1, 1]^d``.
Critic ``Q(s, a)`` (``algorithms/actor_critic.py``): the state through the first
hidden layer, the action joining at the second (Lillicrap et al., sec. 7), linear output.
Per gradient step, on the agent's masked minibatch:

* critic: ``y = r + gamma (1 - terminal) Q'(s', mu'(s'))`` from the target
  networks, loss ``mean w (y - Q(s, a))^2 + l2 * sum ||W||^2`` over the
  critic's kernels (Keras-style L2, table 4.1);
* actor: ascend ``Q(s, mu(s))``, i.e. ``grad_a Q * grad_theta mu``, through
  the just-updated critic; with demonstrations in the replay memory, less
  ``bc_weight`` times the cloning loss on the demonstrations (``actor_critic.behaviour_cloning``);
* targets: ``theta' <- (1 - tau) theta' + tau theta`` for both networks.

Actor and critic learning rates, tau, gamma and l2 are per-agent data.
Defaults: the thesis's table 3.1 (the shared fields' own defaults), EGC exploration.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from algorithms import actor_critic
from algorithms.actor_critic import actor_objective
from algorithms.learner import Learner, adam_step, deterministic, discount, masked_mean, soft_update
from algorithms.networks import MLP

ALGORITHMS = ("ddpg",)
DISCRETE = False
CLONES = True  # the actor's loss takes behaviour cloning of demonstrations (bc_weight)
PASSES = 16  # network passes per minibatch row of one update (memory estimate)
FIELDS = actor_critic.FIELDS
DEFAULTS = {"exploration": "egc"}  # the rest is table 3.1 (the shared fields' own defaults)
check = actor_critic.check_critic


class State(NamedTuple):
    params: Any  # {"actor": ..., "critic": ...}
    target: Any  # target copies of both
    actor_opt: Any
    critic_opt: Any


def make(hidden, action_size: int, critic_action_layer: int = 1) -> Learner:
    """DDPG learner with ``hidden`` layers in both networks and a ``action_size``-dim action."""
    actor = MLP(hidden=tuple(hidden), out=action_size, tanh_output=True)
    critic = actor_critic.critic(hidden, critic_action_layer)
    optimizer = optax.scale_by_adam()

    def init(key, obs_example, hp) -> State:
        del hp
        k_actor, k_critic = jax.random.split(key)
        params = {"actor": actor.init(k_actor, obs_example),
                  "critic": critic.init(k_critic, obs_example, jnp.zeros((action_size,)))}
        return State(params, params, optimizer.init(params["actor"]), optimizer.init(params["critic"]))

    def greedy(params, obs, action_mask):
        del action_mask
        return actor.apply(params["actor"], obs)

    def update(state: State, batch, weights, mask, action_mask, hp, key):
        del action_mask, key
        next_q = critic.apply(state.target["critic"], batch.next_obs,
                              actor.apply(state.target["actor"], batch.next_obs))
        y = jax.lax.stop_gradient(batch.reward + discount(batch, hp) * (1.0 - batch.terminal.astype(jnp.float32))
                                  * next_q)

        def critic_loss(p):
            td = y - critic.apply(p, batch.obs, batch.action)
            return masked_mean(weights * td**2, mask) + hp.l2 * actor_critic.l2_penalty(p), td

        (loss, td), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.params["critic"])
        critic_params, critic_opt = adam_step(optimizer, state.params["critic"], grads, state.critic_opt,
                                              hp.critic_lr)

        def actor_loss(p):
            action = actor.apply(p, batch.obs)
            return actor_objective(critic.apply(critic_params, batch.obs, action), action, batch, mask, hp)

        grads = jax.grad(actor_loss)(state.params["actor"])
        actor_params, actor_opt = adam_step(optimizer, state.params["actor"], grads, state.actor_opt, hp.actor_lr)
        params = {"actor": actor_params, "critic": critic_params}
        return State(params, soft_update(state.target, params, hp.tau), actor_opt, critic_opt), td, loss

    return Learner(init, greedy, deterministic(greedy), update)


def acting_network(params):
    """The actor (tanh output)."""
    return params["actor"]
