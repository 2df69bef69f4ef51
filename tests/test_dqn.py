"""DQN (algorithm 3) and DDQN (algorithm 4) against NumPy and plain-JAX references."""
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from algorithms import dqn
from algorithms.replay import Transition, uniform
from sles_jax.engine.config import Config, hparams

A = 5

KEY = jax.random.PRNGKey(9)  # the learners' update key (DQN and DDPG draw nothing from it)


def np_targets(q_next_online, q_next_target, r, term, mask, gamma, double):
    """Algorithms 3/4 written out per sample in NumPy."""
    y = np.empty(len(r))
    for j in range(len(r)):
        valid = np.flatnonzero(mask)
        if term[j]:
            y[j] = r[j]
        elif double:
            best = valid[np.argmax(q_next_online[j, valid])]
            y[j] = r[j] + gamma * q_next_target[j, best]
        else:
            y[j] = r[j] + gamma * np.max(q_next_online[j, valid])
    return y


@pytest.mark.parametrize("double", [0.0, 1.0])
def test_targets_match_numpy(double):
    rng = np.random.default_rng(0)
    qo, qt = rng.normal(size=(64, A)), rng.normal(size=(64, A))
    r, term = rng.normal(size=64), rng.random(64) < 0.3
    mask = np.array([1, 1, 0, 1, 0], bool)
    got = dqn.td_targets(jnp.asarray(qo, jnp.float32), jnp.asarray(qt, jnp.float32), jnp.asarray(r, jnp.float32),
                         jnp.asarray(term), jnp.asarray(mask), 0.9, double)
    np.testing.assert_allclose(got, np_targets(qo, qt, r, term, mask, 0.9, double), rtol=1e-5, atol=1e-5)


def test_dqn_and_ddqn_targets_differ_by_hand():
    # s': online Q = [1, 3], target Q = [10, 2]; r = 0.5, gamma = 0.5
    qo, qt = jnp.array([[1.0, 3.0]]), jnp.array([[10.0, 2.0]])
    args = (jnp.array([0.5]), jnp.array([False]), jnp.array([True, True]), 0.5)
    assert float(dqn.td_targets(qo, qt, *args[:2], args[2], args[3], 0.0)[0]) == pytest.approx(0.5 + 0.5 * 3)
    assert float(dqn.td_targets(qo, qt, *args[:2], args[2], args[3], 1.0)[0]) == pytest.approx(0.5 + 0.5 * 2)


def mlp_forward(params, x):
    """The Q-network written without flax: Dense-ReLU-Dense-ReLU-Dense."""
    p = params["params"]
    h = x.astype(jnp.float32)
    for i in range(2):
        h = jax.nn.relu(h @ p[f"Dense_{i}"]["kernel"] + p[f"Dense_{i}"]["bias"])
    return h @ p["Dense_2"]["kernel"] + p["Dense_2"]["bias"]


def random_batch(key, size, obs=4):
    k = jax.random.split(key, 5)
    return Transition(obs=jax.random.bernoulli(k[0], 0.5, (size, obs)).astype(jnp.uint8),
                      action=jax.random.randint(k[1], (size,), 0, A).astype(jnp.uint8),
                      reward=jax.random.normal(k[2], (size,)),
                      next_obs=jax.random.bernoulli(k[3], 0.5, (size, obs)).astype(jnp.uint8),
                      terminal=jax.random.bernoulli(k[4], 0.2, (size,)))


def assert_tree_close(a, b):
    jax.tree.map(lambda x, z: np.testing.assert_allclose(x, z, rtol=1e-5, atol=1e-6), a, b)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["dqn", "ddqn"])
