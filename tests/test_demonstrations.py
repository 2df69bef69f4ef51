"""Demonstrations in the replay memory (``algorithms/demonstrations.py``, issue 16): the schedule, the draw, the
action mapping back into the learner's space, and expert-driven episodes in the training loop."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from algorithms import actions as actions_lib, demonstrations
from sles_jax.engine.config import Config, resolve_group, stack_hparams


class HP:
    def __init__(self, demo_prob, demo_episodes):
        self.demo_prob, self.demo_episodes = jnp.float32(demo_prob), jnp.int32(demo_episodes)


@pytest.mark.parametrize("demo_episodes, expected", [
    (4, [0.6, 0.45, 0.3, 0.15, 0.0, 0.0]),  # 0.6 (1 - e / 4), then none
    (0, [0.6] * 6),  # no annealing
])
def test_demo_share_falls_linearly_to_zero(demo_episodes, expected):
    got = [float(demonstrations.share(HP(0.6, demo_episodes), e)) for e in range(6)]
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_demo_episodes_are_drawn_with_the_share_from_the_key():
    """4 000 episodes' draws at share 0.3 (binomial sd 0.0072): memory 0 (the expert drives) or -1 (the learner)."""
    keys = jax.random.split(jax.random.PRNGKey(5), 4000)
    memory = np.asarray(jax.vmap(lambda k: demonstrations.start(k, HP(0.3, 0), 0))(keys))
    assert set(np.unique(memory)) == {-1, 0}
    assert abs((memory == 0).mean() - 0.3) < 4 * 0.0072
    again = np.asarray(jax.vmap(lambda k: demonstrations.start(k, HP(0.3, 0), 0))(keys))
    np.testing.assert_array_equal(again, memory)  # same key, same draw
    assert not np.any(np.asarray(jax.vmap(lambda k: demonstrations.start(k, HP(0.3, 2), 2))(keys)) == 0)


def test_expert_actions_map_back_into_the_learner_space():
    """Continuous: the env's bounds onto [-1, 1] (pendulum, +-2 N*m: -2 -> -1, 0.5 -> 0.25), the inverse of
    ``to_env``; discrete: the index itself."""
    pend = envs_mjx.get("pendulum")
    static, _ = resolve_group([Config(env="pendulum", algorithm="ddpg", max_torque=2.0)])
    acts, params = actions_lib.make(pend, static, False), pend.default_params(2.0)
    np.testing.assert_allclose(acts.from_env(jnp.array([-2.0, 0.5, 2.0]), params), [-1.0, 0.25, 1.0])
    x = jnp.linspace(-2, 2, 9)
    np.testing.assert_allclose(acts.to_env(acts.from_env(x, params), params), x, atol=1e-6)
    bits = envs_mjx.get("bitflip")
    static, _ = resolve_group([Config(env="bitflip", algorithm="ddqn", n=6, n_max=8)])
    acts = actions_lib.make(bits, static, True)
    assert acts.from_env(jnp.int32(5), None) == 5 and acts.from_env(jnp.int32(5), None).dtype == acts.dtype


def test_behaviour_cloning_counts_the_demonstrations_only():
    """Rows: two expert steps (|(0.5, -1) - (0, 0)|^2 = 1.25, |(1, 1) - (0, 0)|^2 = 2), a learner's step (0, however
    far), a masked-off expert step; the target is the expert's own action (0, 0), not the executed (1, 1).  Mean
    over the 3 rows in the mask: 3.25 / 3."""
    from algorithms.ddpg import behaviour_cloning
    from algorithms.replay import Transition

    actor = jnp.array([[0.5, -1.0], [1.0, 1.0], [-1.0, -1.0], [-1.0, -1.0]])
    batch = Transition(None, jnp.ones((4, 2)), None, None, None, demo=jnp.array([True, True, False, True]),
                       expert_action=jnp.zeros((4, 2)))
    got = behaviour_cloning(actor, batch, jnp.array([True, True, True, False]))
    np.testing.assert_allclose(float(got), 3.25 / 3, rtol=1e-6)


@pytest.mark.slow  # one training graph's compilation (~20 s on the 2 cores)
def test_demo_episodes_fill_the_replay_memory_with_the_experts_docking():
    """The real rover from the thesis's starts with table 4.1's OU noise, no learning (warm-up longer than the
    run): the expert docks through that noise from 95 % of them and the noise alone from 0.2 %
    (``benchmarks/rover_probes.py explore``).  With ``demo_prob`` 0.5 about half the episodes are expert-driven
    (the ``demo`` metric; 96 episodes, binomial sd 0.051), marked so in the replay memory, and those, and only
    those, dock (the replay memory, in step order, charges in the episode).  The memory keeps the expert's own
    action beside the executed, noisy one: the parked expert's (0, 0) while charging."""
    from sles_jax.engine.train import make_train

    episodes, steps = 12, 200
    base = Config(env="rover", algorithm="ddpg", exploration="ou", reward="docking", rover_agent="real",
                  episodes=episodes, steps_per_episode=steps, eval_every=episodes, warmup_steps=10_000,
                  hidden=(8, 8), batch_size=8, chunk_episodes=episodes, ou_theta=0.3, ou_sigma=0.3)
    configs = [base.replace(seed=s, demo_prob=p) for p in (0.0, 0.5) for s in range(8)]
    static, resolved = resolve_group(configs)
    assert static.demos and static.slots == episodes * steps  # the replay holds every step, in order
    train = make_train(static)
    hp = stack_hparams(resolved)
    carry, metrics = train.chunk(train.init(hp, jax.vmap(jax.random.PRNGKey)(jnp.arange(16))), hp)
    demo = np.asarray(metrics["demo"]).T  # [agents, episodes]
    data = jax.tree.map(np.asarray, carry.agents.replay.data)
    assert not demo[:8].any() and abs(demo[8:].mean() - 0.5) < 3 * 0.051
    np.testing.assert_array_equal(data.demo.reshape(16, episodes, steps), np.repeat(demo[..., None], steps, -1))
    charging = data.next_obs[..., -1] > 0.5  # [agents, slots]
    docked = charging.reshape(16, episodes, steps).any(-1)
    assert docked[demo].mean() > 0.8 and docked[~demo].sum() <= 1, (docked[demo].mean(), docked[~demo].sum())
    parked = charging & data.demo & np.all(data.expert_action == 0.0, axis=-1)
    assert parked[8:].sum(1).min() > 0 and not np.any(np.all(data.action[parked] == 0.0, axis=-1))
