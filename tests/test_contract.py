"""The component contract: every registered environment, learner and memory satisfies its typed protocol,
and every environment runs through the training loop -- the one with terminal states included."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import algorithms
import envs_mjx
from algorithms import exploration
from algorithms.replay import get as replay_get
from sles_jax.declare import (EnvironmentModule, ExplorationMethod, LearnerModule, ReplayMemory, env_hook, env_step,
                              own_reward)
from sles_jax.engine.config import FIELDS, LEARNER_DEFAULTS, Config, group_configs, stack_hparams, validate
from sles_jax.engine.train import make_train

# Each registered environment with a config that runs it small, and a learner that fits its actions; then
# environments of other libraries through their adapters (their test extras install gymnax and Brax).
CASES = {
    "bitflip": {"n": 5, "algorithm": "ddqn"},
    "pendulum": {"algorithm": "ddpg"},
    "rover": {"algorithm": "ddpg", "rover_agent": "real"},
    "chain": {"chain_length": 4, "algorithm": "ddqn"},
    "gymnax:CartPole-v1": {"algorithm": "ddqn"},
    "gymnax:Pendulum-v1": {"algorithm": "ddpg"},
    "brax:inverted_pendulum": {"algorithm": "ddpg"},
}


def cases(full=(), slow=(), without=()):
    """CASES as parameters, those in ``full`` in the full tier, those in ``slow`` out of the quick loop (the
    rover's and Brax's cost the most to compile)."""
    return [pytest.param(e, marks=pytest.mark.full) if e in full else pytest.param(e, marks=pytest.mark.slow)
            if e in slow else e for e in CASES if e not in without]


def test_every_registered_environment_has_a_case():
    assert set(envs_mjx.ENVS) <= set(CASES)
    assert {name.partition(":")[0] for name in CASES if ":" in name} >= {"gymnax", "brax"}


def static_and_hp(env: str, **extra):
    cfg = Config(**{**envs_mjx.get(env).default_config(), "env": env, **CASES[env], "episodes": 2,
                    "steps_per_episode": 12, "warmup_steps": 4, "batch_size": 8, "hidden": (8, 8), **extra})
    (static, _, resolved), = group_configs([cfg])
    return static, resolved[0]


@pytest.mark.parametrize("env", cases(full=("brax:inverted_pendulum",), slow=("rover",)))
def test_environment_follows_the_contract(env):
    module = envs_mjx.get(env)
    assert isinstance(module, EnvironmentModule)
    assert {f.name for f in module.FIELDS} <= set(FIELDS) and set(module.default_config()) <= set(FIELDS)
    assert module.default_config().get("reward", next(iter(module.REWARDS))) in module.REWARDS
    static, cfg = static_and_hp(env)
    hp = jax.tree.map(jnp.asarray, stack_hparams([cfg]))
    hp = jax.tree.map(lambda x: x[0], hp)
    params = module.params_from(static, hp)
    size = module.obs_size(static)
    if module.ACTION == "discrete":
        valid = np.flatnonzero(np.asarray(module.action_mask(params)))
        draw = lambda k: jax.random.choice(k, jnp.asarray(valid))
    else:
        low, high = module.action_bounds(params)
        draw = lambda k: jax.random.uniform(k, (module.action_size(static),), minval=low, maxval=high)

    def rollout(key):
        k_reset, k_steps = jax.random.split(key)
        state, obs = module.reset(params, k_reset)

        def step(carry, k):
            state, obs = carry
            k_a, k_env = jax.random.split(k)
            action = draw(k_a)
            goal = env_hook(module, "goal")(params, state)
            out = env_step(module.step(params, state, action, k_env))
            rewards = jnp.stack([jnp.asarray(out.reward, jnp.float32) if fn is own_reward else
                                 fn(params, obs, action, out.obs, goal) for fn in module.REWARDS.values()])
            done = out.terminated if out.truncated is None else out.terminated | out.truncated
            reached = env_hook(module, "success")(params, goal, goal) if hasattr(module, "success") else True
            return (out.state, out.obs), (out.obs, done, rewards, reached)

        return obs, jax.lax.scan(step, (state, obs), jax.random.split(k_steps, 30))[1]

    obs0, (obs, done, rewards, goal_reached) = jax.jit(jax.vmap(rollout))(jax.random.split(jax.random.PRNGKey(0), 3))
    assert obs0.shape == (3, size) and obs0.dtype == module.OBS_DTYPE
    assert obs.shape == (3, 30, size) and obs.dtype == module.OBS_DTYPE
    assert done.shape == (3, 30) and jnp.asarray(done).dtype == jnp.bool_
    assert rewards.dtype == jnp.float32 and rewards.shape == (3, 30, len(module.REWARDS))
    assert bool(jnp.all(jnp.isfinite(rewards)))
    assert bool(jnp.all(goal_reached)), "an achieved goal equal to the goal must count as success"
    if not module.HAS_TERMINAL:
        assert not bool(done.any())
    again = jax.jit(jax.vmap(rollout))(jax.random.split(jax.random.PRNGKey(0), 3))
    np.testing.assert_array_equal(np.asarray(again[1][0]), np.asarray(obs))  # same key, same rollout


@pytest.mark.parametrize("env", cases(full=("rover", "gymnax:CartPole-v1", "bitflip", "chain"),
                                        without=("gymnax:Pendulum-v1", "brax:inverted_pendulum")))
@pytest.mark.slow
def test_environment_trains_in_the_loop(env):  # the adapters' learning: test_gymnax_learning.py, RESULTS.md
    static, cfg = static_and_hp(env)
    train = make_train(static)
    hp = stack_hparams([cfg, cfg.replace(seed=1)])
    carry = train.init(hp, jax.vmap(jax.random.PRNGKey)(jnp.arange(2)))
    for _ in range(static.num_chunks):
        carry, metrics = train.chunk(carry, hp)
    assert metrics["train_return"].shape == (1, 2) and bool(jnp.all(jnp.isfinite(metrics["train_return"])))
    assert bool(jnp.all(jnp.isfinite(metrics["loss"]))) and not bool(metrics["diverged"].any())


@pytest.mark.slow
def test_terminal_state_restarts_the_task_within_the_episode():
    """Chain of 3 cells, random actions: after every terminal transition the next stored one starts at cell 0,
    and a terminal's stored target bootstraps nothing (the learner sees ``terminal``)."""
    static, cfg = static_and_hp("chain", chain_length=3, eps_start=1.0, eps_end=1.0, steps_per_episode=60,
                                episodes=1, warmup_steps=1000)
    train = make_train(static)
    hp = stack_hparams([cfg])
    carry = train.init(hp, jax.random.PRNGKey(3)[None])
    carry, _ = train.chunk(carry, hp)
    ring = carry.agents.replay
    data = jax.tree.map(lambda x: np.asarray(x[0]), ring.data)
    size = int(ring.size[0])
    terminal = np.flatnonzero(data.terminal[:size])
    assert len(terminal) >= 3, "a random walk on 3 cells reaches the end many times in 60 steps"
    start = np.array([1, 0, 0], np.uint8)
    for i in terminal:
        np.testing.assert_array_equal(data.next_obs[i], [0, 0, 1])  # the terminal state is stored as reached
        assert data.reward[i] == 1.0
        if i + 1 < size:
            np.testing.assert_array_equal(data.obs[i + 1], start)  # then the task restarts
    assert set(np.flatnonzero(data.reward[:size] == 1.0)) == set(terminal)


