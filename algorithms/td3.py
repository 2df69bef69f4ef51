"""TD3 (Fujimoto et al. 2018, algorithm 1): DDPG with twin critics, delayed actor updates and
target-policy smoothing.

Networks (``algorithms/actor_critic.py``): a tanh actor; two critics stacked on a
leading axis, the action joining at the input (``critic_action_layer`` 0, the
paper's appendix C; DDPG's joins at the second layer).  Per gradient step, on
the agent's masked minibatch:

* target action ``a' = clip(mu'(s') + clip(eps, -noise_clip, noise_clip), -1, 1)``,
  ``eps ~ N(0, target_noise^2)`` (target-policy smoothing, sec. 5.3);
* ``y = r + gamma (1 - terminal) min(Q1'(s', a'), Q2'(s', a'))`` (clipped double Q,
  sec. 4.2); with ``twin_q`` off, ``Q1'`` alone, DDPG's target;
* both critics: ``mean w (y - Qi(s, a))^2`` plus ``l2 * sum ||W||^2`` over their kernels;
* every ``policy_delay``-th step (sec. 5.2): the actor ascends ``Q1(s, mu(s))``
  through the just-updated critic (with demonstrations, less ``bc_weight`` times
  the cloning loss: TD3+BC, Fujimoto & Gu 2021), and all targets move by ``tau``.

``policy_delay``, ``target_noise``, ``noise_clip`` and ``twin_q`` are per-agent
data, so TD3 variants share one graph; ``policy_delay=1, target_noise=0,
twin_q=false`` is DDPG's update exactly (the second critic trains, unused).  Where a graph's agents share
one ``policy_delay`` d (and take one gradient step per learning step), the engine knows each gradient step's
phase in the delay's cycle from the step alone (:data:`DERIVED` ``update_period``) and passes it to ``update``:
the actor's step is then in or out of the compiled update, not behind a branch of its own
(``engine/off_policy.py``).

Defaults (:data:`DEFAULTS`) are the paper's (appendix C, table 3; sec. 6.1):
Adam at 1e-3 for both networks, tau 5e-3, gamma 0.99, minibatch 100, hidden
400-300 ReLU, exploration N(0, 0.1^2) (``gauss``), and a purely exploratory
(uniform) policy for the first 1 000 steps (sec. 6.1), with no update during
them, as the authors' code does.  The paper's table lists 10^6 replay slots;
the engine allocates no more than a run has steps.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from algorithms import actor_critic
from algorithms.actor_critic import actor_objective
from algorithms.learner import Learner, adam_step, deterministic, discount, soft_update, when
from algorithms.networks import MLP
from sles_jax.declare import Derived, Field, nonneg, positive

ALGORITHMS = ("td3",)
DISCRETE = False
CLONES = True  # the actor's loss takes behaviour cloning of demonstrations (bc_weight): TD3+BC
PASSES = 24  # DDPG's 16, plus the second critic's forward and backward passes and its target
FIELDS = actor_critic.FIELDS + (
    Field("policy_delay", 2, "TD3: critic updates per actor and target update", check=positive),
    Field("target_noise", 0.2, "TD3: std of the target-policy smoothing noise", check=nonneg),
    Field("noise_clip", 0.5, "TD3: the smoothing noise is clipped to +-noise_clip", check=nonneg),
    Field("twin_q", True, "TD3: target from the min of both critics (false: critic 1 alone, DDPG's)"),
)


def shared_delay(configs) -> int:
    """A TD3 graph's one ``policy_delay`` where all its agents share it and take one gradient step per learning
    step (a gradient step's count is then the step's), else 0 (the delay read from the learner's counter)."""
    if configs[0].algorithm not in ALGORITHMS or any(c.updates_per_step != 1 for c in configs):
        return 0
    delays = {c.policy_delay for c in configs}
    return delays.pop() if len(delays) == 1 else 0


DERIVED = (Derived("update_period", int, shared_delay, group=True, default=0),)
DEFAULTS = {"actor_lr": 1e-3, "critic_lr": 1e-3, "tau": 5e-3, "gamma": 0.99, "batch_size": 100, "hidden": (400, 300),
            "critic_action_layer": 0, "exploration": "gauss", "gauss_sigma": 0.1, "warmup_steps": 1000,
            "random_warmup": True}
check = actor_critic.check_critic


class State(NamedTuple):
    params: Any  # {"actor": ..., "critic": two critics stacked on axis 0}
    target: Any
    actor_opt: Any
    critic_opt: Any
    updates: jax.Array  # int32, gradient steps taken (the actor moves when updates % policy_delay == 0)


def make(hidden, action_size: int, critic_action_layer: int = 0) -> Learner:
    """TD3 learner with ``hidden`` layers in all networks and an ``action_size``-dim action."""
    actor = MLP(hidden=tuple(hidden), out=action_size, tanh_output=True)
    critics = actor_critic.twins(hidden, critic_action_layer)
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

    def update(state: State, batch, weights, mask, action_mask, hp, key, phase=None):
        """One gradient step; ``phase`` (static, where the graph shares the delay): ``updates % policy_delay``,
        0 being the actor's turn."""
        del action_mask
        noise = jnp.clip(hp.target_noise * jax.random.normal(key, batch.action.shape), -hp.noise_clip, hp.noise_clip)
        next_action = jnp.clip(actor.apply(state.target["actor"], batch.next_obs) + noise, -1.0, 1.0)
        next_q = critics.apply(state.target["critic"], batch.next_obs, next_action)
        next_q = jnp.where(hp.twin_q, jnp.min(next_q, axis=0), next_q[0])
        y = jax.lax.stop_gradient(batch.reward + discount(batch, hp) * (1.0 - batch.terminal.astype(jnp.float32))
                                  * next_q)
        critic_params, critic_opt, td, loss = critics.step(optimizer, state.params["critic"], state.critic_opt, batch,
                                                           y, weights, mask, hp)

        def delayed_update(x):
            """The actor's step through critic 1, then both targets (every ``policy_delay``-th update)."""
            critic_params, actor_params, actor_opt, target, batch, mask, hp = x
            first = jax.tree.map(lambda w: w[0], critic_params)

            def actor_loss(p):
                action = actor.apply(p, batch.obs)
                return actor_objective(critics.critic.apply(first, batch.obs, action), action, batch, mask, hp)

            grads = jax.grad(actor_loss)(actor_params)
            actor_params, actor_opt = adam_step(optimizer, actor_params, grads, actor_opt, hp.actor_lr)
            params = {"actor": actor_params, "critic": critic_params}
            return actor_params, actor_opt, soft_update(target, params, hp.tau)

        keep = (state.params["actor"], state.actor_opt, state.target)
        operands = (critic_params, state.params["actor"], state.actor_opt, state.target, batch, mask, hp)
        if phase is None:
            delayed = state.updates % jnp.maximum(hp.policy_delay, 1) == 0
            actor_params, actor_opt, target = when(delayed, delayed_update, keep, operands)
        else:
            actor_params, actor_opt, target = delayed_update(operands) if phase == 0 else keep
        params = {"actor": actor_params, "critic": critic_params}
        return State(params, target, actor_opt, critic_opt, state.updates + 1), td, loss

    return Learner(init, greedy, deterministic(greedy), update)


def acting_network(params):
    """The actor (tanh output)."""
    return params["actor"]
