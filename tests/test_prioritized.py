"""PPROP and PRANK (Schaul et al. 2015) against their formulas; the sum tree's drift guard."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms.replay import Transition, prioritized, sumtree, uniform
from sles_jax.engine.config import Config, hparams

CHI2_P001 = {7: 24.3, 9: 27.9, 15: 37.7}  # chi-square critical values, p = 0.001


def hp(**kw):
    return jax.tree.map(jnp.asarray, hparams(Config(**{"replay": "pprop", **kw})))


def item(i):
    return Transition(obs=jnp.full((2,), i, jnp.float32), action=jnp.int32(0), reward=jnp.float32(i),
                      next_obs=jnp.zeros(2), terminal=jnp.bool_(False), goal=jnp.zeros((0,)), step=jnp.int32(0))


def filled(count, capacity, h):
    state = prioritized.init(item(0), capacity)
    for i in range(count):
        state = prioritized.add(state, item(i), h)
    return state


def with_priorities(p, h):
    """A memory whose slot i has TD error p[i] - eps."""
    state = filled(len(p), len(p), h)
    idx = jnp.arange(len(p))
    return prioritized.update(state, idx, jnp.asarray(p) - prioritized.EPS, jnp.ones(len(p), bool), h)


def draw(state, h, count=40000, progress=0.0):
    _, idx, w = jax.jit(prioritized.sample, static_argnums=2)(state, jax.random.PRNGKey(0), count, h, progress)
    return np.asarray(idx), np.asarray(w)


def chi2(counts, probs):
    expected = probs * counts.sum()
    return ((counts - expected) ** 2 / expected).sum()


def test_proportional_distribution_and_weights():
    p = np.array([0.1, 0.5, 1.0, 2.0, 0.05, 3.0, 0.7, 1.5])
    h = hp(per_alpha=0.6, per_beta0=0.4)
    state = with_priorities(p, h)
    idx, w = draw(state, h)
    probs = p**0.6 / (p**0.6).sum()
    assert chi2(np.bincount(idx, minlength=8), probs) < CHI2_P001[7]
    # w_i = (N P(i))^-beta / max_k w_k, beta = beta0 at the start
    expected_w = (8 * probs) ** -0.4 / ((8 * probs) ** -0.4).max()
    np.testing.assert_allclose(w, expected_w[idx], rtol=1e-5)
    _, w_end = draw(state, h, progress=1.0)  # beta annealed to 1
    np.testing.assert_allclose(w_end, ((8 * probs) ** -1.0 / ((8 * probs) ** -1.0).max())[idx], rtol=1e-5)


@pytest.mark.slow
def test_alpha_zero_draws_exactly_what_expr_draws():
    h = hp(per_alpha=0.0)
    state = filled(37, 64, h)
    state = prioritized.update(state, jnp.arange(10), jnp.linspace(0.1, 9, 10), jnp.ones(10, bool), h)
    key = jax.random.PRNGKey(5)
    _, idx_p, w_p = prioritized.sample(state, key, 500, h, 0.3)
    _, idx_u, _ = uniform.sample(state.ring, key, 500)
    np.testing.assert_array_equal(idx_p, idx_u)
    np.testing.assert_array_equal(w_p, 1.0)


def test_expr_agents_get_alpha_zero():
    assert float(hparams(Config(replay="expr", per_alpha=0.6)).per_alpha) == 0.0
    assert float(hparams(Config(replay="pprop", per_alpha=0.6)).per_alpha) == pytest.approx(0.6)


def test_new_transitions_enter_at_max_priority_and_updates_respect_the_mask():
    h = hp(per_alpha=1.0)
    state = filled(4, 8, h)
    np.testing.assert_allclose(sumtree.leaves(state.trees)[:4], 1.0)  # initial max priority 1
    state = prioritized.update(state, jnp.array([0, 1, 2]), jnp.array([5.0, -0.5, 9.0]),
                               jnp.array([True, True, False]), h)
    leaves = np.asarray(sumtree.leaves(state.trees))
    np.testing.assert_allclose(leaves[:4], [5.0, 0.5, 1.0, 1.0], rtol=1e-5)  # |delta| + eps; masked slot 2 kept
    assert float(state.max_priority) == pytest.approx(5.0, rel=1e-5)
    state = prioritized.add(state, item(9), h)
    assert float(sumtree.leaves(state.trees)[4]) == pytest.approx(5.0, rel=1e-5)
    assert float(sumtree.total(state.trees)) == pytest.approx(leaves.sum() + 5.0, rel=1e-5)


def test_a_slot_drawn_inside_and_outside_the_batch_takes_its_new_priority():
    """A graph draws ``max_batch`` samples and an agent uses its first B: an unused draw of a used slot must
    not undo the slot's new priority, and every write to a slot must agree, so no scatter order matters (on
    a GPU without deterministic ops the order of repeated indices varies run to run)."""
    h = hp(per_alpha=1.0)
    state = filled(4, 8, h)
    indices, mask = jnp.array([2, 0, 2, 2, 3]), jnp.array([True, True, False, False, False])
    td = jnp.array([5.0, 3.0, 7.0, 8.0, 9.0])  # draws 2-4 are outside the batch: their TD errors are not used
    out = prioritized.update(state, indices, td, mask, h)
    np.testing.assert_allclose(np.asarray(sumtree.leaves(out.trees))[:4], [3.0, 1.0, 5.0, 1.0], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(out.priority)[[0, 2, 3]], [3.0, 5.0, 1.0], rtol=1e-5)  # 3: as added
    # the same update with the draws in any order: bit for bit the same memory
    for order in ([4, 3, 2, 1, 0], [2, 4, 0, 3, 1]):
        first = jnp.argsort(~mask[jnp.array(order)], stable=True)  # keep the used draws a prefix
        perm = jnp.array(order)[first]
        other = prioritized.update(state, indices[perm], td[perm], mask[perm], h)
        for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(other)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_rank_based_distribution_after_reranking():
    p = np.array([0.3, 2.0, 0.01, 0.9, 5.0, 0.2, 1.1, 0.05])
    h = hp(replay="prank", per_alpha=0.7)
    state = prioritized.end_episode(with_priorities(p, h), h)
    rank = np.empty(8)
    rank[np.argsort(-p)] = np.arange(1, 9)
    probs = (1 / rank) ** 0.7 / ((1 / rank) ** 0.7).sum()
    idx, _ = draw(state, h)
    assert chi2(np.bincount(idx, minlength=8), probs) < CHI2_P001[7]
    # PPROP agents' trees are left alone by the re-ranking
    h_prop = hp(per_alpha=0.7)
    s = with_priorities(p, h_prop)
    jax.tree.map(np.testing.assert_array_equal, prioritized.end_episode(s, h_prop).trees, s.trees)


def naive_incremental_root(leaf_updates, capacity):
    """What an incremental float32 tree's root would hold: the root += new - old per update."""
    leaves = np.zeros(capacity, np.float32)
    root = np.float32(0)
    for idx, val in leaf_updates:
        for i, v in zip(idx, val):
            root = np.float32(root + (np.float32(v) - leaves[i]))
            leaves[i] = v
    return root, leaves


