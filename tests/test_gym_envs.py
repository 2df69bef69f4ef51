"""The thesis's tasks as Gymnasium environments (``sles_jax/gym_envs.py``, issue 46): Gymnasium's own env checker,
the pendulum step for step against Gymnasium's Pendulum-v1, bit-flip's rewards by hand, the rover as its module
steps it, seeds, bad input."""
import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sles_jax.gym_envs  # noqa: F401  (registers the environments)
from envs_mjx import bitflip


@pytest.mark.parametrize("env_id, kw", [
    ("sles_jax/BitFlip-v0", {"n": 5}), ("sles_jax/Pendulum-v0", {}),
    pytest.param("sles_jax/Rover-v0", {}, marks=[pytest.mark.slow, pytest.mark.full]),
    pytest.param("sles_jax/Rover-v0", {"agent": "real", "backend": "mjx"}, marks=[pytest.mark.slow, pytest.mark.full])])
def test_gymnasiums_env_checker_passes_and_frames_render(env_id, kw):
    env = gymnasium.make(env_id, render_mode="rgb_array", **kw)
    check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0


def test_the_pendulum_steps_as_gymnasiums_pendulum_v1():
    """From Pendulum-v1's own reset state, the same torques: the same observations and rewards (max torque 2,
    Gymnasium's; float32 here, float64 there)."""
    ours = gymnasium.make("sles_jax/Pendulum-v0", max_torque=2.0).unwrapped
    theirs = gymnasium.make("Pendulum-v1").unwrapped
    ours.reset(seed=1)
    start, _ = theirs.reset(seed=5)
    ours._state = ours._state._replace(theta=np.float32(theirs.state[0]), theta_dot=np.float32(theirs.state[1]))
    ours._obs = np.asarray(start, np.float32)
    torques = np.random.default_rng(2).uniform(-2.5, 2.5, (60, 1)).astype(np.float32)  # some beyond the limit
    for u in torques:
        obs, reward, term, trunc, _ = ours.step(u)
        expected, expected_reward, *_ = theirs.step(u)
        np.testing.assert_allclose(obs, expected, rtol=1e-4, atol=1e-4)
        assert reward == pytest.approx(expected_reward, rel=1e-4, abs=1e-4) and not term


def test_bit_flip_rewards_success_and_truncation_by_hand():
    """n = 4: flipping the target's 1-bits in turn, the shaped reward (eq. 3.5) is (equal bits) / (n - 1) until
    the vector equals the target, then +1 with ``is_success``; the episode is truncated after 200 flips."""
    env = gymnasium.make("sles_jax/BitFlip-v0", n=4).unwrapped
    obs, _ = env.reset(seed=0)
    target = np.asarray(bitflip.target_bits(4, 0, 4))
    assert obs.tolist() == [0, 0, 0, 0] and target.any()
    ones = np.flatnonzero(target)
    for i, bit in enumerate(ones):
        obs, reward, _, trunc, info = env.step(int(bit))
        done = i == len(ones) - 1
        assert info["is_success"] == done and not trunc
        assert reward == pytest.approx(1.0 if done else (4 - len(ones) + i + 1) / 3)
    nonshaped = gymnasium.make("sles_jax/BitFlip-v0", n=4, reward="nonshaped").unwrapped
    nonshaped.reset(seed=0)
    assert nonshaped.step(int(np.flatnonzero(target == 0)[0]) if (target == 0).any() else 0)[1] == -1.0
    for t in range(len(ones), 200):
        *_, trunc, _ = env.step(0)
        assert trunc == (t == 199)


def test_the_same_seed_gives_the_same_episode_and_another_differs():
    def episode(seed):
        env = gymnasium.make("sles_jax/Pendulum-v0")
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        return [obs] + [env.step(env.action_space.sample())[0] for _ in range(20)]

    assert np.array_equal(episode(3), episode(3)) and not np.array_equal(episode(3)[0], episode(4)[0])


@pytest.mark.parametrize("env_id, kw, needle", [
    ("sles_jax/BitFlip-v0", {"n": 0}, "invalid n 0: must be >= 1"),
    ("sles_jax/BitFlip-v0", {"reward": "dense"}, "invalid reward 'dense': allowed are shaped, nonshaped"),
    ("sles_jax/Pendulum-v0", {"max_torque": -1.0}, "invalid max_torque -1.0: must be > 0"),
    ("sles_jax/Rover-v0", {"agent": "tank"}, "invalid agent 'tank': allowed are real, simple"),
    ("sles_jax/Rover-v0", {"backend": "brax"}, "invalid backend 'brax': allowed are kinematic, mjx")])
def test_bad_arguments_name_the_value_and_what_is_allowed(env_id, kw, needle):
    with pytest.raises(ValueError, match=needle):
        gymnasium.make(env_id, **kw)


@pytest.mark.full
@pytest.mark.slow
def test_the_rover_is_its_modules_reset_and_step_with_the_hybrid_reward():
    """The real rover's episode through Gymnasium against ``envs_mjx.rover``'s own reset and step on the keys the
    environment draws, and eq. 4.2's hybrid reward on what it senses."""
    import jax
    import envs_mjx.rover as rover

    env = gymnasium.make("sles_jax/Rover-v0", agent="real").unwrapped
    obs, _ = env.reset(seed=7)
    params = rover.default_params("real")
    state = env._state
    actions = np.random.default_rng(0).uniform(-1, 1, (15, 2)).astype(np.float32)
    for a in actions:
        before, sensed = state, obs
        obs, reward, term, trunc, info = env.step(a)
        state, expected, _ = rover.step(params, before, jax.numpy.asarray(a), jax.random.PRNGKey(0))
        np.testing.assert_allclose(np.asarray(env._state.pose), np.asarray(state.pose), rtol=1e-5, atol=1e-6)
        assert reward == pytest.approx(float(rover.reward_hybrid(params, sensed, a, obs, None)), rel=1e-5)
        assert not term and not trunc
        state = env._state
