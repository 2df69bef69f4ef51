"""Adaptive replay size (``algorithms/replay/adaptive.py``, Liu & Zou 2017): LZ17's rule by hand, sampling only
the newest held slots, the plain ring's draws while nothing is forgotten, the static maximum never exceeded in
the loop, the TD errors it reads against a NumPy Q-network on the oldest held slots, and bad input refused."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from algorithms.replay import Transition, adaptive, uniform
from sles_jax.engine.config import Config, ConfigError, hparams, validate


def ring_of(written, capacity=32):
    ring = adaptive.attach(uniform.init(Transition(jnp.zeros(1), jnp.int32(0), jnp.float32(0), jnp.zeros(1),
                                                   jnp.bool_(False)), capacity))
    for s in range(written):
        ring = uniform.add(ring, Transition(jnp.full(1, float(s)), jnp.int32(0), jnp.float32(0),
                                            jnp.zeros(1), jnp.bool_(False)))
    return ring


def hp(**kw):
    return jax.tree.map(jnp.asarray, hparams(Config(replay_adapt=True, capacity=100_000, **kw)))


def test_the_size_grows_while_the_oldest_td_errors_grow_else_shrinks_within_its_bounds():
    """A sequence of checks against the rule computed by hand: limit +-step by whether the mean |TD| of the
    (masked) oldest transitions rose, clipped to [replay_min, slots], held cut to the limit."""
    h = hp(replay_min=10, replay_step=7, batch_size=4)
    ring = ring_of(32)
    assert int(ring.window.limit) == 32 and int(ring.window.held) == 32
    mask = jnp.array([True, True, True, False])
    limit, held, last = 32, 32, 0.0
    rng = np.random.default_rng(0)
    for _ in range(12):
        td = rng.normal(size=4).astype(np.float32)
        ring = adaptive.resize(ring, jnp.asarray(td), mask, h)
        mean = np.abs(td[:3]).mean()
        limit = int(np.clip(limit + (7 if mean > last else -7), 10, 32))
        held, last = min(held, limit), mean
        assert (int(ring.window.limit), int(ring.window.held)) == (limit, held)
        np.testing.assert_allclose(float(ring.window.old_td), mean, rtol=1e-6)
    # writing refills the window up to its limit, never past it
    for _ in range(40):
        ring = uniform.add(ring, jax.tree.map(lambda x: x[0], ring.data))
        assert int(ring.window.held) <= int(ring.window.limit) <= uniform.capacity_of(ring)
    assert int(ring.window.held) == int(ring.window.limit)


def test_sampling_draws_uniformly_from_the_newest_held_slots_only():
    ring = ring_of(45)  # 32 slots, wrapped: the newest is slot 12
    ring = ring._replace(window=ring.window._replace(limit=jnp.int32(10), held=jnp.int32(10)))
    _, idx, _ = uniform.sample(ring, jax.random.PRNGKey(3), 20_000)
    newest = {(45 - 1 - a) % 32 for a in range(10)}
    counts = np.bincount(np.asarray(idx), minlength=32)
    assert set(np.flatnonzero(counts)) == newest
    assert stats.chisquare(counts[sorted(newest)]).pvalue > 1e-3
    obs = uniform.gather(ring, jnp.asarray(sorted(newest))).obs[:, 0]
    assert sorted(np.asarray(obs).astype(int)) == list(range(35, 45))  # the last 10 written


@pytest.mark.parametrize("written", [20, 45])  # part-filled, and full and wrapped
def test_while_nothing_is_forgotten_it_draws_exactly_as_the_plain_ring(written):
    ring = ring_of(written)
    plain = ring._replace(window=None)
    for k in range(3):
        a = uniform.sample(ring, jax.random.PRNGKey(k), 64)[1]
        b = uniform.sample(plain, jax.random.PRNGKey(k), 64)[1]
        np.testing.assert_array_equal(a, b)


def test_the_oldest_held_slots_wrap_and_mask_what_is_not_held():
    ring = ring_of(45)._replace(window=adaptive.Window(jnp.int32(10), jnp.int32(6), jnp.float32(0)))
    idx, held = adaptive.oldest(ring, 8)
    np.testing.assert_array_equal(idx, [(45 - 6 + i) % 32 for i in range(8)])
    np.testing.assert_array_equal(held, [True] * 6 + [False] * 2)


def numpy_q(params, x):
    layers = params["params"]
    names = sorted(layers, key=lambda n: int(n.split("_")[-1]))
    for i, name in enumerate(names):
        x = x @ np.asarray(layers[name]["kernel"]) + np.asarray(layers[name]["bias"])
        x = np.maximum(x, 0.0) if i < len(names) - 1 else x
    return x


@pytest.mark.full
def test_in_the_loop_the_size_follows_the_oldest_td_errors_and_never_exceeds_its_slots():
    """DQN on 4 bits, one episode a call: each check's mean |TD| equals a NumPy Q-network's on the oldest held
    slots (y = r + gamma (1 - terminal) max Q(s')), the limit moves by the rule, held <= limit <= slots."""
    from sles_jax.engine import train
    from sles_jax.engine.config import group_configs, stack_hparams

    base = dict(algorithm="dqn", env="bitflip", n=4, hidden=(8,), episodes=8, steps_per_episode=16, batch_size=8,
                warmup_steps=8, capacity=64, replay_adapt=True, replay_min=24, replay_step=12, replay_old=16)
    (static, _, configs), = group_configs([Config(**base), Config(**base, seed=1)])
    run = train.make_train(static)
    hps = jax.tree.map(jnp.asarray, stack_hparams(configs))
    carry = run.init(hps, jax.vmap(jax.random.PRNGKey)(hps.seed))
    limits, moved = [np.full(2, 64)], set()
    for e in range(8):
        before = jax.tree.map(np.asarray, carry.agents.replay.window)  # the chunk donates the carry
        carry, metrics = run.chunk(carry, hps)
        ring, w = carry.agents.replay, carry.agents.replay.window
        for a in range(2):
            held_pre = min(int(before.held[a]) + 16, int(before.limit[a]))
            slots = (int(ring.pos[a]) - held_pre + np.arange(16)) % 64
            valid = np.arange(16) < held_pre
            data = jax.tree.map(lambda x: np.asarray(x[a])[slots], ring.data)
            params = jax.tree.map(lambda x: np.asarray(x[a]), carry.agents.learner.params)
            scale, shift = float(hps.input_scale[a]), float(hps.input_shift[a])
            q, q_next = (numpy_q(params, scale * o.astype(np.float32) + shift) for o in (data.obs, data.next_obs))
            y = data.reward + 0.98 * (1 - data.terminal) * q_next.max(-1)
            td = np.abs(y - q[np.arange(16), data.action])[valid].mean()
            np.testing.assert_allclose(float(w.old_td[a]), td, rtol=2e-4, atol=1e-5)
            grew = td > float(before.old_td[a])
            want = int(np.clip(int(before.limit[a]) + (12 if grew else -12), 24, 64))
            assert int(w.limit[a]) == want and int(w.held[a]) == min(held_pre, want)
            assert int(np.asarray(metrics["replay_held"])[0, a]) == int(w.held[a])
            moved.add(want != int(before.limit[a]))
        limits.append(np.asarray(w.limit))
    assert (np.asarray(limits) <= 64).all() and True in moved


@pytest.mark.parametrize("kw, message", [
    ({"replay": "pprop"}, "invalid replay 'pprop' with replay_adapt: the adaptive size resizes a uniform ring"),
    ({"replay_min": 16}, "invalid replay_min 16: must be >= batch_size (64)"),
    ({"replay_min": 10**6}, "invalid replay_min 1000000: must be >= batch_size (64) and <= the replay slots"),
    ({"replay_old": 2000}, "invalid replay_old 2000: must be <= replay_min (1000)"),
    ({"algorithm": "ppo", "env": "pendulum"}, "invalid replay_adapt True for ppo: it learns from rollouts"),
])
def test_bad_combinations_are_refused_in_one_line(kw, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        validate(Config(replay_adapt=True, **kw))
