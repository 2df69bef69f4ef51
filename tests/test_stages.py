"""The training step's stages (``sles_jax/engine/acting.py``, ``off_policy.py``, ``episodes.py``), each alone,
against independent references: Gymnasium's Pendulum-v1 for the environment stage and the greedy test, the
distributions of the warm-up draws, the replay memory's slots, the learning schedule, the NaN guard, the
restart on a terminal state."""
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sles_jax.engine import acting, agent_state, episodes, off_policy, train
from sles_jax.engine.config import Config, group_configs, stack_hparams


def loop_and_agent(seed=0, **kw):
    """A pendulum DDPG graph's Loop, one agent's hyperparameters and its initial state."""
    cfg = Config(**{"env": "pendulum", "algorithm": "ddpg", "max_torque": 2.0, "steps_per_episode": 20,
                    "episodes": 2, "warmup_steps": 8, "batch_size": 4, "hidden": (8, 8), "seed": seed, **kw})
    (static, _, (cfg,)), = group_configs([cfg])
    loop = train.loop_of(static)
    hp = jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams([cfg]))
    return loop, hp, agent_state.init_agent(loop, hp, jax.random.PRNGKey(seed))


def act(loop, agent, hp, t, key):
    """The act stage for an agent's one actor."""
    return acting.act(loop, agent.learner.params, agent_state.actor_of(agent), agent.discovered, hp, t, key)


def test_env_step_is_gymnasiums_pendulum_and_rewards_as_it_does():
    loop, hp, agent = loop_and_agent()
    gym = gymnasium.make("Pendulum-v1").unwrapped
    gym.reset(seed=0)
    gym.state = np.array([float(agent.env_state.theta), float(agent.env_state.theta_dot)])
    for a in (0.5, -1.0, 0.25, 1.0):  # the learner's [-1, 1] action, scaled onto +-2 N*m
        stepped = acting.env_step(loop, agent_state.actor_of(agent), hp, jnp.array([a]), jax.random.PRNGKey(0))
        obs, reward, *_ = gym.step(np.array([2.0 * a]))
        np.testing.assert_allclose(stepped.next_obs, obs, atol=1e-5)
        np.testing.assert_allclose(stepped.reward, reward, rtol=1e-5, atol=1e-5)
        assert not bool(stepped.terminal) and not bool(stepped.reached)
        agent = agent._replace(env_state=stepped.env_state, obs=stepped.next_obs)


def test_act_draws_uniform_warmup_actions_then_explores():
    """With random_warmup, the steps before warmup_steps act U[-1, 1] (a KS test over 4 000 keys); from
    warmup_steps on, the action is the exploration method's on the learner's (here 'none': the actor itself)."""
    from scipy import stats

    loop, hp, agent = loop_and_agent(random_warmup=True, exploration="none")
    keys = jax.random.split(jax.random.PRNGKey(3), 4000)
    during = jax.vmap(lambda k: act(loop, agent, hp, jnp.int32(0), k).action[0])(keys)
    assert stats.kstest(np.asarray(during), stats.uniform(-1, 2).cdf).pvalue > 1e-3
    greedy = loop.learner.greedy(agent.learner.params, agent_state.features(loop, agent.obs, None, hp, agent.discovered),
                                 None)
    after = jax.vmap(lambda k: act(loop, agent, hp, jnp.int32(8), k).action)(keys[:5])
    np.testing.assert_array_equal(after, jnp.broadcast_to(greedy, after.shape))
    plain_loop, plain_hp, plain = loop_and_agent(exploration="none")  # without it: the same action at step 0
    np.testing.assert_array_equal(act(plain_loop, plain, plain_hp, jnp.int32(0), keys[0]).action, greedy)


def test_store_writes_the_transition_into_the_next_slot():
    loop, hp, agent = loop_and_agent()
    acted = act(loop, agent, hp, jnp.int32(0), jax.random.PRNGKey(1))
    stepped = acting.env_step(loop, agent_state.actor_of(agent), hp, acted.action, jax.random.PRNGKey(2))
    item = acting.transition(loop, agent_state.actor_of(agent), agent.step, hp, acted, stepped)
    replay = off_policy.store(loop, agent.replay, item, hp)
    assert int(replay.size) == 1 and int(replay.pos) == 1
    np.testing.assert_array_equal(replay.data.obs[0], agent.obs)
    np.testing.assert_array_equal(replay.data.next_obs[0], stepped.next_obs)
    np.testing.assert_array_equal(replay.data.action[0], acted.action)
    assert float(replay.data.reward[0]) == float(stepped.reward)


