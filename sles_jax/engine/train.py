"""The training loop of algorithms 3-5 as one compiled, vmapped graph, composed of stages.

``make_train(static)`` returns ``Train(init, chunk, evaluate, step)``:

* ``init(hparams, keys) -> Carry``: every agent's learner, replay memory,
  exploration state and environment, from per-agent hyperparameters and keys.
* ``chunk(carry, hparams) -> (carry, metrics)``: advances every agent by
  ``static.chunk_episodes`` episodes (:func:`run_episode`, vmapped over agents).

An agent's step (:func:`step`) is a composition of module-level stages, each a
pure function of the graph's :class:`Loop` (its static config and components)
and explicit state, each testable alone:

* :func:`act` -- the learner's behaviour action; an expert's instead in a
  demonstration episode (``algorithms/demonstrations.py``); the exploration
  method on top (E); a uniform draw in the warm-up with ``random_warmup``;
* :func:`env_step` -- the environment's step and the agent's reward (RF,
  thesis 3.1, from what it senses), and whether the goal was reached (HERGD);
* :func:`store` -- the transition into the replay memory (RM);
* :func:`learn` -- on a learning step (after ``warmup_steps``, every
  ``train_every``-th): a masked minibatch, HER's relabelling, n-step returns
  (``algorithms/replay/nstep.py``), the learner's update (M), the priorities;
* :func:`restart` -- a terminal state restarts the task inside the episode window;
* :func:`guard` -- NaN isolation: an agent whose loss or parameters become
  non-finite keeps its last finite parameters from that step on
  (``diverged_at`` records the step); nothing crosses the agent axis, so the
  other agents never see it;
* :func:`evaluate` -- after every ``eval_every``-th episode, ``eval_episodes``
  greedy episodes inside the graph; with ``keep_best`` the parameters of the
  best test so far are kept (:func:`kept_best`) and saved as the run's policy
  (:func:`policy`).

At an episode's end, before the tests: store-time HER writes the episode's
relabelled copies (:func:`store_hindsight`, ``her_store_k``) and parameter
noise adapts its scale (:func:`adapt_param_noise`) and an adaptive replay
memory resizes (:func:`resize_replay`, ``algorithms/replay/adaptive.py``); at
its start each actor draws its perturbation (``algorithms/param_noise.py``).

Schedules (warm-up, evaluation) depend only on the shared step counter, so
their ``lax.cond``s stay real branches under ``vmap``.  The host calls the
same compiled ``chunk`` over and over (progress, metrics, checkpoints between
calls); a sweep's graphs (one per ``Static``) are compiled together as one
executable (``engine/fuse.py``).  With goal inputs (``static.goal_input``) the
networks see ``obs || goal`` (``algorithms/replay/hindsight.py`` says which goal).

Actors (``static.actors`` = E, the thesis's parallel-agents future work): an
agent steps E copies of its environment at once, each an :class:`Actor` of its
own (exploration state, environment, observation, the expert's memory; a
leading axis of E on those fields of :class:`AgentState`), acting through the
one learner and storing all E transitions into the one replay memory; on each
learning step the learner takes ``updates_per_step`` gradient steps.  With one
actor there is no actor axis and the graph is the one-environment loop of
algorithms 3-5.  Optionally the actors explore on Ape-X's ladder
(``actor_noise_alpha``: actor i's epsilon and noise times 0.4^(alpha i/(E-1))).

With ``pipeline`` K the chunk runs every agent's actors and learner on two
devices at once, exchanging every K steps (``engine/pipeline.py``), from the
same stages: :func:`actors_step` and :func:`learn` (its priorities deferred).

Random streams: a step splits the agent's key into :data:`STEP_KEYS` and draws
from those through the named streams below (with E actors, each stage key is
split once more, one per actor); the same seed gives the same run.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

import envs_mjx
from algorithms import actions as actions_lib, demonstrations, exploration, networks, param_noise, replay as replay_lib
from algorithms.replay import Transition, adaptive, hindsight, nstep, uniform
from sles_jax.declare import env_hook, env_step as step_result, own_reward
from sles_jax.engine import placement
from sles_jax.engine.config import ConfigError, Static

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
    replay: Any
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
    step: Any = None  # (agents, hparams, t) -> (agents, (reward, loss)): every agent's step at global step t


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


def loop_of(static: Static) -> Loop:
    """The environment, action mapping, learner (M), replay memory (RM), exploration (E) and rewards (RF)."""
    env = envs_mjx.get(static.env)
    actions = actions_lib.make(env, static, static.discrete)
    own = learner_statics(static) | ({"discrete": actions.discrete} if static.learner.DISCRETE is None else {})
    learner = static.learner.make(static.hidden, actions.size, **own)
    return Loop(static, env, actions, learner, replay_lib.get(static.prioritized),
                exploration.for_learner(static.discrete, static.explorations), tuple(env.REWARDS.values()))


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


def learns(static: Static, t):
    """Whether global step ``t`` takes a gradient step: after warm-up, every ``train_every``-th step; an
    on-policy learner after every ``rollout_steps``-th step (its rollout complete)."""
    if static.on_policy:
        return (t + 1) % static.rollout_steps == 0
    return (t >= static.warmup_steps) & ((t - static.warmup_steps) % static.train_every == 0)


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
    replay = loop.memory.init(example, static.memory_slots)
    if static.replay_adapt:
        replay = adaptive.attach(replay)
    learner = loop.learner.init(k_net, x, hp)
    best = Best(learner.params, jnp.float32(-jnp.inf), jnp.bool_(False)) if static.keeps_best else None
    return AgentState(learner, replay, explore, env_state, obs, jnp.int32(0), jnp.bool_(False), jnp.int32(-1), key,
                      expert, noise, best)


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
    if static.warmup_random:  # TD3's and SAC's start steps: uniform actions until learning starts

        def warming(action):
            uniform = exploration.uniform_action(jax.random.fold_in(key, ACT_WARMUP), action, mask)
            return jnp.where(hp.random_warmup & (actor.expert < 0), uniform, action)

        # drawn only in the warm-up: a schedule of the shared step counter, so a real branch under vmap
        action = jax.lax.cond(t < static.warmup_steps, warming, lambda a: a, action)
    return Acted(action, behaviour, explore_state, expert)


def acting_params(loop: Loop, params, actor: Actor, hp):
    """The parameters an actor acts with: perturbed (``algorithms/param_noise.py``) where its agent explores
    in parameter space, else the learner's."""
    if not loop.static.param_noise:
        return params
    uses = hp.exploration == loop.explore.names.index("param")
    return tree_where(uses, param_noise.perturbed(params, actor.param_noise), params)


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


