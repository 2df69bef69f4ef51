"""DDPG (thesis algorithm 5, 2.1.7; Lillicrap et al. 2015).

Actor ``mu(s)``: ``hidden`` ReLU layers, tanh output in ``[-1, 1]^d``.
Critic ``Q(s, a)``: the state through the first hidden layer, the action
joining at the second (Lillicrap et al., sec. 7), linear output.
Per gradient step, on the agent's masked minibatch:

* critic: ``y = r + gamma (1 - terminal) Q'(s', mu'(s'))`` from the target
  networks, loss ``mean w (y - Q(s, a))^2 + l2 * sum ||W||^2`` over the
  critic's kernels (Keras-style L2, table 4.1);
* actor: ascend ``Q(s, mu(s))``, i.e. ``grad_a Q * grad_theta mu``, through
  the just-updated critic; with demonstrations in the replay memory, less
  ``bc_weight`` times the cloning loss on the demonstrations (:func:`behaviour_cloning`);
* targets: ``theta' <- (1 - tau) theta' + tau theta`` for both networks.

Actor and critic learning rates, tau, gamma and l2 are per-agent data.
"""
from __future__ import annotations

from typing import Any, NamedTuple, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from algorithms.declare import Field, nonneg
from algorithms.learner import Learner, adam_step, deterministic, masked_mean, soft_update
from algorithms.networks import MLP, dense

ALGORITHMS = ("ddpg",)
DISCRETE = False
PASSES = 16  # network passes per minibatch row of one update (memory estimate)
FIELDS = (  # the actor-critic learners' (TD3 and SAC share them)
    Field("actor_lr", 1e-3, "actor learning rate (DDPG, TD3, SAC)", check=nonneg),
    Field("critic_lr", 1e-3, "critic learning rate (DDPG, TD3, SAC)", check=nonneg),
    Field("l2", 0.0, "L2 weight decay on the critics' kernels (table 4.1: 0.001)", check=nonneg),
)


def check(cfg):
    """The action joins the critic at its second hidden layer (Lillicrap et al., sec. 7)."""
    if len(cfg.hidden) < 2:
        return f"invalid hidden {cfg.hidden!r} for {cfg.algorithm}: needs >= 2 layers (the action joins the 2nd)"
    return None


class Critic(nn.Module):
    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        x = nn.relu(dense(self.hidden[0])(obs.astype(jnp.float32)))
        x = jnp.concatenate([x, action.astype(jnp.float32)], axis=-1)
        for size in self.hidden[1:]:
            x = nn.relu(dense(size)(x))
        return dense(1)(x)[..., 0]


class State(NamedTuple):
    params: Any  # {"actor": ..., "critic": ...}
    target: Any  # target copies of both
    actor_opt: Any
    critic_opt: Any


def l2_penalty(params) -> jax.Array:
    """Sum of squared kernel weights (biases are not regularised, as in Keras)."""
    flat = jax.tree_util.tree_flatten_with_path(params)[0]
    return sum(jnp.sum(w**2) for path, w in flat if getattr(path[-1], "key", None) == "kernel")


def behaviour_cloning(action, batch, mask):
    """``||mu(s) - a_expert||^2`` over the demonstrations' steps (the expert's action before exploration noise),
    averaged over the masked rows; the actor's loss adds it times ``bc_weight`` and the minibatch's mean ``|Q|``,
    which weighs it against the critic's term as TD3+BC does (Fujimoto & Gu 2021).  No Q-filter (Nair et al. 2018 eq. 5): the actor
    maximises the critic, so the critic nearly always rates its action above the expert's and the filter
    mostly switches the cloning off (benchmarks/RESULTS.md, issue 16)."""
    return masked_mean(batch.demo * jnp.sum((action - batch.expert_action) ** 2, axis=-1), mask)


def make(hidden, action_size: int) -> Learner:
    """DDPG learner with ``hidden`` layers in both networks and a ``action_size``-dim action."""
    if len(hidden) < 2:
        raise ValueError("DDPG's critic needs at least two hidden layers (the action joins the second)")
    actor = MLP(hidden=tuple(hidden), out=action_size, tanh_output=True)
    critic = Critic(hidden=tuple(hidden))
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
        y = jax.lax.stop_gradient(batch.reward + hp.gamma * (1.0 - batch.terminal.astype(jnp.float32)) * next_q)

        def critic_loss(p):
            td = y - critic.apply(p, batch.obs, batch.action)
            return masked_mean(weights * td**2, mask) + hp.l2 * l2_penalty(p), td

        (loss, td), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.params["critic"])
        critic_params, critic_opt = adam_step(optimizer, state.params["critic"], grads, state.critic_opt,
                                              hp.critic_lr)

        def actor_loss(p):
            action = actor.apply(p, batch.obs)
            q = critic.apply(critic_params, batch.obs, action)
            loss = -masked_mean(q, mask)
            if batch.demo is None:
                return loss
            scale = jax.lax.stop_gradient(masked_mean(jnp.abs(q), mask))
            return loss + hp.bc_weight * scale * behaviour_cloning(action, batch, mask)

        grads = jax.grad(actor_loss)(state.params["actor"])
        actor_params, actor_opt = adam_step(optimizer, state.params["actor"], grads, state.actor_opt, hp.actor_lr)
        params = {"actor": actor_params, "critic": critic_params}
        return State(params, soft_update(state.target, params, hp.tau), actor_opt, critic_opt), td, loss

    return Learner(init, greedy, deterministic(greedy), update)


def acting_network(params):
    """The actor (tanh output)."""
    return params["actor"]