@pytest.mark.slow
def test_learn_takes_a_step_only_after_the_warmup_and_every_train_every_th_step():
    loop, hp, agent = loop_and_agent(train_every=3)
    replay = agent.replay
    for t in range(8):  # fill 8 slots with the agent's own steps
        acted = act(loop, agent, hp, jnp.int32(t), jax.random.PRNGKey(t))
        stepped = acting.env_step(loop, agent_state.actor_of(agent), hp, acted.action, jax.random.PRNGKey(100 + t))
        replay = off_policy.store(loop, replay, acting.transition(loop, agent_state.actor_of(agent), agent.step, hp, acted, stepped),
                             hp)
        agent = agent._replace(env_state=stepped.env_state, obs=stepped.next_obs)
    moved = []
    for t in (7, 8, 9, 10, 11):
        learner, _, loss = off_policy.learn(loop, agent, replay, jax.random.PRNGKey(t), hp, jnp.int32(t))
        same = all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(learner.params),
                                                         jax.tree.leaves(agent.learner.params)))
        moved.append(not same)
        assert np.isnan(loss) == same
    assert moved == [False, True, False, False, True]  # warm-up 8, then every 3rd step


def test_guard_freezes_a_diverged_agent_at_its_last_finite_parameters():
    loop, hp, before = loop_and_agent()
    after = before._replace(learner=before.learner._replace(
        params=jax.tree.map(lambda x: x + 1.0, before.learner.params)))
    agent, r, loss = off_policy.guard(loop, before, after, jnp.float32(-1.0), jnp.float32(jnp.nan), jnp.int32(9))
    assert int(agent.diverged_at) == 9 and np.isnan(r) and np.isnan(loss)
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(agent.learner.params),
                                                     jax.tree.leaves(before.learner.params)))
    fine, r, loss = off_policy.guard(loop, before, after, jnp.float32(-1.0), jnp.float32(0.5), jnp.int32(9))
    assert int(fine.diverged_at) == -1 and float(r) == -1.0 and float(loss) == 0.5
    # once frozen, always frozen, whatever the later loss
    later, _, loss = off_policy.guard(loop, agent, after, jnp.float32(-1.0), jnp.float32(0.5), jnp.int32(10))
    assert int(later.diverged_at) == 9 and np.isnan(loss)


def test_restart_resets_the_task_after_a_terminal_state_only():
    cfg = Config(env="chain", algorithm="ddqn", reward="sparse", chain_length=3, steps_per_episode=10, episodes=1,
                 warmup_steps=4,
                 batch_size=2, hidden=(4, 4))
    (static, _, (cfg,)), = group_configs([cfg])
    loop = train.loop_of(static)
    hp = jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams([cfg]))
    agent = agent_state.init_agent(loop, hp, jax.random.PRNGKey(0))
    right = jnp.int32(1)
    for _ in range(2):  # two steps right reach the end of a 3-cell corridor
        stepped = acting.env_step(loop, agent_state.actor_of(agent), hp, right, jax.random.PRNGKey(0))
        env_state, obs, _ = acting.restart(loop, hp, stepped, jnp.int32(-1), jax.random.PRNGKey(1))
        agent = agent._replace(env_state=env_state, obs=obs)
        if not bool(stepped.terminal):
            np.testing.assert_array_equal(obs, stepped.next_obs)
    assert bool(stepped.terminal) and float(stepped.reward) == 1.0
    np.testing.assert_array_equal(stepped.next_obs, [0, 0, 1])
    np.testing.assert_array_equal(obs, [1, 0, 0])  # restarted


@pytest.mark.parametrize("seed", [0, 1])
def test_evaluate_returns_what_gymnasium_gives_the_same_greedy_policy(seed):
    """The greedy test episode's return (20 steps) equals Pendulum-v1's summed rewards when Gymnasium's own
    environment is driven by the same actor from the same start."""
    loop, hp, agent = loop_and_agent(seed)
    tests = episodes.evaluate(loop, agent, hp)
    ret, first, solved = tests["eval_return"], tests["eval_steps_to_success"], tests["eval_solved"]
    key = jax.random.split(jax.random.fold_in(agent.key, agent_state.EVAL_STREAM), 1)[0]
    start, _ = loop.env.reset(loop.env.params_from(loop.static, hp), jax.random.split(key)[0])
    gym = gymnasium.make("Pendulum-v1").unwrapped
    obs, _ = gym.reset(seed=0)
    gym.state = np.array([float(start.theta), float(start.theta_dot)])
    obs, total = gym._get_obs(), 0.0
    for _ in range(20):
        a = loop.learner.greedy(agent.learner.params, agent_state.features(loop, jnp.asarray(obs, jnp.float32), None, hp,
                                                                      agent.discovered), None)
        obs, r, *_ = gym.step(2.0 * np.asarray(a))
        total += r
    np.testing.assert_allclose(float(ret[0]), total, rtol=1e-4)
    assert int(first[0]) == -1 and not bool(solved[0])  # 20 steps from a random start: not upright