def stores_done(static: Static) -> bool:
    """Whether transitions keep ``done`` (an episode ended after the step): rollouts' GAE, n-step returns."""
    return static.on_policy or static.max_n_step > 1


def virtual(static: Static):
    """A real transition's ``virtual`` flag: False with store-time HER, else no field."""
    return jnp.bool_(False) if static.her_store_k else None


def store(loop: Loop, replay_state, item: Transition, hp):
    """The step's transition into the replay memory; with E actors their E transitions (a leading axis)."""
    with jax.named_scope("replay_add"):
        if loop.static.actors == 1:
            return loop.memory.add(replay_state, item, hp)
        return loop.memory.add_many(replay_state, item, hp)


def _update(loop: Loop, agent: AgentState, replay_state, key, hp, t):
    """One gradient step on a masked minibatch; returns what the replay's priority update needs."""
    static = loop.static
    k_sample, k_relabel = jax.random.split(key)
    with jax.named_scope("replay_sample"):
        batch, indices, weights = loop.memory.sample(replay_state, k_sample, static.max_batch, hp,
                                                     t / static.total_steps)
    batch = learner_batch(loop, agent, replay_state, batch, indices, k_relabel, hp)
    mask = jnp.arange(static.max_batch) < hp.batch_size
    with jax.named_scope("learner_update"):
        learner_state, td, loss = loop.learner.update(agent.learner, batch, weights, mask, learner_action_mask(loop, hp),
                                                      hp, jax.random.fold_in(key, LEARN_UPDATE))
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


def learner_action_mask(loop: Loop, hp):
    return loop.actions.mask(loop.env.params_from(loop.static, hp))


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


def ring_of(loop: Loop, replay_state):
    """The ring buffer of the graph's replay memory (a prioritized memory's is inside it)."""
    return replay_state.ring if loop.static.prioritized else replay_state


def agent_reward(loop: Loop, hp):
    """The agent's RF for one stored transition and another goal, as HER recomputes it."""
    params = loop.env.params_from(loop.static, hp)
    return lambda o, a, o2, g: reward(loop, hp, params, o, loop.actions.to_env(a, params), o2, g)


