"""DDPG (algorithm 5): critic target by hand, both gradients against NumPy finite differences."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms import actor_critic, ddpg
from algorithms.replay import Transition
from sles_jax.engine.config import Config, hparams

KEY = jax.random.PRNGKey(9)  # the learners' update key (DQN and DDPG draw nothing from it)


def np_dense(p, x):
    return x @ np.asarray(p["kernel"], np.float64) + np.asarray(p["bias"], np.float64)


def np_actor(params, s):
    p = params["params"]
    h = np.maximum(np_dense(p["Dense_0"], s), 0)
    h = np.maximum(np_dense(p["Dense_1"], h), 0)
    return np.tanh(np_dense(p["Dense_2"], h))


def np_critic(params, s, a, action_layer=1):
    """Two ReLU layers and a linear output; the action joins after ``action_layer`` of them (DDPG: the state
    through layer 1, the action joining at layer 2, Lillicrap et al.; TD3 and SAC: at the input)."""
    p = params["params"]
    h = s
    for i in range(2):
        h = np.concatenate([h, a], -1) if i == action_layer else h
        h = np.maximum(np_dense(p[f"Dense_{i}"], h), 0)
    return np_dense(p["Dense_2"], h)[..., 0]


def flat(tree):
    leaves, treedef = jax.tree.flatten(tree)
    return leaves, treedef


def fd_grad(f, tree, eps=1e-6):
    """Central finite differences of scalar f(tree) w.r.t. every leaf, in float64."""
    leaves, treedef = flat(jax.tree.map(lambda x: np.asarray(x, np.float64), tree))
    grads = []
    for i, leaf in enumerate(leaves):
        g = np.zeros_like(leaf)
        for j in np.ndindex(leaf.shape):
            for sign in (1, -1):
                bumped = [x.copy() for x in leaves]
                bumped[i][j] += sign * eps
                g[j] += sign * f(jax.tree.unflatten(treedef, bumped)) / (2 * eps)
        grads.append(g)
    return jax.tree.unflatten(treedef, grads)


def setup(l2=0.0, batch_size=3):
    hp = hparams(Config(algorithm="ddpg", gamma=0.9, tau=0.2, actor_lr=1e-2, critic_lr=1e-2, l2=l2,
                        batch_size=batch_size))
    learner = ddpg.make((4, 3), 2)
    state = learner.init(jax.random.PRNGKey(0), jnp.zeros(3), hp)
    k = jax.random.split(jax.random.PRNGKey(1), 4)
    batch = Transition(obs=jax.random.normal(k[0], (5, 3)), action=jax.random.uniform(k[1], (5, 2), minval=-1),
                       reward=jax.random.normal(k[2], (5,)), next_obs=jax.random.normal(k[3], (5, 3)),
                       terminal=jnp.array([False, True, False, False, False]))
    return hp, learner, state, batch


@pytest.mark.slow
def test_critic_target_by_hand():
    """Target networks with zero kernels: Q'(s', mu'(s')) is the critic's output bias c, so y = r + gamma c."""
    hp, learner, state, batch = setup()
    zero = jax.tree.map(jnp.zeros_like, state.target)
    zero["critic"]["params"]["Dense_2"]["bias"] = jnp.array([2.5])
    state = state._replace(target=zero)
    _, td, _ = jax.jit(learner.update)(state, batch, jnp.ones(5), jnp.arange(5) < 3, None, hp, KEY)
    q = np_critic(state.params["critic"], np.asarray(batch.obs, np.float64), np.asarray(batch.action, np.float64))
    y = np.asarray(batch.reward) + 0.9 * np.where(np.asarray(batch.terminal), 0.0, 2.5)
    np.testing.assert_allclose(np.asarray(td) + q, y, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("l2", [0.0, 0.01])
def test_gradients_match_finite_differences(l2):
    """Adam's first moment after one step is 0.1 * gradient: recover both gradients and check them."""
    hp, learner, state, batch = setup(l2=l2)
    new, _, loss = jax.jit(learner.update)(state, batch, jnp.ones(5), jnp.arange(5) < 3, None, hp, KEY)
    s, a, r = (np.asarray(x, np.float64)[:3] for x in (batch.obs, batch.action, batch.reward))
    s2, done = np.asarray(batch.next_obs, np.float64)[:3], np.asarray(batch.terminal)[:3]
    y = r + 0.9 * (1 - done) * np_critic(state.target["critic"], s2, np_actor(state.target["actor"], s2))

    def critic_loss(p):
        kernels = sum(np.sum(p["params"][f"Dense_{i}"]["kernel"] ** 2) for i in range(3))
        return np.mean((y - np_critic(p, s, a)) ** 2) + l2 * kernels

    assert float(loss) == pytest.approx(critic_loss(jax.tree.map(np.asarray, state.params["critic"])), rel=1e-4)
    critic_grad = jax.tree.map(lambda m: np.asarray(m) / 0.1, new.critic_opt.mu)
    jax.tree.map(lambda g, e: np.testing.assert_allclose(g, e, rtol=2e-3, atol=2e-5),
                 critic_grad, fd_grad(critic_loss, state.params["critic"]))

    # the actor ascends Q(s, mu(s)) through the critic *after* its update: grad_a Q * grad_theta mu
    updated_critic = new.params["critic"]
    actor_loss = lambda p: -np.mean(np_critic(updated_critic, s, np_actor(p, s)))
    actor_grad = jax.tree.map(lambda m: np.asarray(m) / 0.1, new.actor_opt.mu)
    jax.tree.map(lambda g, e: np.testing.assert_allclose(g, e, rtol=2e-3, atol=2e-5),
                 actor_grad, fd_grad(actor_loss, state.params["actor"]))


def test_targets_soft_update_both_networks():
    hp, learner, state, batch = setup()
    new, _, _ = jax.jit(learner.update)(state, batch, jnp.ones(5), jnp.arange(5) < 3, None, hp, KEY)
    expected = jax.tree.map(lambda t, p: 0.8 * t + 0.2 * p, state.target, new.params)
    jax.tree.map(lambda x, e: np.testing.assert_allclose(x, e, rtol=1e-6, atol=1e-7), new.target, expected)


def test_actor_output_in_range_and_l2_penalty():
    _, learner, state, _ = setup()
    out = learner.greedy(state.params, jnp.full((7, 3), 50.0), None)
    assert out.shape == (7, 2) and float(jnp.abs(out).max()) <= 1.0
    p = state.params["critic"]["params"]
    by_hand = sum(float(jnp.sum(p[f"Dense_{i}"]["kernel"] ** 2)) for i in range(3))
    assert float(actor_critic.l2_penalty(state.params["critic"])) == pytest.approx(by_hand, rel=1e-6)


@pytest.mark.slow
def test_ddpg_learns_the_pendulum_with_the_thesis_defaults(tmp_path):
    """Table 3.1's DDPG (tau 0.001, EGC, 128 warm-up steps; hidden 64/64 for CI).  Measured on the 2-core AMD
    EPYC: learning -526/-547/-345, frozen -737/-691/-704 (100-step test episodes); with tau 1e-4
    -722/-714/-649."""
    from learning_check import learned_vs_frozen

    learned, frozen = learned_vs_frozen(tmp_path, "ddpg")
    assert learned.mean() >= -550 and learned.min() > frozen.max(), (learned, frozen)