def _env_with(env, **calls):
    """Environment module ``env`` with some of its calls replaced (a test's start, say)."""
    import types
    return types.SimpleNamespace(**({k: getattr(env, k) for k in dir(env) if not k.startswith("__")} | calls))


def _greedy_fixed(loop, action):
    """``loop`` whose greedy policy always takes ``action`` (in the learner's [-1, 1] scale)."""
    fixed = jnp.asarray(action, jnp.float32)
    return loop._replace(learner=loop.learner._replace(greedy=lambda params, inputs, mask: fixed))


@pytest.mark.parametrize("theta0, torque, reward", [(0.002, 0.0, "shaped"), (-0.01, 0.3, "nonshaped"),
                                                    (3.0, 1.0, "shaped")])
def test_test_upright_share_is_gymnasiums_steps_within_one_degree(theta0, torque, reward):
    """``eval_upright``: the share of the test's steps whose reached state lies within 1 degree of upright, counted
    on Gymnasium's Pendulum-v1 from the same start under the same constant torque (a pendulum let go just off
    the top stays up for some steps, then falls); with the non-shaped reward it is eq. 3.7's return rescaled."""
    loop, hp, agent = loop_and_agent(0, steps_per_episode=60, eval_episodes=1, reward=reward)
    start = loop.env.State(jnp.float32(theta0), jnp.float32(0.0))
    env = _env_with(loop.env, reset=lambda params, key: (start, loop.env.observe(start)))
    tests = episodes.evaluate(_greedy_fixed(loop._replace(env=env), [torque / 2.0]), agent, hp)
    gym = gymnasium.make("Pendulum-v1").unwrapped
    gym.reset(seed=0)
    gym.state = np.array([theta0, 0.0])
    upright = 0
    for _ in range(60):
        gym.step(np.array([torque]))
        upright += abs((gym.state[0] + np.pi) % (2 * np.pi) - np.pi) <= np.deg2rad(1.0)
    assert float(tests["eval_upright"][0]) == pytest.approx(upright / 60, abs=1e-6)
    assert int(tests["eval_steps"][0]) == 60
    assert upright == 0 if theta0 == 3.0 else 0 < upright < 60
    if reward == "nonshaped":  # +1 a step within 1 degree, else -1
        assert float(tests["eval_return"][0]) == pytest.approx(2 * upright - 60, abs=1e-4)


def _rover_graph(steps: int, tests: int):
    from envs_mjx import rover
    cfg = Config(env="rover", algorithm="ddpg", reward="hybrid", steps_per_episode=steps, episodes=1,
                 eval_episodes=tests, warmup_steps=8, batch_size=4, hidden=(8, 8))
    (static, _, (cfg,)), = group_configs([cfg])
    loop = train.loop_of(static)
    hp = jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams([cfg]))
    agent = jax.jit(lambda key: agent_state.init_agent(loop, hp, key))(jax.random.PRNGKey(0))
    return loop, hp, agent, rover.params_from(static, hp)


def _evaluated(loop, agent, hp) -> dict:
    """``episodes.evaluate`` compiled (run op by op, the rover's takes seconds)."""
    return jax.jit(lambda a, h: episodes.evaluate(loop, a, h))(agent, hp)


