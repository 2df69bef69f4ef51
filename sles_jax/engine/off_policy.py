"""An off-policy learner's loop (DQN, DDQN, DDPG, TD3, SAC: algorithms 3-5): every step the actors act,
their transitions go into the replay memory (RM) and, on a learning step, the learner (M) takes its gradient
steps on minibatches of it.

* :func:`store` -- the step's transitions into the replay memory;
* :func:`learn` -- on a learning step (after ``warmup_steps``, every ``train_every``-th): a masked
  minibatch, HER's relabelling, n-step returns (``algorithms/replay/nstep.py``), the learner's update, the
  priorities;
* :func:`guard` -- NaN isolation (:func:`sles_jax.engine.agent_state.hold`);
* :func:`end_of_episode` -- the replay's episode end: store-time HER's copies (:func:`store_hindsight`,
  ``her_store_k``), parameter noise's adapted scale (:func:`adapt_param_noise`), an adaptive memory's
  new size (:func:`resize_replay`, ``algorithms/replay/adaptive.py``);
* :func:`agent_step`, :func:`run_steps`, :func:`run_episode` and :func:`make_chunks` -- an agent's step, an
  episode's steps, a training episode and a chunk of them: on an accelerator, after the warm-up, which steps
  learn (and TD3's delay) is known at trace time, with no branch per step.

With ``pipeline`` K the same stages run on two devices at once (``engine/pipeline.py``): the actors'
(:func:`sles_jax.engine.acting.actors_step`) and the learner's (:func:`learn`, its priorities deferred).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from algorithms import exploration, param_noise
from algorithms.replay import Transition, adaptive, hindsight, nstep, uniform
from sles_jax.engine.acting import actors_step, step_split
from sles_jax.engine.agent_state import (HER_STORE_STREAM, LEARN_UPDATE, PARAM_STREAM, REPLAY_STREAM, UPDATE_STREAM,
                                         AgentState, Loop, agent_reward, hold, held, learner_action_mask, net_input,
                                         over_actors, ring_of, tree_where)
from sles_jax.engine.config import Static
from sles_jax.engine.episodes import chunk_of, episode_steps, finish_episode, start_episode


def learns(static: Static, t):
    """Whether global step ``t`` takes a gradient step: after warm-up, every ``train_every``-th step."""
    return (t >= static.warmup_steps) & ((t - static.warmup_steps) % static.train_every == 0)


def store(loop: Loop, replay_state, item: Transition, hp):
    """The step's transition into the replay memory; with E actors their E transitions (a leading axis)."""
    with jax.named_scope("replay_add"):
        if loop.static.actors == 1:
            return loop.memory.add(replay_state, item, hp)
        return loop.memory.add_many(replay_state, item, hp)


def _update(loop: Loop, agent: AgentState, replay_state, key, hp, t, phase=None):
    """One gradient step on a masked minibatch (``phase``: its phase in the learner's update period, where
    fixed at trace time: :func:`cycle`); returns what the replay's priority update needs."""
    static = loop.static
    k_sample, k_relabel = jax.random.split(key)
    with jax.named_scope("replay_sample"):
        batch, indices, weights = loop.memory.sample(replay_state, k_sample, static.max_batch, hp,
                                                     t / static.total_steps)
    batch = learner_batch(loop, agent, replay_state, batch, indices, k_relabel, hp)
    mask = jnp.arange(static.max_batch) < hp.batch_size
    with jax.named_scope("learner_update"):
        learner_state, td, loss = loop.learner.update(agent.learner, batch, weights, mask, learner_action_mask(loop, hp),
                                                      hp, jax.random.fold_in(key, LEARN_UPDATE),
                                                      **({} if phase is None else {"phase": phase}))
    return learner_state, indices, td, mask, loss


