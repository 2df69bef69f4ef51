"""The on-policy actor-critic pieces PPO and A2C share: a policy and a value network trained on the agent's own
rollouts (the engine's on-policy loop, ``sles_jax/engine/on_policy.py``: T steps of the agent's E actors, then one
update; no replay memory).

* **Policy.** Discrete actions: a categorical over the actor's logits (greedy: the argmax of the valid ones).
  Continuous: a tanh-squashed Gaussian, ``a = tanh(u)``, ``u ~ N(mean(s), exp(log_std)^2)`` with a
  state-independent ``log_std`` (PPO sec. 6.1), ``log pi(a|s) = log N(u) - sum log(1 - tanh(u)^2)``
  (greedy: ``tanh(mean)``); its entropy term is the Gaussian's.
* **Advantages** by GAE(lambda) (Schulman et al. 2016, eq. 16) over the rollout, with the value of every
  step's own next observation: ``delta_t = r_t + gamma (1 - terminal_t) V(s'_t) - V(s_t)``,
  ``A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}``, ``done`` where the episode ended after step t
  (terminated, truncated by the environment or by the episode window): a truncation bootstraps, a
  termination does not.  Returns ``A + V(s)``; rewards enter times ``reward_scale`` (values in the
  clip range's units where rewards are large: the rover's hybrid reward gives +100 a step on the pads).
* **Loss** (PPO eq. 9): ``-min(rho A, clip(rho, 1 -+ eps) A) + vf_coef Lv - ent_coef H``, ``rho`` the
  probability ratio to the rollout's policy, advantages normalised per minibatch (``norm_adv``), ``Lv`` the
  squared error to the returns, clipped around the rollout's values where ``clip_value`` (the PPO
  implementations' variant).  ``epochs`` passes over the rollout in ``minibatches`` random minibatches,
  gradients clipped to global norm ``max_grad_norm``, the learning rate annealed linearly to 0 over the run
  (``anneal_lr``).  One epoch of one minibatch is A2C: the ratio is 1 there, so the clipped surrogate's
  gradient is the policy gradient ``A grad log pi``.
* **Observation normalisation** (``norm_obs``, as OpenAI baselines' ``VecNormalize``): both networks see
  ``(x - mean) / sqrt(var + 1e-8)`` clipped to +-10, with the mean and variance of every observation the agent
  has trained on, merged at each update before anything else (Chan et al.'s parallel variance), so a rollout
  is learnt from with statistics that include it and the ratio starts at 1.  The clip (which keeps a feature
  that never varied, as the rover's charging flag before its first docking, from entering as 10^4) is taken
  on the raw input, ``x`` within ``mean +- 10 std``, so the rest folds exactly into the actor's first layer
  (:func:`acting_network`): the exported policy clips its inputs to those bounds and is otherwise the MLP.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from algorithms.learner import Learner, chosen
from algorithms.networks import MLP
from sles_jax.declare import Derived, Field, above_zero, nonneg, positive, unit

ROLLOUT = True  # the engine feeds this learner its rollouts, not replay minibatches
DISCRETE = None  # categorical on a discrete environment, Gaussian on a continuous one
PASSES = 6  # per rollout row and epoch: the actor and critic forward and backward, the rollout's own passes
FIELDS = (
    Field("rollout_steps", 128, "PPO/A2C: steps each actor collects per update (T)", static=True, check=positive),
    Field("epochs", 4, "PPO/A2C: passes over each rollout", static=True, check=positive),
    Field("minibatches", 4, "PPO/A2C: minibatches per epoch (must divide rollout_steps x actors)", static=True,
          check=positive),
    Field("pg_lr", 2.5e-4, "PPO/A2C: learning rate", check=nonneg),
    Field("anneal_lr", True, "PPO/A2C: anneal the learning rate linearly to 0 over the run"),
    Field("gae_lambda", 0.95, "PPO/A2C: GAE lambda (1: Monte-Carlo returns bootstrapped at the rollout's end)",
          check=unit),
    Field("clip_eps", 0.2, "PPO: the surrogate's clip range epsilon", check=nonneg),
    Field("clip_value", True, "PPO: clip the value loss around the rollout's values (by clip_eps)"),
    Field("ent_coef", 0.01, "PPO/A2C: entropy bonus coefficient", check=nonneg),
    Field("vf_coef", 0.5, "PPO/A2C: value loss coefficient", check=nonneg),
    Field("max_grad_norm", 0.5, "PPO/A2C: gradients clipped to this global norm", check=nonneg),
    Field("norm_adv", True, "PPO/A2C: normalise advantages per minibatch"),
    Field("norm_obs", False, "PPO/A2C: normalise observations by their running mean and variance"),
    Field("reward_scale", 1.0, "PPO/A2C: rewards times this before the advantages and value targets",
          check=above_zero),
)
DERIVED = (Derived("pg_updates", np.float32,  # rollouts in the run: the learning-rate annealing's horizon
                   lambda cfg: max(cfg.episodes * cfg.steps_per_episode // cfg.rollout_steps, 1)),)


def check(cfg):
    rows = cfg.rollout_steps * cfg.actors
    if rows % cfg.minibatches:
        return (f"invalid minibatches {cfg.minibatches}: must divide rollout_steps x actors "
                f"({cfg.rollout_steps} x {cfg.actors} = {rows})")
    return None


class State(NamedTuple):
    params: Any  # {"actor": ..., "critic": ..., "log_std": [d] (continuous), "obs_norm": obs_norm_init's}
    opt: Any  # of every parameter but obs_norm
    updates: jax.Array  # float32: rollouts learnt from so far (the annealing's clock)


NORM_EPS, NORM_CLIP = 1e-8, 10.0


def obs_norm_init(obs_example, on) -> dict:
    """The running statistics of the observations trained on (a dict, saved with the parameters); ``on``
    (1.0 / 0.0): whether the networks use them."""
    size = jnp.shape(obs_example)
    return {"on": jnp.float32(on), "count": jnp.float32(1e-4), "mean": jnp.zeros(size, jnp.float32),
            "var": jnp.ones(size, jnp.float32)}


def obs_norm_add(stats: dict, obs) -> dict:
    """``stats`` merged with a batch of observations (leading axes: any)."""
    x = obs.reshape((-1, stats["mean"].shape[-1])).astype(jnp.float32)
    n, mean, var = jnp.float32(x.shape[0]), x.mean(0), x.var(0)
    total = stats["count"] + n
    delta = mean - stats["mean"]
    m2 = stats["var"] * stats["count"] + var * n + delta ** 2 * stats["count"] * n / total
    return {**stats, "count": total, "mean": stats["mean"] + delta * n / total, "var": m2 / total}


def normalised(stats: dict, obs):
    """The network input: ``(obs - mean) / sqrt(var + eps)`` clipped to +-10 where ``stats["on"]``, else ``obs``."""
    low, high, scale, shift = obs_norm_affine(stats)
    return jnp.clip(obs, low, high) * scale + shift


def obs_norm_affine(stats: dict):
    """``(low, high, scale, shift)`` with ``normalised(x) = clip(x, low, high) scale + shift``."""
    on = stats["on"] > 0
    std = jnp.sqrt(stats["var"] + NORM_EPS)
    scale, shift = jnp.where(on, 1.0 / std, 1.0), jnp.where(on, -stats["mean"] / std, 0.0)
    return (jnp.where(on, stats["mean"] - NORM_CLIP * std, -jnp.inf),
            jnp.where(on, stats["mean"] + NORM_CLIP * std, jnp.inf), scale, shift)


def gae(reward, terminal, done, value, next_value, gamma, lam):
    """``(advantages, returns)`` of a rollout, every array time-major ``[T, ...]`` (see the module docstring)."""
    delta = reward + gamma * (1.0 - terminal) * next_value - value

    def back(later, x):
        d, cut = x
        adv = d + gamma * lam * (1.0 - cut) * later
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(delta[0]), (delta, done), reverse=True)
    return adv, adv + value


LOG_RATIO_LIMIT = 20.0  # |log rho| beyond this is taken as this (rho <= 4.9e8): finite where a squashed action
# saturates (tanh(u) rounds to +-1, so its log-probability comes from the clipped u) and the policy's mean runs off


def clipped_surrogate(logp, old_logp, adv, clip_eps):
    """PPO's eq. 7, to be minimised: ``-mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A))``, ``log rho`` within
    +-:data:`LOG_RATIO_LIMIT` (where the clip acts, at +-0.2 around 1, that bound never does)."""
    ratio = jnp.exp(jnp.clip(logp - old_logp, -LOG_RATIO_LIMIT, LOG_RATIO_LIMIT))
    return -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * adv))


def value_loss(value, old_value, returns, clip_eps, clip):
    """``0.5 mean (V - R)^2``; where ``clip``, the larger of that and the error of V clipped to ``old +- eps``."""
    plain = (value - returns) ** 2
    clipped = (old_value + jnp.clip(value - old_value, -clip_eps, clip_eps) - returns) ** 2
    return 0.5 * jnp.mean(jnp.where(clip, jnp.maximum(plain, clipped), plain))


class Policy(NamedTuple):
    sample: Any  # (params, obs, mask, key) -> action
    greedy: Any  # (params, obs, mask) -> action
    log_prob: Any  # (params, obs, action, mask) -> (log pi(a|s), H(pi(.|s))): one pass of the actor


def categorical(actor) -> Policy:
    """``actor(params, obs)``: the logits."""
    def logits(params, obs, mask):
        return jnp.where(mask, actor(params, obs), -1e9)

    def log_prob(params, obs, action, mask):
        logp = jax.nn.log_softmax(logits(params, obs, mask))
        return chosen(logp, action), -jnp.sum(jnp.exp(logp) * logp, axis=-1)

    return Policy(lambda p, o, m, k: jax.random.categorical(k, logits(p, o, m)),
                  lambda p, o, m: jnp.argmax(logits(p, o, m), axis=-1), log_prob)


ATANH_LIMIT = 1.0 - 1e-6  # tanh's output kept off +-1 before inverting it (|u| <= 7.25)
MEAN_LIMIT = 5.0  # the Gaussian's mean within +-5 (tanh 0.99991), so samples stay inside the invertible range


def squashed_gaussian(actor) -> Policy:
    """``actor(params, obs)``: the Gaussian's mean before the squashing, clipped to +-:data:`MEAN_LIMIT` where
    the policy samples and scores actions: a mean that ran past tanh's float32 range would score its own
    samples at the clipped ``u`` (all of them 1.0), and PPO's ratio would run off with it.  The greedy
    action is ``tanh`` of the unclipped output (beyond +-5 the two differ by < 1e-4)."""
    mean_of = lambda params, obs: jnp.clip(actor(params, obs), -MEAN_LIMIT, MEAN_LIMIT)

    def sample(params, obs, mask, key):
        mean = mean_of(params, obs)
        return jnp.tanh(mean + jnp.exp(params["log_std"]) * jax.random.normal(key, mean.shape))

    def log_prob(params, obs, action, mask):
        mean, log_std = mean_of(params, obs), params["log_std"]
        u = jnp.arctanh(jnp.clip(action, -ATANH_LIMIT, ATANH_LIMIT))
        log_normal = -0.5 * ((u - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi)
        log_det = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))  # log(1 - tanh(u)^2), stable
        entropy = jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e))  # the Gaussian's, state-independent
        return jnp.sum(log_normal - log_det, axis=-1), jnp.broadcast_to(entropy, mean.shape[:-1])

    return Policy(sample, lambda p, o, m: jnp.tanh(actor(p, o)), log_prob)


def make(hidden, action_size: int, discrete: bool, rollout_steps: int, epochs: int, minibatches: int,
         optimizer=None) -> Learner:
    """A policy-gradient learner: ``epochs`` x ``minibatches`` steps of ``optimizer`` (default Adam's scaling)
    per rollout (``update``'s batch: the rollout's transitions with leading axes ``[T, E]``)."""
    actor, critic = MLP(hidden=tuple(hidden), out=action_size), MLP(hidden=tuple(hidden), out=1)
    actor_out = lambda params, obs: actor.apply(params["actor"], normalised(params["obs_norm"], obs))
    policy = categorical(actor_out) if discrete else squashed_gaussian(actor_out)
    optimizer = optimizer or optax.scale_by_adam(eps=1e-5)
    trained = lambda params: {k: v for k, v in params.items() if k != "obs_norm"}

    def init(key, obs_example, hp) -> State:
        k_actor, k_critic = jax.random.split(key)
        params = {"actor": actor.init(k_actor, obs_example), "critic": critic.init(k_critic, obs_example)}
        if not discrete:
            params["log_std"] = jnp.zeros((action_size,), jnp.float32)
        opt = optimizer.init(params)
        return State({**params, "obs_norm": obs_norm_init(obs_example, hp.norm_obs)}, opt, jnp.float32(0))

    def value(params, obs):
        return critic.apply(params["critic"], normalised(params["obs_norm"], obs))[..., 0]

    def loss_fn(params, mb, mask, hp):
        logp, entropy = policy.log_prob(params, mb["obs"], mb["action"], mask)
        adv = mb["adv"]
        adv = jnp.where(hp.norm_adv, (adv - adv.mean()) / (adv.std() + 1e-8), adv)
        pg = clipped_surrogate(logp, mb["logp"], adv, hp.clip_eps)
        vf = value_loss(value(params, mb["obs"]), mb["value"], mb["ret"], hp.clip_eps, hp.clip_value)
        return pg + hp.vf_coef * vf - hp.ent_coef * jnp.mean(entropy)

    def update(state: State, batch, weights, mask, action_mask, hp, key):
        del weights, mask
        params = {**state.params, "obs_norm": obs_norm_add(state.params["obs_norm"], batch.obs)}
        v, v_next = value(params, batch.obs), value(params, batch.next_obs)
        old_logp, _ = policy.log_prob(params, batch.obs, batch.action, action_mask)
        adv, ret = gae(batch.reward * hp.reward_scale, batch.terminal.astype(jnp.float32), batch.done.astype(jnp.float32), v, v_next,
                       hp.gamma, hp.gae_lambda)
        rows = {"obs": batch.obs, "action": batch.action, "logp": old_logp, "value": v, "adv": adv, "ret": ret}
        rows = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), rows)
        n = rows["adv"].shape[0]
        lr = hp.pg_lr * jnp.where(hp.anneal_lr, 1.0 - state.updates / hp.pg_updates, 1.0)

        def step(carry, idx):
            weights, opt = carry
            mb = jax.tree.map(lambda x: x[idx], rows)
            loss, grads = jax.value_and_grad(
                lambda w: loss_fn({**w, "obs_norm": params["obs_norm"]}, mb, action_mask, hp))(weights)
            norm = optax.global_norm(grads)
            grads = jax.tree.map(lambda g: g * jnp.minimum(1.0, hp.max_grad_norm / (norm + 1e-6)), grads)
            updates, opt = optimizer.update(grads, opt, weights)
            return (jax.tree.map(lambda p, u: p - lr * u, weights, updates), opt), loss

        def epoch(carry, k):
            order = jax.random.permutation(k, n).reshape(minibatches, n // minibatches)
            return jax.lax.scan(step, carry, order)

        (weights, opt), losses = jax.lax.scan(epoch, (trained(params), state.opt), jax.random.split(key, epochs))
        return State({**weights, "obs_norm": params["obs_norm"]}, opt, state.updates + 1.0), adv.reshape(-1), \
            jnp.mean(losses)

    return Learner(init, policy.greedy, policy.sample, update)


def acting_network(params):
    """The actor, the observation normalisation folded into its first layer (``(x s + c) W + b = x (s W) +
    (c W + b)``) and its clip as ``input_bounds`` on the raw input: its logits' argmax, or ``tanh`` of its
    mean, is the greedy action."""
    low, high, scale, shift = obs_norm_affine(params["obs_norm"])
    layers = dict(params["actor"]["params"])
    first = layers["Dense_0"]
    layers["Dense_0"] = {"kernel": scale[:, None] * first["kernel"], "bias": first["bias"] + shift @ first["kernel"]}
    return {"params": layers, "input_bounds": (low, high)}