def store_hindsight(loop: Loop, agent: AgentState, hp) -> AgentState:
    """Store-time HER (``her_store_k``): the episode just ended written ``k`` more times with future goals
    (``hindsight.store_copies``)."""
    static = loop.static
    with jax.named_scope("her_store"):
        key = jax.random.fold_in(agent.key, HER_STORE_STREAM)
        copies = hindsight.store_copies(ring_of(loop, agent.replay), key, static.her_store_k,
                                        static.steps_per_episode, static.actors, agent_reward(loop, hp))
        return agent._replace(replay=loop.memory.add_many(agent.replay, copies, hp, aligned=False))


def _no_update(loop: Loop, agent: AgentState, replay_state, key, hp, t):
    zeros = jnp.zeros((loop.static.max_batch,))
    return agent.learner, zeros.astype(jnp.int32), zeros, zeros.astype(jnp.bool_), jnp.float32(jnp.nan)


def _rollout_update(loop: Loop, agent: AgentState, replay_state, key, hp):
    """An on-policy learner's update on its rollout: the memory's ``rollout_steps x actors`` slots, written in
    step order (actor e of step s at ``s E + e``), as ``[T, E]`` (``[T, 1]`` with one actor)."""
    static = loop.static
    batch = jax.tree.map(lambda x: x.reshape((static.rollout_steps, static.actors) + x.shape[1:]), replay_state.data)
    goal_in = batch.goal if static.goal_input else None
    batch = batch._replace(obs=net_input(batch.obs, goal_in, hp), next_obs=net_input(batch.next_obs, goal_in, hp))
    with jax.named_scope("learner_update"):
        learner_state, _, loss = loop.learner.update(agent.learner, batch, None, None, learner_action_mask(loop, hp), hp,
                                                     jax.random.fold_in(key, LEARN_UPDATE))
    return learner_state, loss


class Priorities(NamedTuple):
    """A learning step's sampled slots and their TD errors, a row per gradient step, for the memory to take
    later (:func:`reprioritise`; ``engine/pipeline.py``)."""

    indices: jax.Array
    td: jax.Array
    used: jax.Array  # bool: a sample of a gradient step taken (False: nothing to take)


def _gradient_step(loop: Loop, agent: AgentState, replay_state, key, hp, t, defer=False):
    """A learning step's gradient step and the sampled slots' priorities: ``(learner, replay, loss)``; with
    ``defer`` the memory is not touched and :class:`Priorities` take the replay's place."""
    if loop.static.on_policy:  # a rollout complete: the learner's update on it; nothing to re-prioritise
        learner_state, loss = jax.lax.cond(learns(loop.static, t), lambda a, r: _rollout_update(loop, a, r, key, hp),
                                           lambda a, r: (a.learner, jnp.float32(jnp.nan)), agent, replay_state)
        return learner_state, replay_state, loss
    # The replay memory stays outside the cond, so its (large) buffers are never copied between branches.
    learner_state, indices, td, used, loss = jax.lax.cond(
        learns(loop.static, t), lambda *a: _update(loop, *a), lambda *a: _no_update(loop, *a),
        agent, replay_state, key, hp, t)
    if defer:
        return learner_state, Priorities(indices, td, used), loss
    with jax.named_scope("replay_update"):
        replay_state = loop.memory.update(replay_state, indices, td, used, hp)
    return learner_state, replay_state, loss


def learn(loop: Loop, agent: AgentState, replay_state, key, hp, t, defer=False):
    """``(learner state, replay state, loss)`` after global step ``t``: if :func:`learns`, ``updates_per_step``
    gradient steps (each on a fresh minibatch, then its slots' priorities); else as they were (loss NaN).
    The loss is the mean over the gradient steps taken.  With ``defer`` every gradient step samples the memory
    as it is and the result's second item is their :class:`Priorities` (``max_updates`` rows)."""
    learner_state, held, loss = _gradient_step(loop, agent, replay_state, key, hp, t, defer)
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
                                     k, hp, t, defer)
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


def live_step(loop: Loop, agent: AgentState, hp, t):
    """One step of a live agent: the actors' step (:func:`actors_step`), their transitions stored, the
    learner's learning step."""
    with jax.named_scope("keys"):
        key, (k_act, k_env, k_reset, k_learn) = step_split(agent.key)
    moved, items, r = actors_step(loop, agent, hp, t, k_act, k_env, k_reset)
    replay_state = store(loop, agent.replay, items, hp)
    learner_state, replay_state, loss = learn(loop, moved, replay_state, k_learn, hp, t)
    return moved._replace(learner=learner_state, replay=replay_state, step=agent.step + 1, key=key), (r, loss)