def learner_batch(loop: Loop, agent: AgentState, replay_state, batch: Transition, indices, key, hp) -> Transition:
    """Stored transitions (at ``indices``) as the learner trains on them: HER's relabelling (at sample time, or
    the goal a store-time copy shows), n-step returns, the networks' inputs."""
    static = loop.static
    relabelled, rf, ring = None, agent_reward(loop, hp), ring_of(loop, replay_state)
    if static.her_store_k:  # relabelled when stored
        batch = batch._replace(goal=hindsight.shown_goal(batch, hp, agent.discovered))
    elif static.goal_input:
        with jax.named_scope("relabel"):
            batch, relabelled = hindsight.relabel(ring, batch, indices, key, hp, agent.discovered, rf,
                                                  static.steps_per_episode, static.actors)
    if static.max_n_step > 1:
        with jax.named_scope("n_step"):
            batch = nstep.returns(ring, batch, indices, hp, static.max_n_step, static.actors, relabelled, rf)
    goal_in = batch.goal if static.goal_input else None  # relabelled: already the network's goal input
    return batch._replace(obs=net_input(batch.obs, goal_in, hp), next_obs=net_input(batch.next_obs, goal_in, hp))


def _no_update(loop: Loop, agent: AgentState, replay_state, key, hp, t):
    zeros = jnp.zeros((loop.static.max_batch,))
    return agent.learner, zeros.astype(jnp.int32), zeros, zeros.astype(jnp.bool_), jnp.float32(jnp.nan)


class Priorities(NamedTuple):
    """A learning step's sampled slots and their TD errors, a row per gradient step, for the memory to take
    later (:func:`reprioritise`; ``engine/pipeline.py``)."""

    indices: jax.Array
    td: jax.Array
    used: jax.Array  # bool: a sample of a gradient step taken (False: nothing to take)


def _gradient_step(loop: Loop, agent: AgentState, replay_state, key, hp, t, defer=False, branch=True, phase=None):
    """A learning step's gradient step and the sampled slots' priorities: ``(learner, replay, loss)``; with
    ``defer`` the memory is not touched and :class:`Priorities` take the replay's place (``phase``: as
    :func:`_update`'s).

    With ``branch`` the update is a branch taken where :func:`learns` (a step whose learning is not known at
    trace time); without, the step is known to learn.  Computing the update every step and keeping it by a
    select instead (no branch) ran 0.71-0.86x as fast on the 2-core CPU (the select passes over every learner
    array each step; RESULTS.md, issue 44).  The replay memory stays outside the branch, so its (large)
    buffers are never copied between branches."""
    if branch:
        learner_state, indices, td, used, loss = jax.lax.cond(
            learns(loop.static, t), lambda *a: _update(loop, *a), lambda *a: _no_update(loop, *a),
            agent, replay_state, key, hp, t)
    else:
        learner_state, indices, td, used, loss = _update(loop, agent, replay_state, key, hp, t, phase)
    if defer:
        return learner_state, Priorities(indices, td, used), loss
    with jax.named_scope("replay_update"):
        replay_state = loop.memory.update(replay_state, indices, td, used, hp)
    return learner_state, replay_state, loss


def learn(loop: Loop, agent: AgentState, replay_state, key, hp, t, defer=False, branch=True, phase=None):
    """``(learner state, replay state, loss)`` after global step ``t``: if :func:`learns`, ``updates_per_step``
    gradient steps (each on a fresh minibatch, then its slots' priorities); else as they were (loss NaN).
    The loss is the mean over the gradient steps taken.  With ``defer`` every gradient step samples the memory
    as it is and the result's second item is their :class:`Priorities` (``max_updates`` rows).  Without
    ``branch`` step ``t`` is known to learn, with ``phase`` where fixed (:func:`run_steps`)."""
    learner_state, held, loss = _gradient_step(loop, agent, replay_state, key, hp, t, defer, branch, phase)
    if defer:
        held = jax.tree.map(lambda x: jnp.zeros((loop.static.max_updates, *x.shape), x.dtype).at[0].set(x), held)
    if loop.static.max_updates == 1:
        return learner_state, held, loss

    def more(i, carry):
        """Gradient step ``i`` (from 1) for the agents that take that many, the others as they are."""
        learner_state, held, total = carry
        k = jax.random.fold_in(key, UPDATE_STREAM + i)
        takes = i < hp.updates_per_step
        new, out, l = _gradient_step(loop, agent._replace(learner=learner_state), replay_state if defer else held,
                                     k, hp, t, defer, branch)
        learner_state = tree_where(takes, new, learner_state)
        if defer:
            held = jax.tree.map(lambda rows, x: rows.at[i].set(x), held, out._replace(used=out.used & takes))
        else:
            held = tree_where(takes, out, held)
        return learner_state, held, total + jnp.where(takes, l, 0.0)

    learner_state, held, total = jax.lax.fori_loop(1, loop.static.max_updates, more, (learner_state, held, loss))
    return learner_state, held, total / jnp.minimum(hp.updates_per_step, loop.static.max_updates)