@pytest.mark.parametrize("env", cases(full=("rover",)))
def test_optional_environment_hooks_keep_their_contract(env):
    """Each optional hook an environment has (``ENV_HOOKS``) answers as declared; without it, what stands in."""
    module = envs_mjx.get(env)
    static, cfg = static_and_hp(env)
    hp = jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams([cfg]))
    params = module.params_from(static, hp)
    trained = env_hook(module, "training_params")(static, hp)
    assert jax.tree.structure(trained) == jax.tree.structure(params)
    expert = env_hook(module, "expert_action")
    if expert is None:  # without an expert, no config may ask for demonstrations
        assert env_hook(module, "has_expert")(cfg) is False
    else:
        state, obs = module.reset(params, jax.random.PRNGKey(0))
        action, memory = expert(params, state, obs, jnp.int32(0), jax.random.PRNGKey(1))
        shape = () if module.ACTION == "discrete" else (module.action_size(static),)
        assert jnp.shape(action) == shape and jnp.asarray(memory).dtype == jnp.int32
    sampler = env_hook(module, "sample_observations")
    if sampler is not None:
        obs = sampler(params, 64, np.random.default_rng(0))
        assert obs.shape == (64, module.obs_size(static)) and obs.dtype == np.float32 and np.isfinite(obs).all()
        assert not np.array_equal(obs, sampler(params, 64, np.random.default_rng(1)))