@pytest.mark.slow
def test_drift_guard_over_a_million_updates():
    """2**20 leaf updates of widely varying priorities: the root stays the sum of the leaves."""
    capacity, batch, steps = 4096, 64, 2**14
    rng = np.random.default_rng(0)
    idx = rng.integers(0, capacity, (steps, batch))
    val = np.exp(rng.uniform(-12, 4, (steps, batch))).astype(np.float32)

    def step(trees, x):
        return sumtree.set_leaves(trees, x[0], x[1]), None

    trees = sumtree.set_leaves(sumtree.empty(capacity), jnp.arange(capacity), jnp.ones(capacity))
    trees, _ = jax.jit(lambda t: jax.lax.scan(step, t, (jnp.asarray(idx), jnp.asarray(val))))(trees)
    leaves = np.asarray(sumtree.leaves(trees), np.float64)
    exact = leaves.sum()
    ours = abs(float(sumtree.total(trees)) - exact) / exact
    assert ours < 1e-5
    # every internal node is the (sum, min) of its children
    for child, parent in zip(trees[:-1], trees[1:]):
        groups = np.asarray(child).reshape(-1, sumtree.K, 2)
        np.testing.assert_allclose(np.asarray(parent)[: len(groups), 0], groups[..., 0].sum(-1), rtol=1e-6)
        np.testing.assert_array_equal(np.asarray(parent)[: len(groups), 1], groups[..., 1].min(-1))
    assert float(sumtree.smallest(trees)) == pytest.approx(leaves.min(), rel=1e-6)
    # samples never land on a zero leaf, even for masses at the very top of the range
    mass = jnp.asarray(np.linspace(0, 1, 10001)[:-1] * float(sumtree.total(trees)), jnp.float32)
    mass = jnp.concatenate([mass, sumtree.total(trees)[None] * jnp.float32(1 - 1e-7)])
    found = np.asarray(sumtree.find(trees, mass))
    assert (leaves[found] > 0).all()
    # for contrast: the same updates applied incrementally, as a drifting tree would
    root, naive_leaves = naive_incremental_root(zip(idx[:2048], val[:2048]), capacity)
    naive_exact = naive_leaves.astype(np.float64).sum()
    assert abs(float(root) - naive_exact) / naive_exact > 10 * ours


def test_zero_mass_subtrees_are_never_entered():
    trees = sumtree.set_leaves(sumtree.empty(2000), jnp.array([0, 1, 2, 40, 1500]),
                               jnp.array([1.0, 2.0, 3.0, 0.0, 4.0]))
    found = sumtree.find(trees, jnp.array([0.0, 0.99, 1.0, 2.99, 3.0, 5.99, 6.0, 9.99, 10.0, 12.0]))
    np.testing.assert_array_equal(found, [0, 0, 1, 1, 2, 2, 1500, 1500, 1500, 1500])
    assert float(sumtree.total(trees)) == 10.0 and float(sumtree.smallest(trees)) == 1.0


def test_levels_shrink_by_k_to_one_top_group():
    assert sumtree.level_sizes(75_000) == [75_008, 2_368, 96, 32]
    assert sumtree.level_sizes(10) == [32] and sumtree.level_sizes(33) == [64, 32]