def reprioritise(loop: Loop, replay_state, priorities: Priorities, hp):
    """Deferred :class:`Priorities` (any leading axes: steps, gradient steps) into the memory, in order."""
    rows = jax.tree.map(lambda x: x.reshape((-1, x.shape[-1])), priorities)
    with jax.named_scope("replay_update"):
        return jax.lax.scan(lambda m, p: (loop.memory.update(m, *p, hp), None), replay_state, rows)[0]


def live_step(loop: Loop, agent: AgentState, hp, t, learning=None, phase=None):
    """One step of a live agent: the actors' step (:func:`actors_step`), their transitions stored, the
    learner's learning step.  ``learning``: whether step ``t`` learns, where known at trace time (``None``:
    :func:`learns` decides, a branch); ``phase``: the gradient step's, where fixed (:func:`cycle`)."""
    with jax.named_scope("keys"):
        key, (k_act, k_env, k_reset, k_learn) = step_split(agent.key)
    moved, items, r = actors_step(loop, agent, hp, t, k_act, k_env, k_reset)
    replay_state = store(loop, agent.replay, items, hp)
    if learning is False:
        learner_state, loss = moved.learner, jnp.float32(jnp.nan)
    else:
        learner_state, replay_state, loss = learn(loop, moved, replay_state, k_learn, hp, t, branch=learning is None,
                                                  phase=phase)
    return moved._replace(learner=learner_state, replay=replay_state, step=agent.step + 1, key=key), (r, loss)


def guard(loop: Loop, before: AgentState, after: AgentState, r, loss, t, learned=None):
    """NaN isolation (:func:`sles_jax.engine.agent_state.hold`) after step ``t``: ``(agent, reward, loss)``, the
    agent's parameters held at ``before``'s from the step its loss or parameters turn non-finite, its reward
    and loss reading NaN from then on.  ``learned``: whether step ``t`` learnt, where known at trace time
    (``None``: :func:`learns`); a step known not to learn changes no parameters and only masks."""
    if learned is False:
        frozen = before.diverged_at >= 0
        return after, jnp.where(frozen, jnp.nan, r), jnp.where(frozen, jnp.nan, loss)
    params, diverged_at = hold(before.learner.params, after.learner.params, before.diverged_at, loss, t,
                               learns(loop.static, t) if learned is None else True)
    frozen = diverged_at >= 0
    agent = after._replace(learner=after.learner._replace(params=params), diverged_at=diverged_at)
    return agent, jnp.where(frozen, jnp.nan, r), jnp.where(frozen, jnp.nan, loss)


def agent_step(loop: Loop, agent: AgentState, hp, t, learning=None, phase=None):
    """One agent's step at global step ``t``: :func:`live_step` under :func:`guard` (``learning``, ``phase``
    as there)."""
    new, (r, loss) = live_step(loop, agent, hp, t, learning, phase)
    agent, r, loss = guard(loop, agent, new, r, loss, t, learning)
    return agent, (r, loss)


def alignment(static: Static) -> int:
    """g: every training chunk after the warm-up starts g-aligned after ``warmup_steps`` (the greatest common
    divisor of the episode's length and the warm-up's), so a step's place in a run of g fixes which of the
    steps learn and each gradient step's phase (:func:`cycle`)."""
    return math.gcd(static.steps_per_episode, static.warmup_steps)


