"""What the actor-critic learners (DDPG, TD3, SAC) share: their fields, the critic, twin critics, L2, cloning.

Critic ``Q(s, a)``: ``hidden`` ReLU layers and a linear output; the action
joins after ``critic_action_layer`` hidden layers -- 1 in DDPG (Lillicrap et al.
2015, sec. 7: "actions were not included until the 2nd hidden layer"), 0 (the
input, concatenated with the state) in TD3 (Fujimoto et al. 2018, appendix C)
and SAC.  Twin critics (TD3's clipped double Q, SAC) are two such critics
stacked on a leading axis, trained on the same target.  L2 weight decay sums the
squared kernels, Keras-style (table 4.1).  Behaviour cloning pulls the actor
towards demonstrated actions (``algorithms/demonstrations.py``).
"""
from __future__ import annotations

from typing import Any, NamedTuple, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from algorithms.learner import adam_step, masked_mean
from algorithms.networks import dense
from sles_jax.declare import Field, nonneg

FIELDS = (
    Field("actor_lr", 1e-3, "actor learning rate (DDPG, TD3, SAC)", check=nonneg),
    Field("critic_lr", 1e-3, "critic learning rate (DDPG, TD3, SAC)", check=nonneg),
    Field("l2", 0.0, "L2 weight decay on the critics' kernels (table 4.1: 0.001)", check=nonneg),
    Field("critic_action_layer", 1, "the action joins the critic after this many hidden layers (DDPG 1, "
          "TD3/SAC 0: at the input)", static=True, check=nonneg),
)


def check_critic(cfg):
    """The action joins the critic at one of its layers (each actor-critic learner's ``check``)."""
    if cfg.critic_action_layer >= len(cfg.hidden):
        layers = ",".join(map(str, cfg.hidden))
        which = "critic_action_layer" if "critic_action_layer" not in getattr(cfg, "from_learner", ()) else "hidden"
        value = cfg.critic_action_layer if which == "critic_action_layer" else layers
        return (f"invalid {which} {value} for {cfg.algorithm}: the action joins the critic after "
                f"critic_action_layer={cfg.critic_action_layer} hidden layers, so hidden needs more than that "
                f"(hidden {layers}; --set critic_action_layer=0 joins it at the input)")
    return None


class Critic(nn.Module):
    hidden: Sequence[int]
    action_layer: int = 1  # hidden layers the state passes alone before the action joins

    @nn.compact
    def __call__(self, obs, action):
        x = obs.astype(jnp.float32)
        for i, size in enumerate(self.hidden):
            if i == self.action_layer:
                x = jnp.concatenate([x, action.astype(jnp.float32)], axis=-1)
            x = nn.relu(dense(size)(x))
        return dense(1)(x)[..., 0]


def critic(hidden, action_layer: int) -> Critic:
    if not 0 <= action_layer < len(hidden):
        raise ValueError(f"the action must join the critic at one of its {len(hidden)} hidden layers, "
                         f"not after {action_layer}")
    return Critic(hidden=tuple(hidden), action_layer=action_layer)


def l2_penalty(params) -> jax.Array:
    """Sum of squared kernel weights (biases are not regularised, as in Keras)."""
    flat = jax.tree_util.tree_flatten_with_path(params)[0]
    return sum(jnp.sum(w**2) for path, w in flat if getattr(path[-1], "key", None) == "kernel")


def behaviour_cloning(action, batch, mask):
    """``||mu(s) - a_expert||^2`` over the demonstrations' steps (the expert's action before exploration noise),
    averaged over the masked rows; an actor's loss adds it times ``bc_weight`` and the minibatch's mean ``|Q|``,
    which weighs it against the critic's term as TD3+BC does (Fujimoto & Gu 2021).  No Q-filter (Nair et al. 2018 eq. 5): the actor
    maximises the critic, so the critic nearly always rates its action above the expert's and the filter
    mostly switches the cloning off (benchmarks/RESULTS.md, issue 16)."""
    return masked_mean(batch.demo * jnp.sum((action - batch.expert_action) ** 2, axis=-1), mask)


def actor_objective(q, action, batch, mask, hp):
    """The deterministic actor's loss: ``-mean Q(s, mu(s))``, plus the cloning term with demonstrations."""
    loss = -masked_mean(q, mask)
    if batch.demo is None:
        return loss
    scale = jax.lax.stop_gradient(masked_mean(jnp.abs(q), mask))
    return loss + hp.bc_weight * scale * behaviour_cloning(action, batch, mask)


class Twins(NamedTuple):
    """Two critics stacked on a leading axis (TD3, SAC)."""

    critic: Critic
    init: Any  # (key, obs_example, action_size) -> stacked params
    apply: Any  # (stacked params, obs, action) -> [2, batch]
    step: Any  # (optimizer, params, opt_state, batch, y, weights, mask, hp) -> (params, opt_state, td of Q1, loss)


def twins(hidden, action_layer: int) -> Twins:
    critic_net = critic(hidden, action_layer)
    apply = jax.vmap(critic_net.apply, in_axes=(0, None, None))

    def init(key, obs_example, action_size):
        return jax.vmap(lambda k: critic_net.init(k, obs_example, jnp.zeros((action_size,))))(jax.random.split(key))

    def step(optimizer, params, opt_state, batch, y, weights, mask, hp):
        """Both critics descend ``mean w (y - Qi(s, a))^2 + l2 sum ||W||^2``."""
        def loss_fn(p):
            td = y - apply(p, batch.obs, batch.action)
            loss = sum(masked_mean(weights * td[i] ** 2, mask) for i in range(2))
            return loss + hp.l2 * l2_penalty(p), td[0]

        (loss, td), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        params, opt_state = adam_step(optimizer, params, grads, opt_state, hp.critic_lr)
        return params, opt_state, td, loss

    return Twins(critic_net, init, apply, step)