@pytest.mark.parametrize("family", algorithms.LEARNERS)
def test_every_learner_follows_the_contract(family):
    module = algorithms.get(family)
    assert isinstance(module, LearnerModule)
    assert {f.name for f in module.FIELDS} <= set(FIELDS)
    defaults = getattr(module, "DEFAULTS", {})
    assert set(defaults) <= set(LEARNER_DEFAULTS)
    for algorithm in module.ALGORITHMS:  # its defaults make a valid config, and an unset field takes them
        env = "bitflip" if module.DISCRETE else "pendulum"
        cfg = Config(env=env, algorithm=algorithm)
        validate(cfg)
        assert all(getattr(cfg, k) == (tuple(v) if isinstance(v, list) else v) for k, v in defaults.items())


def test_every_exploration_method_and_memory_follows_the_contract():
    assert all(isinstance(m, ExplorationMethod) for m in exploration.METHODS)
    assert all(isinstance(replay_get(p), ReplayMemory) for p in (False, True))
    assert not isinstance(object(), ReplayMemory)  # the protocol check can fail


@pytest.mark.slow
def test_learners_bootstrap_through_a_truncation_and_not_through_the_goal():
    """A 3-cell corridor with a time limit of its own of 2 steps, inside a 40-step window, random actions:
    every corridor episode lasts two steps (the goal is two steps away), so the window holds 20 of them, and
    each second step either reaches the goal (terminal, reward 1) or is cut by the limit (stored as not
    terminal: its target bootstraps) -- and either way the next one starts afresh at cell 0.  DQN's targets
    from the stored transitions: r at the goal, r + gamma max Q(s') after a truncation (hand-computed)."""
    from algorithms import dqn

    static, cfg = static_and_hp("chain", chain_length=3, chain_time_limit=2, eps_start=1.0, eps_end=1.0,
                                steps_per_episode=40, episodes=1, warmup_steps=1000)
    train = make_train(static)
    hp = stack_hparams([cfg])
    carry, _ = train.chunk(train.init(hp, jax.random.PRNGKey(3)[None]), hp)
    data = jax.tree.map(lambda x: np.asarray(x[0]), carry.agents.replay.data)
    cell = np.argmax(data.obs, -1)
    assert (cell[0::2] == 0).all() and not data.terminal[0::2].any()  # first steps start at 0, never done
    second = np.arange(1, 40, 2)
    goal, cut = second[data.terminal[second]], second[~data.terminal[second]]
    assert len(goal) >= 3 and len(cut) >= 3  # both endings happen
    assert (np.argmax(data.next_obs[goal], -1) == 2).all() and (data.reward[goal] == 1).all()
    assert (np.argmax(data.next_obs[cut], -1) != 2).all() and (data.reward[cut] == 0).all()
    q_next = np.array([[0.3, 0.7]] * 40, np.float32)
    y = np.asarray(dqn.td_targets(jnp.asarray(q_next), jnp.asarray(q_next), jnp.asarray(data.reward),
                                  jnp.asarray(data.terminal), jnp.ones(2, bool), 0.9, 1.0))
    np.testing.assert_allclose(y[goal], 1.0)  # y = r at the goal
    np.testing.assert_allclose(y[cut], 0.9 * 0.7, rtol=1e-6)  # r + gamma max Q(s'): bootstrapped through


def test_the_gymnax_field_table_matches_the_installed_gymnax():
    pytest.importorskip("gymnax")
    import dataclasses

    import gymnax.environments.classic_control as classic

    from envs_mjx.gymnax import CLASSIC

    for module, fields in CLASSIC.items():
        floats = {f.name for f in dataclasses.fields(getattr(classic, module).EnvParams) if isinstance(f.default, float)}
        assert set(fields) == floats, module
