"""Acting: every actor of an agent acts through the learner (or an expert, or the warm-up's uniform draw),
explores (E), steps its environment and rewards itself (RF, thesis 3.1); a terminal state restarts the task.

* :func:`act` -- the learner's behaviour action; an expert's instead in a demonstration
  episode (``algorithms/demonstrations.py``); the exploration method on top (E); a uniform draw in the
  warm-up with ``random_warmup``;
* :func:`env_step` -- the environment's step and the agent's reward from what it senses, and whether the
  goal was reached (HERGD);
* :func:`transition` -- what the agent's memory keeps of the step;
* :func:`restart` -- a terminal state restarts the task inside the episode window;
* :func:`actors_step` -- all of it for an agent's E actors at once (``static.actors``; with one there is no
  actor axis), Ape-X's ladder of exploration where ``actor_noise_alpha`` asks for it.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from algorithms import demonstrations, exploration, param_noise
from algorithms.replay import Transition
from sles_jax.declare import env_hook, env_step as step_result
from sles_jax.engine.agent_state import (ACT_EXPERT, ACT_LEARNER, ACT_WARMUP, STEP_KEYS, Actor, AgentState, Loop,
                                         actor_hparams, actor_keys, actor_of, features, goal_of, over_actors, reward,
                                         stores_done, training_params, tree_where, virtual)


class Acted(NamedTuple):
    action: jax.Array  # what the actor executes, in the learner's action space
    behaviour: jax.Array  # before exploration: the learner's action, or the expert's in a demonstration
    explore: Any  # the exploration state after this step
    expert: jax.Array  # the expert's memory after this step (-1: the learner drives)


def act(loop: Loop, params, actor: Actor, discovered, hp, t, key) -> Acted:
    """The action an actor executes at global step ``t`` (thesis eq. 2.20-3.2 on the learner's action);
    ``params``: the learner's."""
    static, actions = loop.static, loop.actions
    env_params = loop.env.params_from(static, hp)
    mask = actions.mask(env_params)
    x = features(loop, actor.obs, goal_of(loop, env_params, actor.env_state), hp, discovered)
    behaviour = loop.learner.act(acting_params(loop, params, actor, hp), x, mask, jax.random.fold_in(key, ACT_LEARNER))
    expert = actor.expert
    if static.demos:  # a demonstration episode: the env's expert acts instead (algorithms/demonstrations.py)
        behaviour, expert = demonstrations.act(loop.env, actions, env_params, expert, actor.env_state, actor.obs,
                                               behaviour, jax.random.fold_in(key, ACT_EXPERT))
    action, explore_state = loop.explore.act(actor.explore, key, behaviour, mask, hp, t)
    if static.warmup_random:  # TD3's and SAC's start steps: uniform actions until learning starts (a select)
        uniform = exploration.uniform_action(jax.random.fold_in(key, ACT_WARMUP), action, mask)
        action = jnp.where((t < static.warmup_steps) & hp.random_warmup & (actor.expert < 0), uniform, action)
    return Acted(action, behaviour, explore_state, expert)


def acting_params(loop: Loop, params, actor: Actor, hp):
    """The parameters an actor acts with: perturbed (``algorithms/param_noise.py``) where its agent explores
    in parameter space, else the learner's."""
    if not loop.static.param_noise:
        return params
    uses = hp.exploration == loop.explore.names.index("param")
    return tree_where(uses, param_noise.perturbed(params, actor.param_noise), params)


class Stepped(NamedTuple):
    env_state: Any
    next_obs: jax.Array
    terminal: jax.Array  # bool: the task ended in this step (not a time limit): nothing to bootstrap from
    reward: jax.Array  # the agent's reward (RF) for this step
    reached: jax.Array  # bool: the step reached the environment's goal (HERGD's discovery)
    truncated: Any = None  # bool: a limit of the environment's own cut the episode here (bootstrapped through)


def env_step(loop: Loop, actor: Actor, hp, action, key) -> Stepped:
    """The environment executes ``action``; the agent rewards itself from what it senses (thesis 3.1), or takes
    the environment's own reward where its reward function says so."""
    env = loop.env
    params = env.params_from(loop.static, hp)
    env_action = loop.actions.to_env(action, params)
    out = step_result(env.step(params, actor.env_state, env_action, key))
    goal = env_hook(env, "goal")(params, actor.env_state)
    r = reward(loop, hp, params, actor.obs, env_action, out.obs, goal, out.reward)
    return Stepped(out.state, out.obs, out.terminated, r, env_hook(env, "success")(params, out.obs, goal),
                   out.truncated)


def transition(loop: Loop, actor: Actor, step, hp, acted: Acted, stepped: Stepped) -> Transition:
    """What the replay memory keeps of an actor's step (with goal inputs the goal; in demonstrations the
    expert's action); ``step``: the step within the episode."""
    goal = goal_of(loop, loop.env.params_from(loop.static, hp), actor.env_state)
    dtype = loop.actions.dtype
    static = loop.static
    demo = (actor.expert >= 0, acted.behaviour.astype(dtype)) if static.demos else (None, None)
    done = None
    if stores_done(static):  # GAE and n-step returns cut here: the next stored step starts another episode
        done = stepped.terminal | (step == static.steps_per_episode - 1)
        done = done if stepped.truncated is None else done | stepped.truncated
    return Transition(actor.obs, acted.action.astype(dtype), stepped.reward, stepped.next_obs, stepped.terminal,
                      goal, step, *demo, done, virtual(static))


def restart(loop: Loop, hp, stepped: Stepped, expert, key):
    """``(env state, observation, expert memory)`` to go on from: a terminal state, or a truncation of the
    environment's own, restarts the task inside the fixed-length episode window (an expert driving the episode
    starts over)."""
    if not loop.env.HAS_TERMINAL:
        return stepped.env_state, stepped.next_obs, expert
    done = stepped.terminal if stepped.truncated is None else stepped.terminal | stepped.truncated
    reset_state, reset_obs = loop.env.reset(training_params(loop, hp), key)
    return (tree_where(done, reset_state, stepped.env_state), jnp.where(done, reset_obs, stepped.next_obs),
            jnp.where(done & (expert >= 0), 0, expert))


def actors_step(loop: Loop, agent: AgentState, hp, t, k_act, k_env, k_reset):
    """Every actor acts through the learner's parameters, steps its environment and rewards itself; terminal
    states restart.  ``(agent, transitions, reward)``: the agent's actors moved on and ``discovered`` updated
    (its learner, replay memory, step and key as they were)."""
    actor = actor_of(agent)
    with jax.named_scope("act"):
        each_hp, hp_axis = actor_hparams(loop, hp)
        acted = over_actors(loop, lambda a, h, k: act(loop, agent.learner.params, a, agent.discovered, h, t, k),
                            (0, hp_axis, 0))(actor, each_hp, actor_keys(loop, k_act))
    with jax.named_scope("env"):
        stepped = over_actors(loop, lambda a, u, k: env_step(loop, a, hp, u, k), (0, 0, 0))(
            actor, acted.action, actor_keys(loop, k_env))
        discovered = agent.discovered | (stepped.reached if loop.static.actors == 1 else jnp.any(stepped.reached))
    items = over_actors(loop, lambda a, x, y: transition(loop, a, agent.step, hp, x, y), (0, 0, 0))(
        actor, acted, stepped)
    env_state, obs, expert = over_actors(loop, lambda y, e, k: restart(loop, hp, y, e, k), (0, 0, 0))(
        stepped, acted.expert, actor_keys(loop, k_reset))
    moved = agent._replace(explore=acted.explore, env_state=env_state, obs=obs, discovered=discovered, expert=expert)
    return moved, items, stepped.reward


def step_split(key):
    """A step's split of the agent's key: ``(the agent's next key, (act, env, reset, learn keys))``."""
    key, *stages = jax.random.split(key, len(STEP_KEYS))
    return key, tuple(stages)
