"""An episode's frame, whatever the learner family: its start (every actor resets, draws its expert and its
parameter noise's direction), its end (the greedy tests when due, the best policy kept, the episode's
metrics), the saved policy, and the chunk: ``chunk_episodes`` episodes of every agent, vmapped.

* :func:`evaluate` -- after every ``eval_every``-th episode, ``eval_episodes`` greedy episodes inside the
  graph; with ``keep_best`` the parameters of the best test so far are kept (:func:`kept_best`) and saved
  as the run's policy (:func:`policy`).

Schedules (warm-up, evaluation) depend only on the shared step counter, so their ``lax.cond``s stay real
branches under ``vmap``.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from algorithms import demonstrations, param_noise
from sles_jax.declare import env_hook, env_step as step_result
from sles_jax.engine.agent_state import (EVAL_STREAM, AgentState, Best, Carry, Loop, actor_keys, features, goal_of,
                                         over_actors, reward, training_params, tree_where)


def start_episode(loop: Loop, agent: AgentState, hp, episode) -> AgentState:
    """Training episode ``episode``'s start: every actor resets its environment (and draws its expert and its
    parameter noise's direction)."""
    static = loop.static
    key, k_reset = jax.random.split(agent.key)
    keys = actor_keys(loop, k_reset)
    start = training_params(loop, hp)  # may differ from the tests' starts
    env_state, obs = over_actors(loop, lambda k: loop.env.reset(start, k), 0)(keys)
    no_expert = jnp.int32(-1) if static.actors == 1 else jnp.full((static.actors,), -1, jnp.int32)
    expert = over_actors(loop, lambda k: demonstrations.start(k, hp, episode), 0)(keys) if static.demos else no_expert
    agent = agent._replace(env_state=env_state, obs=obs, step=jnp.int32(0), explore=loop.explore.reset(agent.explore),
                           key=key, expert=expert)
    if static.param_noise:  # a fresh direction of noise for every actor's episode
        agent = agent._replace(param_noise=over_actors(loop, param_noise.next_episode, 0)(agent.param_noise))
    return agent


def episode_steps(loop: Loop, episode):
    """The global steps of training episode ``episode``."""
    return episode * loop.static.steps_per_episode + jnp.arange(loop.static.steps_per_episode)


def evaluate(loop: Loop, agent: AgentState, hp) -> dict:
    """Greedy episodes: ``eval_return`` (summed until a terminal state), ``eval_steps_to_success`` (steps to the
    first success, -1: none), ``eval_solved``, and where the env has ``test_stats`` each of them as
    ``eval_<name>``, its mean over the episode's steps until a terminal state, and ``eval_steps``, how many."""
    static, env, actions = loop.static, loop.env, loop.actions
    params = env.params_from(static, hp)
    mask = actions.mask(params)
    test_stats = env_hook(env, "test_stats")

    def episode(key):
        k_reset, key = jax.random.split(key)
        start, obs = env.reset(params, k_reset)

        def one(c, x):
            env_state, obs, done, ret, first, sums = c
            i, k = x
            goal = env_hook(env, "goal")(params, env_state)
            inputs = features(loop, obs, goal_of(loop, params, env_state), hp, agent.discovered)
            action = actions.to_env(loop.learner.greedy(agent.learner.params, inputs, mask), params)
            out = step_result(env.step(params, env_state, action, k))
            r = reward(loop, hp, params, obs, action, out.obs, goal, out.reward)
            ret = ret + jnp.where(done, 0.0, r)
            hit = ~done & (first < 0) & env_hook(env, "success")(params, out.obs, goal)
            first = jnp.where(hit, i + 1, first)
            if test_stats is not None:  # (steps counted, sums)
                now = test_stats(params, start, env_state, out.state, out.obs)
                sums = (sums[0] + ~done, {k: sums[1][k] + jnp.where(done, 0.0, v) for k, v in now.items()})
            ended = out.terminated if out.truncated is None else out.terminated | out.truncated
            return (out.state, out.obs, done | ended, ret, first, sums), None

        steps = static.steps_per_episode
        xs = (jnp.arange(steps), jax.random.split(key, steps))
        sums = None if test_stats is None else (jnp.int32(0), jax.tree.map(
            lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(test_stats, params, start, start, start, obs)))
        init = (start, obs, jnp.bool_(False), jnp.float32(0), jnp.int32(-1), sums)
        (_, _, _, ret, first, sums), _ = jax.lax.scan(one, init, xs)
        out = {"eval_return": ret, "eval_steps_to_success": first,
               "eval_solved": env_hook(env, "solved")(params, first)}
        if sums is None:
            return out
        return out | {f"eval_{k}": v / sums[0] for k, v in sums[1].items()} | {"eval_steps": sums[0]}

    keys = jax.random.split(jax.random.fold_in(agent.key, EVAL_STREAM), static.eval_episodes)
    return jax.vmap(episode)(keys)


