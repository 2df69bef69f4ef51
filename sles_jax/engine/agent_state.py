"""An agent of the training graph: its state types, the graph's :class:`Loop` (static config and components),
the networks' inputs and the agent's reward, and a fresh agent (:func:`init_agent`).

The loop itself is in rooms of its own, each a set of pure stages over these types: acting
(``engine/acting.py``), an off-policy learner's step and episode (``engine/off_policy.py``), an on-policy
learner's rollouts (``engine/on_policy.py``), an episode's start, tests and metrics (``engine/episodes.py``);
``engine/train.py`` chooses the family's loop and compiles it.

Random streams: a step splits the agent's key into :data:`STEP_KEYS` and draws from those through the named
streams below (with E actors, each stage key is split once more, one per actor); the same seed gives the
same run.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from algorithms import actions as actions_lib, exploration, networks, param_noise, replay as replay_lib
from algorithms.replay import Transition, adaptive, hindsight
from sles_jax.declare import env_hook, own_reward
from sles_jax.engine.codegen import compile_all
from sles_jax.engine.config import Static

STEP_KEYS = ("carry", "act", "env", "reset", "learn")  # jax.random.split(agent.key, 5), in this order
ACT_LEARNER, ACT_EXPERT, ACT_WARMUP = 1, 2, 3  # fold_in(act key, .): the learner's own sampling, the expert's, warm-up
LEARN_UPDATE = 2  # fold_in(learn key, .): the learner's update (its sampling: split(learn key) -> sample, relabel)
UPDATE_STREAM = 0x0B5  # fold_in(learn key, UPDATE_STREAM + i): the i-th extra gradient step of a learning step
LADDER_BASE = 0.4  # Ape-X's epsilon base: actor i explores with 0.4^(alpha i / (E - 1)) of the schedule's noise
EVAL_STREAM = 1  # fold_in(agent key, .): the greedy test episodes
HER_STORE_STREAM = 2  # fold_in(agent key after an episode, .): the store-time HER copies' future steps
PARAM_STREAM = 3  # fold_in(agent key after an episode, .): the states parameter noise is measured on; at init, its key
REPLAY_STREAM = 4  # fold_in(agent key after an episode, .): adaptive replay's TD errors of the oldest (HER, SAC)


class AgentState(NamedTuple):
    learner: Any
    replay: Any  # the replay memory's state; an on-policy learner's rollout buffer ([T, E] transitions)
    explore: Any  # per actor
    env_state: Any  # per actor
    obs: jax.Array  # per actor
    step: jax.Array  # int32 step within the episode
    discovered: jax.Array  # bool: the environment's goal has been reached once (HERGD)
    diverged_at: jax.Array  # int32 global step at which the agent went non-finite and froze; -1 if never
    key: jax.Array
    expert: jax.Array  # per actor, int32: the env expert's memory while it drives the episode, else -1
    param_noise: Any = None  # per actor: algorithms/param_noise.State where the graph explores in parameter space
    best: Any = None  # Best: the parameters of the best evaluation so far, where the graph keeps them (keep_best)


class Best(NamedTuple):
    """``keep_best``: the learner's parameters at its best evaluation so far, that evaluation's mean return and
    whether the goal was discovered by then (HERGD's goal input: what the kept policy was tested with)."""

    params: Any
    score: jax.Array  # float32; -inf before the first evaluation
    discovered: jax.Array


class Actor(NamedTuple):
    """One actor's part of an agent (with E actors, each field has a leading actor axis in ``AgentState``)."""

    explore: Any
    env_state: Any
    obs: jax.Array
    expert: jax.Array
    param_noise: Any = None


def actor_of(agent: AgentState) -> Actor:
    return Actor(agent.explore, agent.env_state, agent.obs, agent.expert, agent.param_noise)


class Carry(NamedTuple):
    agents: AgentState  # every leaf has a leading agent axis
    episode: jax.Array  # int32 scalar: episodes completed, shared by all agents


class Train(NamedTuple):
    init: Any
    chunk: Any
    evaluate: Any = None  # (agents, hparams) -> every agent's greedy test episodes: (return, steps, solved)
    agent_step: Any = None  # off-policy: (agents, hparams, t) -> (agents, (reward, loss)), every agent's step t
    cycle: int = 1  # off-policy: environment steps per iteration of the loop after the warm-up (off_policy.cycle)
    after_warmup: Any = None  # off-policy on an accelerator with a warm-up: the chunk for chunks from warmup_chunks on
    warmup_chunks: int = 0  # chunks from the start that hold warm-up steps (run by ``chunk``)

    def lowered(self, carry, hparams) -> list:
        """``chunk`` and, where there is one, ``after_warmup`` lowered for ``carry`` (:meth:`compiled` compiles them)."""
        return [p.lower(carry, hparams) for p in (self.chunk, self.after_warmup) if p is not None]

    def compiled(self, carry, hparams) -> list:
        """``[chunk, after]`` compiled for ``carry``, side by side (``codegen.compile_all``): ``after`` is the
        compiled ``after_warmup``, or ``chunk`` itself where there is none (call it from chunk ``warmup_chunks``
        on)."""
        done = compile_all(self.lowered(carry, hparams))
        return [done[0], done[-1]]


class Loop(NamedTuple):
    """A graph's static config and its components: what every stage reads."""

    static: Static
    env: Any  # the environment module
    actions: actions_lib.Actions
    learner: Any  # algorithms.learner.Learner
    memory: replay_lib.Replay
    explore: exploration.Exploration
    rewards: tuple  # the environment's reward functions, indexed by hp.reward


def learner_statics(static: Static) -> dict:
    """The learner module's own static fields (e.g. ``critic_action_layer``), as ``make`` takes them."""
    return {f.name: getattr(static, f.name) for f in static.learner.FIELDS if f.static}


def tree_where(cond, a, b):
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


def over_actors(loop: Loop, fn, in_axes):
    """``fn`` for every actor: ``fn`` itself with one actor (no actor axis), else vmapped over the actor axis
    of the arguments ``in_axes`` marks with 0."""
    return fn if loop.static.actors == 1 else jax.vmap(fn, in_axes=in_axes)


def actor_keys(loop: Loop, key):
    """A stage's key, one per actor with several."""
    return key if loop.static.actors == 1 else jax.random.split(key, loop.static.actors)


def actor_hparams(loop: Loop, hp):
    """``hp`` as each actor explores with it, and its ``in_axes``: the same for all actors, or on Ape-X's ladder
    (``actor_noise_alpha``) epsilon and the noise scales of actor i times 0.4^(alpha i / (E - 1))."""
    if not loop.static.noise_ladder:
        return hp, None
    e = loop.static.actors
    scale = LADDER_BASE ** (hp.actor_noise_alpha * jnp.arange(e) / (e - 1))
    each = jax.tree.map(lambda x: jnp.broadcast_to(x, (e, *jnp.shape(x))), hp)
    return each._replace(**{k: getattr(each, k) * scale for k in ("eps_start", "eps_end", "ou_sigma",
                                                                   "gauss_sigma")}), 0


def net_input(obs, goal_in, hp):
    """``obs`` (``|| goal_in`` with goal inputs) through the input map (``networks.input_map``)."""
    x = obs.astype(jnp.float32)
    if goal_in is not None:
        x = jnp.concatenate([x, goal_in.astype(jnp.float32)], axis=-1)
    return networks.input_map(x, hp)


def features(loop: Loop, obs, goal, hp, discovered):
    """The networks' input while acting: the observation and, with goal inputs, the goal they are shown."""
    return net_input(obs, hindsight.goal_input(goal, hp, discovered) if loop.static.goal_input else None, hp)


def reward(loop: Loop, hp, params, obs, action, next_obs, goal, own=None):
    """The agent's reward function RF, chosen per agent by ``hp.reward``; ``action`` as the env takes it.
    ``own``: the environment's own reward of the step, for an env whose ``REWARDS`` name it (``own_reward``)."""
    fns = [(lambda *a: jnp.asarray(own, jnp.float32)) if fn is own_reward else fn for fn in loop.rewards]
    return jax.lax.switch(hp.reward, fns, params, obs, action, next_obs, goal)


def training_params(loop: Loop, hp):
    """The task as training episodes start it (an env's optional ``training_params``: a curriculum)."""
    return env_hook(loop.env, "training_params")(loop.static, hp)


def goal_of(loop: Loop, params, env_state):
    """The goal stored with transitions and fed to the networks; nothing without goal inputs."""
    return env_hook(loop.env, "goal")(params, env_state) if loop.static.goal_input else None


def learner_action_mask(loop: Loop, hp):
    return loop.actions.mask(loop.env.params_from(loop.static, hp))


def agent_reward(loop: Loop, hp):
    """The agent's RF for one stored transition and another goal, as HER recomputes it."""
    params = loop.env.params_from(loop.static, hp)
    return lambda o, a, o2, g: reward(loop, hp, params, o, loop.actions.to_env(a, params), o2, g)


def stores_done(static: Static) -> bool:
    """Whether transitions keep ``done`` (an episode ended after the step): rollouts' GAE, n-step returns."""
    return static.on_policy or static.max_n_step > 1


def virtual(static: Static):
    """A real transition's ``virtual`` flag: False with store-time HER, else no field."""
    return jnp.bool_(False) if static.her_store_k else None


def ring_of(loop: Loop, replay_state):
    """The ring buffer of the graph's replay memory (a prioritized memory's is inside it)."""
    return replay_state.ring if loop.static.prioritized else replay_state


def held(loop: Loop, replay_state) -> jax.Array:
    """Transitions the replay memory holds: an adaptive window's, else every filled slot."""
    ring = ring_of(loop, replay_state)
    return ring.size if ring.window is None else ring.window.held


def init_agent(loop: Loop, hp, key) -> AgentState:
    static, env, actions = loop.static, loop.env, loop.actions
    params = env.params_from(static, hp)
    key, k_net, k_env = jax.random.split(key, 3)
    env_state, obs = over_actors(loop, lambda k: env.reset(params, k), 0)(actor_keys(loop, k_env))
    first = (lambda x: x) if static.actors == 1 else (lambda x: jax.tree.map(lambda y: y[0], x))
    goal = goal_of(loop, params, first(env_state))
    action = jnp.zeros(() if actions.discrete else (actions.size,), actions.dtype)
    demo = (jnp.bool_(False), action) if static.demos else (None, None)
    example = Transition(first(obs), action, jnp.float32(0), first(obs), jnp.bool_(False), goal, jnp.int32(0), *demo,
                         jnp.bool_(False) if stores_done(static) else None, virtual(static))
    x = features(loop, first(obs), goal, hp, jnp.bool_(False))
    explore = loop.explore.init(actions.size)
    expert = jnp.int32(-1)
    if static.actors > 1:
        explore, expert = jax.tree.map(lambda x: jnp.broadcast_to(x, (static.actors, *jnp.shape(x))), (explore, expert))
    noise = None
    if static.param_noise:
        noise = over_actors(loop, lambda k: param_noise.init(k, hp), 0)(
            actor_keys(loop, jax.random.fold_in(k_net, PARAM_STREAM)))
    if static.on_policy:  # the rollout: rollout_steps x actors transitions (engine/on_policy.py)
        replay = jax.tree.map(lambda x: jnp.zeros((static.rollout_steps, static.actors, *jnp.shape(x)),
                                                  jnp.asarray(x).dtype), example)
    else:
        replay = loop.memory.init(example, static.memory_slots)
    if static.replay_adapt:
        replay = adaptive.attach(replay)
    learner = loop.learner.init(k_net, x, hp)
    best = Best(learner.params, jnp.float32(-jnp.inf), jnp.bool_(False)) if static.keeps_best else None
    return AgentState(learner, replay, explore, env_state, obs, jnp.int32(0), jnp.bool_(False), jnp.int32(-1), key,
                      expert, noise, best)


def hold(before, after, diverged_at, loss, t, learned=True):
    """NaN isolation: ``(parameters, diverged_at)`` after a learning step at global step ``t``: ``before``'s
    parameters from the step the loss or ``after``'s parameters turn non-finite (``diverged_at`` records it),
    ``after``'s until then.  ``learned``: whether the step learnt at all (else nothing can turn).

    Only the parameters are held back (a small select): everything else of a frozen agent -- its target
    networks, optimiser state, memory, environment, exploration -- runs on unobserved, since nothing it does
    reaches its actions, tests or saved policy again (a search's exchange replaces the whole agent); the
    loops mask its reward and loss from then on."""
    with jax.named_scope("freeze"):
        finite = jnp.isfinite(loss) & jnp.isfinite(sum(jnp.sum(x) for x in jax.tree.leaves(after)))
        bad = (diverged_at < 0) & learned & ~finite
        frozen = (diverged_at >= 0) | bad
        return tree_where(frozen, before, after), jnp.where(bad, t, diverged_at)