def guard(loop: Loop, before: AgentState, after: AgentState, r, loss, t):
    """NaN isolation: ``(agent, reward, loss)``, the agent's parameters held at ``before``'s from the step its
    loss or parameters turn non-finite (``diverged_at``), its reward and loss reading NaN from then on.

    Only the parameters are held back (a small select): everything else of
    a frozen agent -- its target networks, optimiser state, replay memory,
    environment, exploration -- runs on unobserved, since nothing it does
    reaches its actions, tests or saved policy again (a search's exchange
    replaces the whole agent).  An on-policy learner's parameters change only where a rollout ends, so
    elsewhere only the masking of a frozen agent's reward runs (no scan of its parameters).
    """
    if loop.static.on_policy:
        params, diverged_at = jax.lax.cond(
            learns(loop.static, t), lambda *a: _held(loop, *a, t), lambda b, a, d, l: (a, d),
            before.learner.params, after.learner.params, before.diverged_at, loss)
    else:
        params, diverged_at = _held(loop, before.learner.params, after.learner.params, before.diverged_at, loss, t)
    frozen = diverged_at >= 0
    agent = after._replace(learner=after.learner._replace(params=params), diverged_at=diverged_at)
    return agent, jnp.where(frozen, jnp.nan, r), jnp.where(frozen, jnp.nan, loss)


def _held(loop: Loop, before, after, diverged_at, loss, t):
    """:func:`guard`'s check: ``(parameters, diverged_at)``, ``before``'s parameters from the step the loss or
    ``after``'s parameters turn non-finite."""
    with jax.named_scope("freeze"):
        finite = jnp.isfinite(loss) & jnp.isfinite(sum(jnp.sum(x) for x in jax.tree.leaves(after)))
        bad = (diverged_at < 0) & learns(loop.static, t) & ~finite
        frozen = (diverged_at >= 0) | bad
        return tree_where(frozen, before, after), jnp.where(bad, t, diverged_at)


def step(loop: Loop, agent: AgentState, hp, t):
    """One agent's step at global step ``t``: :func:`live_step` under :func:`guard`."""
    new, (r, loss) = live_step(loop, agent, hp, t)
    agent, r, loss = guard(loop, agent, new, r, loss, t)
    return agent, (r, loss)


def evaluate(loop: Loop, agent: AgentState, hp):
    """Greedy episodes: return (summed until a terminal state), steps to first success, solved."""
    static, env, actions = loop.static, loop.env, loop.actions
    params = env.params_from(static, hp)
    mask = actions.mask(params)

    def episode(key):
        k_reset, key = jax.random.split(key)
        env_state, obs = env.reset(params, k_reset)

        def one(c, x):
            env_state, obs, done, ret, first = c
            i, k = x
            goal = env_hook(env, "goal")(params, env_state)
            inputs = features(loop, obs, goal_of(loop, params, env_state), hp, agent.discovered)
            action = actions.to_env(loop.learner.greedy(agent.learner.params, inputs, mask), params)
            out = step_result(env.step(params, env_state, action, k))
            r = reward(loop, hp, params, obs, action, out.obs, goal, out.reward)
            ret = ret + jnp.where(done, 0.0, r)
            hit = ~done & (first < 0) & env_hook(env, "success")(params, out.obs, goal)
            first = jnp.where(hit, i + 1, first)
            ended = out.terminated if out.truncated is None else out.terminated | out.truncated
            return (out.state, out.obs, done | ended, ret, first), None

        steps = static.steps_per_episode
        xs = (jnp.arange(steps), jax.random.split(key, steps))
        init = (env_state, obs, jnp.bool_(False), jnp.float32(0), jnp.int32(-1))
        (_, _, _, ret, first), _ = jax.lax.scan(one, init, xs)
        return ret, first, env_hook(env, "solved")(params, first)

    keys = jax.random.split(jax.random.fold_in(agent.key, EVAL_STREAM), static.eval_episodes)
    return jax.vmap(episode)(keys)


def kept_best(agent: AgentState, hp, evaluated, eval_return) -> AgentState:
    """``keep_best``: the parameters just tested become the kept ones where their mean test return (over the
    finite episodes, as ``summary.csv``'s ``best_return``) beats every earlier test's (strictly: ties keep the
    earlier policy; NaN never wins)."""
    score = jnp.nanmean(eval_return)
    better = hp.keep_best & evaluated & (score > agent.best.score)
    return agent._replace(best=tree_where(better, Best(agent.learner.params, score, agent.discovered), agent.best))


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


def held(loop: Loop, replay_state) -> jax.Array:
    """Transitions the replay memory holds: an adaptive window's, else every filled slot."""
    ring = ring_of(loop, replay_state)
    return ring.size if ring.window is None else ring.window.held


