"""An on-policy learner's loop (PPO, A2C: a learner that declares ``ROLLOUT``): its E actors act for T steps
(``rollout_steps``), then the learner updates on that rollout, as PureJaxRL and rejax run it.

An episode of S steps runs as blocks of g = gcd(S, T) steps (:func:`block_steps`), each a ``scan`` of g acting
steps (:func:`acting_step`) whose transitions are the scan's outputs -- nothing is stored, branched on or
scattered inside a step.  A block ends on a rollout's end or inside a rollout, never across one:

* T divides S (g = T): every block is a rollout; the update and its NaN hold run after it unconditionally;
* otherwise the rollout buffer (``AgentState.replay``, ``[T, E]`` transitions) takes each block at its
  offset (one dynamic-update-slice at a step counter all agents share), and the update runs where the
  block completes the rollout: one branch per block (S divides T: one per episode), not per step.

Either way the learner updates exactly where and on what a step-by-step loop would (after every T-th global
step, on the last T steps of every actor, actor e of step s at ``[s, e]``), with the same keys.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from sles_jax.engine.acting import actors_step, step_split
from sles_jax.engine.agent_state import LEARN_UPDATE, AgentState, Loop, hold, learner_action_mask, net_input
from sles_jax.engine.episodes import episode_steps, finish_episode, start_episode


def block_steps(static) -> int:
    """g = gcd(steps_per_episode, rollout_steps): the steps of a block, between which rollouts end."""
    return math.gcd(static.steps_per_episode, static.rollout_steps)


def acting_step(loop: Loop, agent: AgentState, hp, t):
    """One step of every actor (:func:`sles_jax.engine.acting.actors_step`) at global step ``t``, the learner
    as it is: ``(agent, (transitions, reward, learn key))``."""
    with jax.named_scope("keys"):
        key, (k_act, k_env, k_reset, k_learn) = step_split(agent.key)
    moved, items, r = actors_step(loop, agent, hp, t, k_act, k_env, k_reset)
    return moved._replace(step=agent.step + 1, key=key), (items, r, k_learn)


def update(loop: Loop, agent: AgentState, key, hp):
    """The learner's update on its rollout (``agent.replay``, ``[T, E]``): ``(learner state, loss)``."""
    static = loop.static
    batch = agent.replay
    goal_in = batch.goal if static.goal_input else None
    batch = batch._replace(obs=net_input(batch.obs, goal_in, hp), next_obs=net_input(batch.next_obs, goal_in, hp))
    with jax.named_scope("learner_update"):
        learner_state, _, loss = loop.learner.update(agent.learner, batch, None, None, learner_action_mask(loop, hp),
                                                     hp, jax.random.fold_in(key, LEARN_UPDATE))
    return learner_state, loss


def learn(loop: Loop, agent: AgentState, key, hp, t):
    """The update at the rollout's last step ``t`` under the NaN hold: ``(learner, diverged_at, loss)``."""
    learner, loss = update(loop, agent, key, hp)
    params, diverged_at = hold(agent.learner.params, learner.params, agent.diverged_at, loss, t)
    return learner._replace(params=params), diverged_at, loss


def block(loop: Loop, agent: AgentState, hp, ts):
    """The g steps ``ts``, then the update if they complete a rollout: ``(agent, (reward, loss))`` per step,
    the loss NaN but where the learner updated, both NaN from the step the agent froze."""
    rollout = loop.static.rollout_steps
    before = agent.diverged_at
    agent, (items, r, keys) = jax.lax.scan(lambda a, t: acting_step(loop, a, hp, t), agent, ts)
    if loop.static.actors == 1:  # the rollout's actor axis
        items = jax.tree.map(lambda x: x[:, None], items)
    write = (lambda buf, x: x.astype(buf.dtype)) if ts.shape[0] == rollout else (
        lambda buf, x: jax.lax.dynamic_update_slice_in_dim(buf, x.astype(buf.dtype), ts[0] % rollout, 0))
    agent = agent._replace(replay=jax.tree.map(write, agent.replay, items))
    if ts.shape[0] == rollout:
        learner, diverged_at, loss = learn(loop, agent, keys[-1], hp, ts[-1])
    else:
        learner, diverged_at, loss = jax.lax.cond(
            (ts[-1] + 1) % rollout == 0, lambda a: learn(loop, a, keys[-1], hp, ts[-1]),
            lambda a: (a.learner, a.diverged_at, jnp.float32(jnp.nan)), agent)
    agent = agent._replace(learner=learner, diverged_at=diverged_at)
    frozen = jnp.zeros(ts.shape, bool).at[:-1].set(before >= 0).at[-1].set(diverged_at >= 0)
    losses = jnp.full(ts.shape, jnp.nan, jnp.float32).at[-1].set(jnp.where(diverged_at >= 0, jnp.nan, loss))
    return agent, (jnp.where(frozen.reshape(frozen.shape + (1,) * (r.ndim - 1)), jnp.nan, r), losses)


def run_episode(loop: Loop, agent: AgentState, hp, episode):
    """Training episode ``episode`` (from 0) of one agent in blocks (:func:`block`), then its greedy tests if
    one is due."""
    static = loop.static
    agent = start_episode(loop, agent, hp, episode)
    ts = episode_steps(loop, episode).reshape(-1, block_steps(static))
    agent, (rewards, losses) = jax.lax.scan(lambda a, t: block(loop, a, hp, t), agent, ts)
    held = jnp.minimum((episode + 1) * static.steps_per_episode, static.rollout_steps) * static.actors
    return finish_episode(loop, agent, hp, episode, rewards.reshape((-1, *rewards.shape[2:])), losses.reshape(-1),
                          held)