@pytest.mark.slow
@pytest.mark.full  # three rover graphs compiled (about 10 s); the wrap test below keeps the rover's stats in the default tier
def test_rover_test_stats_tell_a_spin_in_place_from_driving_and_from_dithering():
    """The rover's ``eval_turn`` and ``eval_away``: turning on the spot (the simple rover's full turn rate,
    pi rad/s) gives 0.1 pi rad per 0.1 s step and no distance from the start; driving straight on turns
    nothing and moves off, as far as the poses stepped here by hand say; steering left and right about a
    heading at full rate nets almost no turn. The claims' ``spun`` counts the first alone."""
    from envs_mjx import rover
    from sles_jax.thesis.measures import spun
    loop, hp, agent, params = _rover_graph(50, 3)
    spin = _evaluated(_greedy_fixed(loop, [0.0, 1.0]), agent, hp)
    np.testing.assert_allclose(spin["eval_turn"], 0.1 * np.pi, rtol=1e-5)
    np.testing.assert_allclose(spin["eval_away"], 0.0, atol=1e-6)
    drive = _evaluated(_greedy_fixed(loop, [1.0, 0.0]), agent, hp)
    np.testing.assert_allclose(drive["eval_turn"], 0.0, atol=1e-6)
    keys = jax.random.split(jax.random.fold_in(agent.key, agent_state.EVAL_STREAM), 3)
    @jax.jit
    def poses(key):  # the 50 poses driving straight on from the test's start
        def forward(state, _):
            state = rover.step(params, state, jnp.array([1.0, 0.0]), key)[0]
            return state, state.pose
        start = rover.reset(params, jax.random.split(key)[0])[0]
        return start.pose, jax.lax.scan(forward, start, None, 50)[1]

    for e, key in enumerate(keys):
        start, path = map(np.asarray, poses(key))
        away = np.linalg.norm(path[:, :2] - start[:2], axis=1)
        assert float(drive["eval_away"][e]) == pytest.approx(away.mean(), rel=1e-4)
    # toward heading 0 at full turn rate: compass y is -sin(yaw) (sensors.compass), so turn by its sign
    steer = lambda params, inputs, mask: jnp.stack([0.0, jnp.sign(inputs[8])]).astype(jnp.float32)
    dither = _evaluated(loop._replace(learner=loop.learner._replace(greedy=steer)), agent, hp)
    assert (np.abs(dither["eval_turn"] * 50) <= 1.1 * np.pi + 1e-5).all()  # to heading 0 (<= pi), then to and fro
    curves = {k: np.stack([spin[k], drive[k], dither[k]])[:, None] for k in ("eval_turn", "eval_away", "eval_steps")}
    np.testing.assert_array_equal(spun(curves)[:, 0], [[True] * 3, [False] * 3, [False] * 3])


def test_rover_turn_is_the_heading_change_wrapped_through_pi():
    from envs_mjx import rover
    _, _, _, params = _rover_graph(10, 1)
    state = lambda x, y, yaw: rover.State(jnp.array([x, y, yaw], jnp.float32), jnp.zeros(2), None)
    stats = rover.test_stats(params, state(1.0, 1.0, 0.0), state(1.0, 2.0, 3.1), state(2.0, 2.0, -3.1), None)
    assert float(stats["turn"]) == pytest.approx(2 * np.pi - 6.2, abs=1e-5)  # left through pi, not 6.2 right
    assert float(stats["away"]) == pytest.approx(np.sqrt(2.0), abs=1e-6)


def test_test_stats_stop_at_a_terminal_state():
    """On a corridor that ends after 2 steps right (``chain``, terminal), a statistic is the mean over those 2
    steps only (the cell reached: 1, then 2) and ``eval_steps`` counts 2, whatever the episode's length."""
    from envs_mjx import chain
    cfg = Config(env="chain", algorithm="ddqn", reward="sparse", chain_length=3, steps_per_episode=10, episodes=1,
                 warmup_steps=4, batch_size=2, hidden=(4, 4), eval_episodes=2)
    (static, _, (cfg,)), = group_configs([cfg])
    loop = train.loop_of(static)
    hp = jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams([cfg]))
    agent = agent_state.init_agent(loop, hp, jax.random.PRNGKey(0))
    env = _env_with(chain, test_stats=lambda params, start, state, next_state, next_obs: {
        "cell": next_state.cell.astype(jnp.float32)})
    right = loop._replace(env=env, learner=loop.learner._replace(greedy=lambda params, inputs, mask: jnp.int32(1)))
    tests = episodes.evaluate(right, agent, hp)
    np.testing.assert_array_equal(tests["eval_steps"], [2, 2])
    np.testing.assert_allclose(tests["eval_cell"], [1.5, 1.5])
    skipped = episodes._no_evaluation(right, agent, hp)
    assert set(skipped) == set(tests) and np.isnan(skipped["eval_cell"]).all()
    assert (skipped["eval_steps"] == -1).all() and not skipped["eval_solved"].any()