def cycle(static: Static) -> tuple[int, int]:
    """``(c, p)``: after the warm-up an episode's steps run c at a time, each step's learning fixed at trace time
    (a gradient step at every ``train_every``-th, k); with p > 1 also each gradient step's phase in the
    learner's ``update_period`` (TD3's policy delay where the graph's agents share it), c = k p.  Where c does
    not divide :func:`alignment`, p = 1 (the learner reads its phase from its counter), and where k does not
    either, c = 1 with a branch per step (:func:`learns`)."""
    g, k, p = alignment(static), static.train_every, max(static.update_period, 1)
    return (k * p, p) if g % (k * p) == 0 else (k, 1) if g % k == 0 else (1, 1)


def run_steps(loop: Loop, agent: AgentState, hp, ts, learning):
    """An episode's steps ``ts``: ``(agent, (rewards, losses))``, a row per step, as :func:`agent_step` after
    :func:`agent_step`.  ``learning``: ``None`` -- each step decides by a branch whether it learns (an episode
    of a chunk that holds warm-up steps); ``False`` -- no step learns (a chunk wholly in the warm-up); ``True``
    -- the warm-up is over: :func:`cycle`'s c steps at a time, the first of every ``train_every`` learning
    (with p > 1 the j-th gradient step of the c having phase j), the others acting only."""
    static = loop.static
    c, p = cycle(static)
    every = c // p

    def steps(agent, ts, learning):
        return jax.lax.scan(lambda a, t: agent_step(loop, a, hp, t, learning), agent, ts)

    def iteration(agent, ts):  # c steps: p times one that learns (phase j), then every - 1 that act only
        outs = []
        for j in range(p):
            agent, out = agent_step(loop, agent, hp, ts[j * every], True, j if p > 1 else None)
            out = jax.tree.map(lambda x: x[None], out)
            if every > 1:
                agent, rest = steps(agent, ts[j * every + 1:(j + 1) * every], False)
                out = jax.tree.map(lambda x, xs: jnp.concatenate([x, xs]), out, rest)
            outs.append(out)
        return agent, jax.tree.map(lambda *xs: jnp.concatenate(xs), *outs)

    if learning is True and c > 1:
        return flat(jax.lax.scan(iteration, agent, ts.reshape(-1, c)))
    if learning is True and static.train_every > 1:  # train_every does not divide the alignment
        learning = None
    return steps(agent, ts, learning)


def flat(result):
    """A scan over runs of steps' ``(carry, per-step outputs)`` with the outputs' two step axes merged."""
    carry, out = result
    return carry, jax.tree.map(lambda x: x.reshape((-1, *x.shape[2:])), out)


def store_hindsight(loop: Loop, agent: AgentState, hp) -> AgentState:
    """Store-time HER (``her_store_k``): the episode just ended written ``k`` more times with future goals
    (``hindsight.store_copies``)."""
    static = loop.static
    with jax.named_scope("her_store"):
        key = jax.random.fold_in(agent.key, HER_STORE_STREAM)
        copies = hindsight.store_copies(ring_of(loop, agent.replay), key, static.her_store_k,
                                        static.steps_per_episode, static.actors, agent_reward(loop, hp))
        return agent._replace(replay=loop.memory.add_many(agent.replay, copies, hp, aligned=False))


def adapt_param_noise(loop: Loop, agent: AgentState, hp, t):
    """Every actor's noise scale adapted at the episode's end, on replay states (``param_noise.adapt``)."""
    static = loop.static
    ring = ring_of(loop, agent.replay)
    key = jax.random.fold_in(agent.key, PARAM_STREAM)
    obs, _, _ = uniform.sample(ring, key, param_noise.PARAM_STATES)
    goal_in = hindsight.goal_input(obs.goal, hp, agent.discovered) if static.goal_input else None
    x = net_input(obs.obs, goal_in, hp)
    mask = learner_action_mask(loop, hp)
    delta = param_noise.target(hp, exploration.epsilon(hp, t), loop.actions.size, loop.actions.discrete)

    def one(state):
        noisy = param_noise.perturbed(agent.learner.params, state)
        d = param_noise.distance(loop.learner.greedy, agent.learner.params, noisy, x, mask, loop.actions.discrete)
        return param_noise.adapt(state, d, delta, hp)

    return agent._replace(param_noise=over_actors(loop, one, 0)(agent.param_noise))