def _no_evaluation(loop: Loop, agent: AgentState, hp):
    e = loop.static.eval_episodes
    return (jnp.full((e,), jnp.nan, jnp.float32), jnp.full((e,), -1, jnp.int32), jnp.zeros((e,), jnp.bool_))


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


def finish_episode(loop: Loop, agent: AgentState, hp, episode, rewards, losses):
    """After an episode's steps (``rewards``, ``losses``: per step): the episode-end stages, the greedy tests
    if due, and the episode's metrics."""
    static = loop.static
    if static.her_store_k:
        agent = store_hindsight(loop, agent, hp)
    if static.param_noise:
        agent = adapt_param_noise(loop, agent, hp, episode_steps(loop, episode)[-1])
    agent = agent._replace(replay=loop.memory.end_episode(agent.replay, hp))
    if static.replay_adapt:
        agent = resize_replay(loop, agent, hp)
    do_eval = (episode + 1) % static.eval_every == 0
    with jax.named_scope("eval"):
        eval_return, eval_steps, eval_solved = jax.lax.cond(
            do_eval, lambda a, h: evaluate(loop, a, h), lambda a, h: _no_evaluation(loop, a, h), agent, hp)
    if static.keeps_best:
        agent = kept_best(agent, hp, do_eval, eval_return)
    metrics = {
        "train_return": rewards.sum() if static.actors == 1 else rewards.sum(0).mean(),  # an actor's episode
        "loss": jnp.nanmean(losses),
        "eval_return": eval_return,
        "eval_steps_to_success": eval_steps,
        "eval_solved": eval_solved,
        "diverged": agent.diverged_at >= 0,
        "demo": agent.expert >= 0,  # the env's expert drove this episode
        "replay_held": held(loop, agent.replay),
    }
    return agent, metrics


def run_episode(loop: Loop, agent: AgentState, hp, episode):
    """Training episode ``episode`` (from 0) of one agent (each of its actors starting its own), then its greedy
    tests if one is due."""
    agent = start_episode(loop, agent, hp, episode)
    agent, (rewards, losses) = jax.lax.scan(lambda a, t: step(loop, a, hp, t), agent, episode_steps(loop, episode))
    return finish_episode(loop, agent, hp, episode, rewards, losses)


def chunk_of(loop: Loop, episode_fn):
    """``chunk(carry, hparams)``: ``chunk_episodes`` training episodes of every agent (vmapped), each
    ``episode_fn(loop, agent, hp, episode)`` -> ``(agent, metrics)``."""
    def chunk(carry: Carry, hparams):
        def one_episode(carry: Carry, _):
            agents, metrics = jax.vmap(lambda a, hp: episode_fn(loop, a, hp, carry.episode))(carry.agents, hparams)
            return Carry(agents, carry.episode + 1), metrics

        return jax.lax.scan(one_episode, carry, None, length=loop.static.chunk_episodes)
    return chunk


def make_train(static: Static, mesh=None) -> Train:
    """The graph of ``static``: its agents' init and chunk, vmapped over agents and jitted.  With ``pipeline``
    the chunk runs each agent's actors and learner on two devices (``engine/pipeline.py``) over ``mesh``'s
    ``stage`` axis (the placement's: ``Placement(..., stages=2)``; default all devices in pairs)."""
    loop = loop_of(static)

    def init(hparams, keys) -> Carry:
        return Carry(jax.vmap(lambda hp, k: init_agent(loop, hp, k))(hparams, keys), jnp.int32(0))

    if not static.pipeline:
        chunk = chunk_of(loop, run_episode)
    else:
        from sles_jax.engine import pipeline  # it builds on this module's stages

        if static.pipeline * static.actors > static.memory_slots:  # a block's writes would overlap themselves
            raise ConfigError(f"invalid pipeline {static.pipeline}: a block's {static.pipeline} x {static.actors} "
                              f"transitions exceed the replay memory's {static.memory_slots} slots")
        if mesh is not None and "stage" not in mesh.axis_names:
            raise ConfigError(f"invalid pipeline {static.pipeline}: the graph is placed on devices without stages "
                              "(engine/placement.py: Placement(..., stages=2))")
        chunk = pipeline.make_chunk(loop, placement.pair_mesh() if mesh is None else mesh)
    return Train(init=jax.jit(init), chunk=jax.jit(chunk, donate_argnums=0),
                 evaluate=jax.jit(jax.vmap(lambda a, hp: evaluate(loop, a, hp))),
                 step=jax.jit(jax.vmap(lambda a, hp, t: step(loop, a, hp, t), in_axes=(0, 0, None))))
