"""SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications", algorithm 1): a squashed
Gaussian actor, twin critics and an automatically tuned entropy temperature.

Actor: ``hidden`` ReLU layers, then a mean and a log-std per action dimension
(log-std clipped to [-20, 2]); ``a = tanh(u)``, ``u ~ N(mean, std^2)``, and by the
change of variables (appendix C) ``log pi(a|s) = log N(u) - sum log(1 - tanh(u)^2)``.
Critics as TD3's (``algorithms/actor_critic.py``: two critics stacked, the action
joining at the input), with a target copy moved by ``tau``; no target actor.  Per gradient step, on the
agent's masked minibatch, ``a' ~ pi(s')`` and ``a~ ~ pi(s)`` reparametrised:

* ``y = r + gamma (1 - terminal) (min_i Qi'(s', a') - alpha log pi(a'|s'))``;
* critics: ``sum_i mean w (y - Qi(s, a))^2`` plus ``l2 * sum ||W||^2``;
* actor: ``mean(alpha log pi(a~|s) - min_i Qi(s, a~))`` through the just-updated critics;
* temperature (``autotune``): ``log alpha`` descends ``-log alpha (log pi(a~|s) + H)``
  with the target entropy ``H = -entropy_scale * dim A`` (sec. 5); else alpha stays ``init_alpha``.

How the thesis's E maps onto SAC: its behaviour policy samples the squashed
Gaussian (``act``), which is its exploration, so its default exploration
method is ``none``; EGC, OU and OUA can still be laid on top of that sample,
annealed as the thesis does (``exploration=egc|ou|oua``).  The greedy policy
(tests, ``load_policy``, ``serve``, ``export``) is ``tanh(mean)``.

Defaults (:data:`DEFAULTS`) are the paper's (appendix D, table 1): Adam at 3e-4
for actor, critics and temperature, tau 5e-3, gamma 0.99, minibatch 256, two
hidden layers of 256 ReLU units, target entropy ``-dim A``.  The paper states no
start steps; the first 1 000 steps act uniformly at random before any update,
as TD3's paper does (sec. 6.1) and SAC's common implementations (Spinning Up,
Stable-Baselines3) do.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from algorithms import actor_critic
from algorithms.learner import Learner, adam_step, discount, masked_mean, soft_update
from algorithms.networks import MLP
from sles_jax.declare import Field, above_zero, nonneg

ALGORITHMS = ("sac",)
DISCRETE = False
PASSES = 28  # TD3's passes, the actor's sampling on s and s', and the reparametrised actor loss
FIELDS = actor_critic.FIELDS + (
    Field("alpha_lr", 3e-4, "SAC: learning rate of the entropy temperature", check=nonneg),
    Field("init_alpha", 1.0, "SAC: entropy temperature at the start", check=above_zero),
    Field("entropy_scale", 1.0, "SAC: target entropy = -entropy_scale x action dimensions"),
    Field("autotune", True, "SAC: learn the temperature (false: alpha stays init_alpha)"),
)
DEFAULTS = {"actor_lr": 3e-4, "critic_lr": 3e-4, "tau": 5e-3, "gamma": 0.99, "batch_size": 256,
            "hidden": (256, 256), "critic_action_layer": 0, "exploration": "none", "warmup_steps": 1000,
            "random_warmup": True}
check = actor_critic.check_critic
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class State(NamedTuple):
    params: Any  # {"actor": ..., "critic": two critics stacked on axis 0}
    target: Any  # {"critic": ...}
    actor_opt: Any
    critic_opt: Any
    log_alpha: jax.Array
    alpha_opt: Any


def squashed_gaussian(out: jax.Array, key: jax.Array):
    """``(a, log pi(a|s))`` from the actor's output ``[..., 2d]`` = (mean, log-std), ``a = tanh(u)``."""
    mean, log_std = jnp.split(out, 2, axis=-1)
    std = jnp.exp(jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX))
    eps = jax.random.normal(key, mean.shape)
    u = mean + std * eps
    log_normal = -0.5 * eps**2 - jnp.log(std) - 0.5 * jnp.log(2 * jnp.pi)
    # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), stable for large |u|
    log_det = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum(log_normal - log_det, axis=-1)