def test_update_equals_plain_adam_on_mean_squared_td(algorithm):
    """One learner step == optax.adam on the batch-mean (y - Q)^2 of the first B samples, then soft update."""
    hp = hparams(Config(algorithm=algorithm, lr=3e-3, gamma=0.9, tau=0.1, batch_size=12))
    learner = dqn.make((8, 16), A)
    state = learner.init(jax.random.PRNGKey(0), jnp.zeros(4, jnp.uint8), hp)
    state = state._replace(target=jax.tree.map(lambda x: x * 0.5, state.params))  # make theta- differ
    batch = random_batch(jax.random.PRNGKey(1), 32)
    mask = jnp.arange(32) < 12
    new, td, loss = jax.jit(learner.update)(state, batch, jnp.ones(32), mask, jnp.ones(A, bool), hp, KEY)

    first = jax.tree.map(lambda x: x[:12], batch)
    y = np_targets(np.asarray(mlp_forward(state.params, first.next_obs)),
                   np.asarray(mlp_forward(state.target, first.next_obs)),
                   np.asarray(first.reward), np.asarray(first.terminal), np.ones(A, bool), 0.9,
                   algorithm == "ddqn")

    def ref_loss(params):
        q = mlp_forward(params, first.obs)[jnp.arange(12), first.action.astype(jnp.int32)]
        return jnp.mean((jnp.asarray(y, jnp.float32) - q) ** 2)

    ref_value, grads = jax.value_and_grad(ref_loss)(state.params)
    opt = optax.adam(3e-3)
    updates, _ = opt.update(grads, opt.init(state.params), state.params)
    ref_params = optax.apply_updates(state.params, updates)
    ref_target = jax.tree.map(lambda t, p: 0.9 * t + 0.1 * p, state.target, ref_params)

    assert float(loss) == pytest.approx(float(ref_value), rel=1e-5)
    assert_tree_close(new.params, ref_params)
    assert_tree_close(new.target, ref_target)
    np.testing.assert_allclose(np.asarray(td[:12]) ** 2, (y - np.asarray(mlp_forward(state.params, first.obs))[
        np.arange(12), np.asarray(first.action)]) ** 2, rtol=1e-4, atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("batch_size", [1, *(pytest.param(b, marks=pytest.mark.full) for b in (16, 45, 64))])
def test_masked_batch_equals_graph_compiled_for_that_batch(batch_size):
    """Batch size as data: B of max_batch=64 masked == an update compiled for exactly B, same sampled slots."""
    hp = hparams(Config(algorithm="ddqn", batch_size=batch_size))
    learner = dqn.make((64, 128), A)
    state = learner.init(jax.random.PRNGKey(2), jnp.zeros(4, jnp.uint8), hp)
    memory = uniform.init(jax.tree.map(lambda x: x[0], random_batch(jax.random.PRNGKey(0), 1)), 500)
    data = random_batch(jax.random.PRNGKey(3), 300)
    for i in range(300):
        memory = uniform.add(memory, jax.tree.map(lambda x: x[i], data))
    key = jax.random.PRNGKey(4)
    batch_max, _, w_max = uniform.sample(memory, key, 64)
    batch_b, _, w_b = uniform.sample(memory, key, batch_size)
    update = jax.jit(learner.update)
    masked, _, loss_masked = update(state, batch_max, w_max, jnp.arange(64) < batch_size, jnp.ones(A, bool), hp, KEY)
    exact, _, loss_exact = update(state, batch_b, w_b, jnp.ones(batch_size, bool), jnp.ones(A, bool), hp, KEY)
    assert float(loss_masked) == pytest.approx(float(loss_exact), rel=1e-5)
    assert_tree_close(masked, exact)


def test_greedy_ignores_invalid_actions():
    learner = dqn.make((8,), 4)
    params = learner.init(jax.random.PRNGKey(0), jnp.zeros(3), None).params
    obs = jnp.ones(3)
    full = int(learner.greedy(params, obs, jnp.ones(4, bool)))
    mask = jnp.ones(4, bool).at[full].set(False)
    assert int(learner.greedy(params, obs, mask)) != full


def test_chosen_gives_each_rows_entry_and_its_gradient_without_a_scatter():
    """``learner.chosen`` (the Q-value of the taken action, PPO's log-probability of it) against NumPy indexing:
    the same values, a gradient of 1 at the chosen entries only, a non-finite entry elsewhere in its row ignored;
    and its compiled gradient holds no scatter, where take_along_axis's does (XLA's deterministic GPU mode sorts
    it)."""
    from algorithms.learner import chosen

    rng = np.random.default_rng(3)
    q = rng.normal(size=(7, A)).astype(np.float32)
    q[2, 0], q[4, 1] = np.nan, -1e9  # not chosen below
    action = np.array([0, 4, 3, 2, 0, 1, 2])
    action[2], action[4] = 1, 0
    np.testing.assert_array_equal(np.asarray(chosen(jnp.asarray(q), jnp.asarray(action))), q[np.arange(7), action])
    grad = np.asarray(jax.grad(lambda v: jnp.sum(chosen(v, jnp.asarray(action))))(jnp.asarray(q)))
    want = np.zeros_like(q)
    want[np.arange(7), action] = 1.0
    np.testing.assert_array_equal(grad, want)
    for pick, scatters in ((chosen, False), (lambda v, a: jnp.take_along_axis(v, a[:, None], axis=-1)[:, 0], True)):
        loss = lambda v, a: jnp.sum(pick(v, a) ** 2)  # noqa: E731
        text = jax.jit(jax.grad(loss)).lower(jnp.asarray(q), jnp.asarray(action)).compile().as_text()
        assert (" scatter(" in text) == scatters
