"""n-step returns (``algorithms/replay/nstep.py``) against a NumPy loop over the same ring: episode ends
(terminal states, truncations, the end of the window) inside the window, the newest slots, actors, HER's
recomputed rewards; and the learners' targets with the n-step discount."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms.replay import Transition, nstep, uniform
from sles_jax.engine.config import Config, hparams

T, GAMMA = 6, 0.9


def filled_ring(actors, steps=40, capacity=64, seed=0):
    """``steps`` steps of ``actors`` actors; rewards random, episodes of ``T`` steps with terminal states and
    truncations at random steps inside them; obs of (actor a, step s) encode 1000 a + s."""
    rng = np.random.default_rng(seed)
    ring = uniform.init(Transition(jnp.zeros(1), jnp.int32(0), jnp.float32(0), jnp.zeros(1), jnp.bool_(False),
                                   done=jnp.bool_(False)), capacity)
    for s in range(steps):
        code = np.array([[1000.0 * a + s] for a in range(actors)], np.float32)
        terminal = rng.random(actors) < 0.15
        done = terminal | (rng.random(actors) < 0.1) | (s % T == T - 1)
        step = Transition(jnp.asarray(code), jnp.zeros(actors, jnp.int32), jnp.asarray(rng.normal(size=actors),
                                                                                        jnp.float32),
                          jnp.asarray(code + 0.5), jnp.asarray(terminal), done=jnp.asarray(done))
        ring = uniform.add_many(ring, step)
    return ring


def reference(ring, i, n, actors, reward=None):
    """The n-step sample of slot ``i`` by a loop: sum until n steps, an episode end, or the newest slot."""
    data = jax.tree.map(np.asarray, ring.data)
    capacity, pos = len(data.reward), int(ring.pos)
    reward = data.reward if reward is None else reward
    total, slot, m = 0.0, i, 0
    while True:
        total += GAMMA ** m * reward[slot]
        m += 1
        following = (slot + actors) % capacity
        newest = (pos - 1 - slot) % capacity < actors  # nothing of this actor written after it
        if data.done[slot] or m == n or newest:
            return total, data.next_obs[slot, 0], data.terminal[slot], GAMMA ** m
        slot = following


@pytest.mark.parametrize("actors, steps", [(1, 40), pytest.param(1, 90, marks=pytest.mark.slow),  # 90 x 1 and 40 x 2
                                           pytest.param(2, 40, marks=pytest.mark.slow)])  # wrap the 64 slots
@pytest.mark.parametrize("n", [1, 3, 5])
def test_n_step_samples_equal_a_numpy_loop(actors, steps, n):
    ring = filled_ring(actors, steps)
    idx = jnp.arange(int(ring.size))
    batch = uniform.gather(ring, idx)
    hp = jax.tree.map(jnp.asarray, hparams(Config(n_step=n, gamma=GAMMA)))
    out = nstep.returns(ring, batch, idx, hp, 5, actors)
    for i in range(int(ring.size)):
        r, nxt, term, disc = reference(ring, i, n, actors)
        np.testing.assert_allclose(out.reward[i], r, rtol=1e-5, atol=1e-6)
        assert out.next_obs[i, 0] == nxt and bool(out.terminal[i]) == bool(term)
        np.testing.assert_allclose(out.discount[i], disc, rtol=1e-6)
    if n == 1:  # one step is the stored transition itself
        np.testing.assert_array_equal(out.reward, batch.reward)
        np.testing.assert_array_equal(out.next_obs, batch.next_obs)
    else:
        assert (np.asarray(out.discount) < GAMMA - 1e-6).any()  # some windows do span several steps


def test_a_relabelled_sample_sums_rewards_recomputed_for_its_goal():
    ring = filled_ring(1)
    idx = jnp.arange(int(ring.size))
    goal = jnp.full((len(idx), 1), 7.5)  # reached by the step whose next obs is 7.5
    batch = uniform.gather(ring, idx)._replace(goal=goal)
    relabelled = jnp.arange(len(idx)) % 2 == 0
    hp = jax.tree.map(jnp.asarray, hparams(Config(n_step=4, gamma=GAMMA)))
    fn = lambda o, a, o2, g: jnp.where(jnp.all(o2 == g), 0.0, -1.0)  # noqa: E731
    # the first step's reward is recomputed by HER's relabelling itself; here the window's
    batch = batch._replace(reward=jnp.where(relabelled, jax.vmap(fn)(batch.obs, batch.action, batch.next_obs, goal),
                                            batch.reward))
    out = nstep.returns(ring, batch, idx, hp, 4, 1, relabelled, fn)
    again = np.where(np.asarray(ring.data.next_obs[:, 0]) == 7.5, 0.0, -1.0)
    for i in range(len(idx)):
        want = reference(ring, i, 4, 1, reward=again if i % 2 == 0 else None)[0]
        np.testing.assert_allclose(out.reward[i], want, rtol=1e-5, atol=1e-6)


def test_learners_bootstrap_with_the_samples_discount():
    from algorithms import dqn

    q_next = jnp.array([[1.0, 3.0], [2.0, 0.5]])
    y = dqn.td_targets(q_next, q_next, jnp.array([1.0, 1.0]), jnp.array([False, True]), jnp.ones((2, 2), bool),
                       jnp.array([0.9 ** 3, 0.9 ** 2]), 0.0)
    np.testing.assert_allclose(y, [1.0 + 0.729 * 3.0, 1.0], rtol=1e-6)  # terminal: nothing bootstrapped


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["ddqn", pytest.param("sac", marks=pytest.mark.full)])  # DDPG and TD3 bootstrap as SAC, less its entropy term
def test_n_step_learners_train_in_the_loop(algorithm):
    from sles_jax.engine import train
    from sles_jax.engine.config import group_configs, stack_hparams

    env = {"env": "bitflip", "n": 3} if algorithm == "ddqn" else {"env": "pendulum"}
    cfg = Config(algorithm=algorithm, n_step=3, hidden=(8, 8), episodes=2, steps_per_episode=20, batch_size=8,
                 warmup_steps=8, **env)
    (static, _, configs), = group_configs([cfg])
    run = train.make_train(static)
    hp = jax.tree.map(jnp.asarray, stack_hparams(configs))
    carry = run.init(hp, jax.vmap(jax.random.PRNGKey)(hp.seed))
    carry, metrics = run.chunk(carry, hp)
    assert np.isfinite(np.asarray(metrics["loss"])).all()
    assert np.asarray(carry.agents.replay.data.done[0, 19]) and not np.asarray(carry.agents.replay.data.done[0, 5])


def test_n_step_refuses_rollout_learners_and_store_time_copies():
    from sles_jax.engine.config import ConfigError, group_configs

    with pytest.raises(ConfigError, match="invalid n_step 3: ppo learns from rollouts"):
        group_configs([Config(algorithm="ppo", env="pendulum", n_step=3)])
    with pytest.raises(ConfigError, match="invalid n_step 3: with her_store_k 4 the ring holds copies"):
        group_configs([Config(hindsight="her", her_store_k=4, n_step=3)])
    with pytest.raises(ConfigError, match="n_step"):
        group_configs([Config(n_step=0)])