def _no_evaluation(loop: Loop, agent: AgentState, hp) -> dict:
    """What an episode without tests reports in their place: NaN returns and statistics, no success."""
    def skipped(s):
        fill = jnp.nan if jnp.issubdtype(s.dtype, jnp.floating) else (False if s.dtype == jnp.bool_ else -1)
        return jnp.full(s.shape, fill, s.dtype)

    return jax.tree.map(skipped, jax.eval_shape(lambda a, h: evaluate(loop, a, h), agent, hp))


def kept_best(agent: AgentState, hp, evaluated, eval_return) -> AgentState:
    """``keep_best``: the parameters just tested become the kept ones where their mean test return (over the
    finite episodes, as ``summary.csv``'s ``best_return``) beats every earlier test's (strictly: ties keep the
    earlier policy; NaN never wins)."""
    score = jnp.nanmean(eval_return)
    better = hp.keep_best & evaluated & (score > agent.best.score)
    return agent._replace(best=tree_where(better, Best(agent.learner.params, score, agent.discovered), agent.best))


def finish_episode(loop: Loop, agent: AgentState, hp, episode, rewards, losses, replay_held):
    """After an episode's steps (``rewards``, ``losses``: per step) and its family's episode-end stages: the
    greedy tests if due, the best policy kept, and the episode's metrics (``replay_held``: the transitions
    the agent's memory holds)."""
    static = loop.static
    do_eval = (episode + 1) % static.eval_every == 0
    with jax.named_scope("eval"):
        tests = jax.lax.cond(do_eval, lambda a, h: evaluate(loop, a, h), lambda a, h: _no_evaluation(loop, a, h),
                             agent, hp)
    if static.keeps_best:
        agent = kept_best(agent, hp, do_eval, tests["eval_return"])
    metrics = {
        "train_return": rewards.sum() if static.actors == 1 else rewards.sum(0).mean(),  # an actor's episode
        "loss": jnp.nanmean(losses),
        **tests,
        "diverged": agent.diverged_at >= 0,
        "demo": agent.expert >= 0,  # the env's expert drove this episode
        "replay_held": replay_held,
    }
    return agent, metrics


class Policy(NamedTuple):
    """What a run saves as an agent's policy: its network parameters and whether it acts on the discovered goal."""

    params: Any
    discovered: jax.Array


def policy(agents: AgentState) -> Policy:
    """Every agent's saved policy: the learner's, or its best test's where it keeps that (an agent that keeps
    it but was never tested keeps its last)."""
    last = Policy(agents.learner.params, agents.discovered)
    if agents.best is None:
        return last
    kept = Policy(agents.best.params, agents.best.discovered)
    return jax.vmap(tree_where)(jnp.isfinite(agents.best.score), kept, last)


def as_saved(agents: AgentState) -> AgentState:
    """``agents`` acting with their saved policies (:func:`policy`), as a search re-tests them."""
    saved = policy(agents)
    return agents._replace(learner=agents.learner._replace(params=saved.params), discovered=saved.discovered)


def chunk_of(loop: Loop, episode_fn):
    """``chunk(carry, hparams)``: ``chunk_episodes`` training episodes of every agent (vmapped), each
    ``episode_fn(loop, agent, hp, episode)`` -> ``(agent, metrics)``."""
    def chunk(carry: Carry, hparams):
        def one_episode(carry: Carry, _):
            agents, metrics = jax.vmap(lambda a, hp: episode_fn(loop, a, hp, carry.episode))(carry.agents, hparams)
            return Carry(agents, carry.episode + 1), metrics

        return jax.lax.scan(one_episode, carry, None, length=loop.static.chunk_episodes)
    return chunk
