"""The training loop of algorithms 3-5 as one compiled, vmapped graph.

``make_train(static)`` returns ``Train(init, chunk)``:

* ``init(hparams, keys) -> Carry``: every agent's learner, replay memory,
  exploration state and environment, from per-agent hyperparameters and keys.
* ``chunk(carry, hparams) -> (carry, metrics)``: advances every agent by
  ``static.chunk_episodes`` episodes.  Per step and agent: explore -> env step
  -> reward (the agent's RF, thesis 3.1) -> store -> a gradient step on every
  ``train_every``-th step (the thesis: every step) once ``warmup_steps`` have
  passed.  After every ``eval_every``-th episode the greedy policy runs
  ``eval_episodes`` episodes inside the graph.

NaN isolation: an agent whose loss or parameters become non-finite keeps its
last finite parameters from that step on (``diverged_at`` records the step);
the other agents never see it, since nothing crosses the agent axis.

The host calls the same compiled ``chunk`` over and over (progress, metrics,
checkpoints between calls); a sweep's graphs (one per ``Static``) are compiled
together as one executable (``engine/fuse.py``).  Schedules
(warm-up, evaluation) depend only on the shared step counter, so their
``lax.cond``s stay real branches under ``vmap``.

With goal inputs (``static.goal_input``) the networks see ``obs || goal``
(``algorithms/replay/hindsight.py`` says which goal), and sampled minibatches
are relabelled by HER before the update.  With demonstrations (``static.demos``)
an episode may be driven by the environment's expert instead of the learner,
its actions perturbed by the agent's exploration (``algorithms/demonstrations.py``);
its transitions enter the same replay memory.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

import envs_mjx
from algorithms import actions as actions_lib, demonstrations, exploration, networks, replay as replay_lib
from algorithms.replay import Transition, hindsight
from sles_jax.engine.config import Static


class AgentState(NamedTuple):
    learner: Any
    replay: Any
    explore: Any
    env_state: Any
    obs: jax.Array
    step: jax.Array  # int32 step within the episode
    discovered: jax.Array  # bool: the environment's goal has been reached once (HERGD)
    diverged_at: jax.Array  # int32 global step at which the agent went non-finite and froze; -1 if never
    key: jax.Array
    expert: jax.Array  # int32: the env expert's memory while it drives the episode (a demonstration), else -1


class Carry(NamedTuple):
    agents: AgentState  # every leaf has a leading agent axis
    episode: jax.Array  # int32 scalar: episodes completed, shared by all agents


class Train(NamedTuple):
    init: Any
    chunk: Any
    evaluate: Any = None  # (agents, hparams) -> every agent's greedy test episodes: (return, steps, solved)
    step: Any = None  # (agents, hparams, t) -> (agents, (reward, loss)): every agent's step at global step t


def tree_where(cond, a, b):
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


class Components(NamedTuple):
    env: Any  # the environment module
    actions: actions_lib.Actions
    learner: Any
    net_input: Any  # (obs, goal_in or None, hp) -> network input
    features: Any  # (obs, goal, hp, discovered) -> network input while acting


def components(static: Static) -> Components:
    """The environment, action mapping, learner (M) and network input of a static config."""
    env = envs_mjx.get(static.env)
    actions = actions_lib.make(env, static, static.discrete)

    def net_input(obs, goal_in, hp):
        """``obs`` (``|| goal_in`` with goal inputs) through the input map (``networks.input_map``)."""
        x = obs.astype(jnp.float32)
        if goal_in is not None:
            x = jnp.concatenate([x, goal_in.astype(jnp.float32)], axis=-1)
        return networks.input_map(x, hp)

    def features(obs, goal, hp, discovered):
        return net_input(obs, hindsight.goal_input(goal, hp, discovered) if static.goal_input else None, hp)

    return Components(env, actions, static.learner.make(static.hidden, actions.size), net_input, features)


def make_train(static: Static) -> Train:
    env, actions, learner, net_input, features = components(static)
    memory = replay_lib.get(static.prioritized)
    explore = exploration.for_learner(static.discrete)
    reward_fns = tuple(env.REWARDS.values())
    steps = static.steps_per_episode

    def reward(hp, params, obs, action, next_obs, goal):
        """The agent's reward function RF, chosen per agent by ``hp.reward``; ``action`` as the env takes it."""
        return jax.lax.switch(hp.reward, reward_fns, params, obs, action, next_obs, goal)

    def training_params(hp):
        """The task as training episodes start it (an env's optional ``training_params``: a curriculum)."""
        return getattr(env, "training_params", env.params_from)(static, hp)

    def goal_of(params, env_state):
        """The goal stored with transitions and fed to the networks; nothing without goal inputs."""
        return env.goal(params, env_state) if static.goal_input else None

    def init_agent(hp, key) -> AgentState:
        params = env.params_from(static, hp)
        key, k_net, k_env = jax.random.split(key, 3)
        env_state, obs = env.reset(params, k_env)
        goal = goal_of(params, env_state)
        action = jnp.zeros(() if actions.discrete else (actions.size,), actions.dtype)
        demo = (jnp.bool_(False), action) if static.demos else (None, None)
        example = Transition(obs, action, jnp.float32(0), obs, jnp.bool_(False), goal, jnp.int32(0), *demo)
        net_input = features(obs, goal, hp, jnp.bool_(False))
        return AgentState(learner.init(k_net, net_input, hp), memory.init(example, static.slots),
                          explore.init(actions.size), env_state, obs, jnp.int32(0), jnp.bool_(False),
                          jnp.int32(-1), key, jnp.int32(-1))

    def learns(t):
        """Whether global step ``t`` takes a gradient step: after warm-up, every ``train_every``-th step."""
        return (t >= static.warmup_steps) & ((t - static.warmup_steps) % static.train_every == 0)

    def learn(agent: AgentState, replay_state, key, action_mask, hp, t):
        """One gradient step on a masked minibatch; returns what the replay's priority update needs."""
        params = env.params_from(static, hp)
        k_sample, k_relabel = jax.random.split(key)
        with jax.named_scope("replay_sample"):
            batch, indices, weights = memory.sample(replay_state, k_sample, static.max_batch, hp,
                                                    t / static.total_steps)
        if static.goal_input:
            ring = replay_state.ring if static.prioritized else replay_state
            rf = lambda o, a, o2, g: reward(hp, params, o, actions.to_env(a, params), o2, g)
            with jax.named_scope("relabel"):
                batch = hindsight.relabel(ring, batch, indices, k_relabel, hp, agent.discovered, rf, steps)
        goal_in = batch.goal if static.goal_input else None  # relabelled: already the network's goal input
        batch = batch._replace(obs=net_input(batch.obs, goal_in, hp), next_obs=net_input(batch.next_obs, goal_in, hp))
        mask = jnp.arange(static.max_batch) < hp.batch_size
        with jax.named_scope("learner_update"):
            learner_state, td, loss = learner.update(agent.learner, batch, weights, mask, action_mask, hp,
                                                     jax.random.fold_in(key, 2))
        return learner_state, indices, td, mask, loss

    def skip_learning(agent, replay_state, key, action_mask, hp, t):
        zeros = jnp.zeros((static.max_batch,))
        return agent.learner, zeros.astype(jnp.int32), zeros, zeros.astype(jnp.bool_), jnp.float32(jnp.nan)

    def agent_step(agent: AgentState, hp, t):
        """One step; a diverged agent's parameters stay frozen and its reward and loss read NaN.

        Only the parameters are held back (a small select): everything else of
        a frozen agent -- its target networks, optimiser state, replay memory,
        environment, exploration -- runs on unobserved, since nothing it does
        reaches its actions, tests or saved policy again (a search's exchange
        replaces the whole agent).
        """
        new, (r, loss) = live_step(agent, hp, t)
        with jax.named_scope("freeze"):
            finite = jnp.isfinite(loss) & jnp.isfinite(sum(jnp.sum(x) for x in jax.tree.leaves(new.learner.params)))
            bad = (agent.diverged_at < 0) & learns(t) & ~finite
            frozen = (agent.diverged_at >= 0) | bad
            params = tree_where(frozen, agent.learner.params, new.learner.params)
            agent = new._replace(learner=new.learner._replace(params=params),
                                 diverged_at=jnp.where(bad, t, agent.diverged_at))
        return agent, (jnp.where(frozen, jnp.nan, r), jnp.where(frozen, jnp.nan, loss))

    def live_step(agent: AgentState, hp, t):
        params = env.params_from(static, hp)
        mask = actions.mask(params)
        with jax.named_scope("keys"):
            key, k_act, k_env, k_reset, k_learn = jax.random.split(agent.key, 5)
        goal = goal_of(params, agent.env_state)
        with jax.named_scope("act"):
            x = features(agent.obs, goal, hp, agent.discovered)
            behaviour = learner.act(agent.learner.params, x, mask, jax.random.fold_in(k_act, 1))
            expert = agent.expert
            if static.demos:  # a demonstration episode: the env's expert acts instead (algorithms/demonstrations.py)
                behaviour, expert = demonstrations.act(env, actions, params, expert, agent.env_state, agent.obs,
                                                       behaviour, jax.random.fold_in(k_act, 2))
            action, explore_state = explore.act(agent.explore, k_act, behaviour, mask, hp, t)
        with jax.named_scope("env"):
            env_action = actions.to_env(action, params)
            env_state, next_obs, terminal = env.step(params, agent.env_state, env_action, k_env)
            r = reward(hp, params, agent.obs, env_action, next_obs, env.goal(params, agent.env_state))
            discovered = agent.discovered | env.success(params, next_obs, env.goal(params, agent.env_state))
        demo = (agent.expert >= 0, behaviour.astype(actions.dtype)) if static.demos else (None, None)
        transition = Transition(agent.obs, action.astype(actions.dtype), r, next_obs, terminal, goal, agent.step,
                                *demo)
        with jax.named_scope("replay_add"):
            replay_state = memory.add(agent.replay, transition, hp)
        # The replay memory stays outside the cond, so its (large) buffers are never copied between branches.
        learner_state, indices, td, used, loss = jax.lax.cond(
            learns(t), learn, skip_learning, agent._replace(discovered=discovered), replay_state,
            k_learn, mask, hp, t)
        with jax.named_scope("replay_update"):
            replay_state = memory.update(replay_state, indices, td, used, hp)
        obs = next_obs
        if env.HAS_TERMINAL:  # a terminal state restarts the task inside the fixed-length episode window
            reset_state, reset_obs = env.reset(training_params(hp), k_reset)
            env_state = tree_where(terminal, reset_state, env_state)
            obs = jnp.where(terminal, reset_obs, next_obs)
            expert = jnp.where(terminal & (expert >= 0), 0, expert)
        agent = AgentState(learner_state, replay_state, explore_state, env_state, obs, agent.step + 1, discovered,
                           agent.diverged_at, key, expert)
        return agent, (r, loss)

    def evaluate(agent: AgentState, hp):
        """Greedy episodes: return (summed until a terminal state), steps to first success, solved."""
        params = env.params_from(static, hp)
        mask = actions.mask(params)

        def episode(key):
            k_reset, key = jax.random.split(key)
            env_state, obs = env.reset(params, k_reset)

            def step(c, x):
                env_state, obs, done, ret, first = c
                i, k = x
                goal = env.goal(params, env_state)
                net_input = features(obs, goal_of(params, env_state), hp, agent.discovered)
                action = actions.to_env(learner.greedy(agent.learner.params, net_input, mask), params)
                env_state2, obs2, terminal = env.step(params, env_state, action, k)
                r = reward(hp, params, obs, action, obs2, goal)
                ret = ret + jnp.where(done, 0.0, r)
                hit = ~done & (first < 0) & env.success(params, obs2, goal)
                first = jnp.where(hit, i + 1, first)
                return (env_state2, obs2, done | terminal, ret, first), None

            xs = (jnp.arange(steps), jax.random.split(key, steps))
            init = (env_state, obs, jnp.bool_(False), jnp.float32(0), jnp.int32(-1))
            (_, _, _, ret, first), _ = jax.lax.scan(step, init, xs)
            return ret, first, env.solved(params, first)

        keys = jax.random.split(jax.random.fold_in(agent.key, 1), static.eval_episodes)
        return jax.vmap(episode)(keys)

    def skip_eval(agent, hp):
        e = static.eval_episodes
        return (jnp.full((e,), jnp.nan, jnp.float32), jnp.full((e,), -1, jnp.int32),
                jnp.zeros((e,), jnp.bool_))

    def agent_episode(agent: AgentState, hp, episode):
        key, k_reset = jax.random.split(agent.key)
        env_state, obs = env.reset(training_params(hp), k_reset)  # may differ from the tests' starts
        expert = demonstrations.start(k_reset, hp, episode) if static.demos else jnp.int32(-1)
        agent = agent._replace(env_state=env_state, obs=obs, step=jnp.int32(0), explore=explore.reset(agent.explore),
                               key=key, expert=expert)
        ts = episode * steps + jnp.arange(steps)
        agent, (rewards, losses) = jax.lax.scan(lambda a, t: agent_step(a, hp, t), agent, ts)
        agent = agent._replace(replay=memory.end_episode(agent.replay, hp))
        do_eval = (episode + 1) % static.eval_every == 0
        with jax.named_scope("eval"):
            eval_return, eval_steps, eval_solved = jax.lax.cond(do_eval, evaluate, skip_eval, agent, hp)
        metrics = {
            "train_return": rewards.sum(),
            "loss": jnp.nanmean(losses),
            "eval_return": eval_return,
            "eval_steps_to_success": eval_steps,
            "eval_solved": eval_solved,
            "diverged": agent.diverged_at >= 0,
            "demo": agent.expert >= 0,  # the env's expert drove this episode
        }
        return agent, metrics

    def init(hparams, keys) -> Carry:
        return Carry(jax.vmap(init_agent)(hparams, keys), jnp.int32(0))

    def chunk(carry: Carry, hparams):
        def one_episode(carry: Carry, _):
            agents, metrics = jax.vmap(agent_episode, in_axes=(0, 0, None))(carry.agents, hparams, carry.episode)
            return Carry(agents, carry.episode + 1), metrics

        return jax.lax.scan(one_episode, carry, None, length=static.chunk_episodes)

    return Train(init=jax.jit(init), chunk=jax.jit(chunk, donate_argnums=0), evaluate=jax.jit(jax.vmap(evaluate)),
                 step=jax.jit(jax.vmap(agent_step, in_axes=(0, 0, None))))