def resize_replay(loop: Loop, agent: AgentState, hp) -> AgentState:
    """Adaptive replay size at an episode's end (``algorithms/replay/adaptive.py``): the TD errors of the
    ``replay_old`` oldest held transitions under the learner's current networks (its update's, whose new
    state is dropped) grow or shrink the memory."""
    static = loop.static
    with jax.named_scope("replay_resize"):
        key = jax.random.fold_in(agent.key, REPLAY_STREAM)
        indices, held = adaptive.oldest(agent.replay, static.replay_old)
        batch = learner_batch(loop, agent, agent.replay, uniform.gather(agent.replay, indices), indices,
                              jax.random.fold_in(key, 0), hp)
        _, td, _ = loop.learner.update(agent.learner, batch, jnp.ones((static.replay_old,)), held,
                                       learner_action_mask(loop, hp), hp, jax.random.fold_in(key, 1))
        return agent._replace(replay=adaptive.resize(agent.replay, td, held, hp))


def end_of_episode(loop: Loop, agent: AgentState, hp, episode) -> AgentState:
    """The replay's stages at an episode's end: store-time HER's copies, parameter noise's scale, the memory's
    own episode end, an adaptive memory's size."""
    static = loop.static
    if static.her_store_k:
        agent = store_hindsight(loop, agent, hp)
    if static.param_noise:
        agent = adapt_param_noise(loop, agent, hp, episode_steps(loop, episode)[-1])
    agent = agent._replace(replay=loop.memory.end_episode(agent.replay, hp))
    if static.replay_adapt:
        agent = resize_replay(loop, agent, hp)
    return agent


def run_episode(loop: Loop, agent: AgentState, hp, episode, learning):
    """Training episode ``episode`` (from 0) of one agent (each of its actors starting its own; ``learning`` as
    :func:`run_steps`'s), its replay's episode end, then its greedy tests if one is due."""
    agent = start_episode(loop, agent, hp, episode)
    agent, (rewards, losses) = run_steps(loop, agent, hp, episode_steps(loop, episode), learning)
    agent = end_of_episode(loop, agent, hp, episode)
    return finish_episode(loop, agent, hp, episode, rewards, losses, held(loop, agent.replay))


def make_chunks(loop: Loop, branch_free: bool):
    """``(chunk, after_warmup)``, each ``chunk(carry, hparams)`` (``episodes.chunk_of``'s).  ``chunk`` is right
    for every chunk of the run: each step decides by a branch whether it learns (:func:`learns`), except with
    ``branch_free`` and no warm-up, where it is ``after_warmup``'s program.  ``after_warmup`` (``branch_free``
    with a warm-up: an accelerator's program; else ``None``) is right for a chunk that starts after the
    warm-up (``warmup_chunks``): which steps learn known at trace time (:func:`run_steps`).  The host chooses
    between the two, not a branch in the program: XLA copies every array a conditional carries through and
    writes (the replay memory); in a sweep the runner compiles both (``fuse.fuse``)."""
    per_step = chunk_of(loop, lambda *a: run_episode(*a, learning=None))
    if not branch_free:
        return per_step, None
    after = chunk_of(loop, lambda *a: run_episode(*a, learning=True))
    return (after, None) if loop.static.warmup_steps == 0 else (per_step, after)


def warmup_chunks(static: Static) -> int:
    """The chunks from a run's start that hold warm-up steps (``after_warmup`` is right from this one on)."""
    return -(-static.warmup_steps // (static.chunk_episodes * static.steps_per_episode))