def make(hidden, action_size: int, critic_action_layer: int = 0) -> Learner:
    """SAC learner with ``hidden`` layers in all networks and an ``action_size``-dim action."""
    actor = MLP(hidden=tuple(hidden), out=2 * action_size)
    critics = actor_critic.twins(hidden, critic_action_layer)
    optimizer = optax.scale_by_adam()

    def init(key, obs_example, hp) -> State:
        k_actor, k_critic = jax.random.split(key)
        twins = critics.init(k_critic, obs_example, action_size)
        params = {"actor": actor.init(k_actor, obs_example), "critic": twins}
        log_alpha = jnp.log(jnp.asarray(hp.init_alpha, jnp.float32))
        return State(params, {"critic": twins}, optimizer.init(params["actor"]), optimizer.init(twins), log_alpha,
                     optimizer.init(log_alpha))

    def greedy(params, obs, action_mask):
        del action_mask
        return jnp.tanh(jnp.split(actor.apply(params["actor"], obs), 2, axis=-1)[0])

    def act(params, obs, action_mask, key):
        del action_mask
        return squashed_gaussian(actor.apply(params["actor"], obs), key)[0]

    def update(state: State, batch, weights, mask, action_mask, hp, key):
        del action_mask
        k_next, k_now = jax.random.split(key)
        alpha = jnp.exp(state.log_alpha)
        next_action, next_logp = squashed_gaussian(actor.apply(state.params["actor"], batch.next_obs), k_next)
        next_q = jnp.min(critics.apply(state.target["critic"], batch.next_obs, next_action), axis=0) - alpha * next_logp
        y = jax.lax.stop_gradient(batch.reward + discount(batch, hp) * (1.0 - batch.terminal.astype(jnp.float32))
                                  * next_q)
        critic_params, critic_opt, td, loss = critics.step(optimizer, state.params["critic"], state.critic_opt, batch,
                                                           y, weights, mask, hp)

        def actor_loss(p):
            action, logp = squashed_gaussian(actor.apply(p, batch.obs), k_now)
            q = jnp.min(critics.apply(critic_params, batch.obs, action), axis=0)
            return masked_mean(alpha * logp - q, mask), logp

        (_, logp), grads = jax.value_and_grad(actor_loss, has_aux=True)(state.params["actor"])
        actor_params, actor_opt = adam_step(optimizer, state.params["actor"], grads, state.actor_opt, hp.actor_lr)
        target_entropy = -hp.entropy_scale * action_size
        entropy_gap = jax.lax.stop_gradient(masked_mean(logp, mask) + target_entropy)
        alpha_grad = -entropy_gap  # d/d log_alpha of -log_alpha (log pi + H)
        log_alpha, alpha_opt = adam_step(optimizer, state.log_alpha, alpha_grad, state.alpha_opt, hp.alpha_lr)
        log_alpha = jnp.where(hp.autotune, log_alpha, state.log_alpha)
        params = {"actor": actor_params, "critic": critic_params}
        target = {"critic": soft_update(state.target["critic"], critic_params, hp.tau)}
        return State(params, target, actor_opt, critic_opt, log_alpha, alpha_opt), td, loss

    return Learner(init, greedy, act, update)


def acting_network(params):
    """The actor's mean head as an MLP of its own: ``tanh`` of it is the greedy action."""
    net = jax.tree.map(lambda x: x, params["actor"])
    layers = net["params"]
    last = max(layers, key=lambda name: int(name.split("_")[1]))
    d = layers[last]["bias"].shape[-1] // 2
    layers[last] = {"kernel": layers[last]["kernel"][..., :d], "bias": layers[last]["bias"][..., :d]}
    return net
