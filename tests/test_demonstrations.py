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
    from algorithms.actor_critic import behaviour_cloning
    from algorithms.replay import Transition

    actor = jnp.array([[0.5, -1.0], [1.0, 1.0], [-1.0, -1.0], [-1.0, -1.0]])
    batch = Transition(None, jnp.ones((4, 2)), None, None, None, demo=jnp.array([True, True, False, True]),
                       expert_action=jnp.zeros((4, 2)))
    got = behaviour_cloning(actor, batch, jnp.array([True, True, True, False]))
    np.testing.assert_allclose(float(got), 3.25 / 3, rtol=1e-6)


@pytest.mark.full
@pytest.mark.slow  # one small training graph (~25 s on the 2 cores)
def test_demonstrations_enter_the_replay_memory_and_teach_the_real_rover_to_dock():
    """The real rover, rover_docking's curriculum and reward, table 4.1's OU noise, a tiny learner (64/64, 60
    episodes of 150 steps; at 40 an AVX2 EPYC's rounding left it 8 docked tests, not 10); three agents
    without demonstrations, three with ``demo_prob`` 0.5 and ``bc_weight`` 25.  About half the latter's
    episodes are expert-driven (the ``demo`` metric; 180 episodes, binomial sd 0.037), marked so in the replay
    memory, and most of those dock within the 150 steps (the expert docks through OU
    noise from 95 % of even the thesis's starts in 500, ``benchmarks/rover_probes.py explore``; OU noise alone
    from 10 % of the curriculum's; the replay memory, in step order, charges in the episode).  The memory keeps the expert's own action beside the executed, noisy one: the
    parked expert's (0, 0) while charging.  Then the greedy tests (20 per agent, from the thesis's starts):
    the agents with demonstrations dock in some, those without in none (the rover_docking method's first test
    that docked came at episode 600, benchmarks/RESULTS.md)."""
    from sles_jax.engine.train import make_train

    episodes, steps, n = 60, 150, 3
    base = Config(env="rover", algorithm="ddpg", exploration="ou", reward="docking", rover_agent="real",
                  rover_curriculum=0.8, episodes=episodes, steps_per_episode=steps, eval_every=episodes,
                  eval_episodes=20, warmup_steps=600, hidden=(64, 64), batch_size=64, chunk_episodes=episodes,
                  ou_theta=0.3, ou_sigma=0.3, actor_lr=1e-3, tau=0.005)
    configs = [base.replace(seed=s, demo_prob=p, bc_weight=25.0 * (p > 0)) for p in (0.0, 0.5) for s in range(n)]
    static, resolved = resolve_group(configs)
    assert static.demos and static.slots == episodes * steps  # the replay holds every step, in order
    train = make_train(static)
    hp = stack_hparams(resolved)
    carry, metrics = train.chunk(train.init(hp, jax.vmap(jax.random.PRNGKey)(jnp.arange(2 * n))), hp)
    demo = np.asarray(metrics["demo"]).T  # [agents, episodes]
    data = jax.tree.map(np.asarray, carry.agents.replay.data)
    assert not demo[:n].any() and abs(demo[n:].mean() - 0.5) < 3 * 0.037
    np.testing.assert_array_equal(data.demo.reshape(2 * n, episodes, steps), np.repeat(demo[..., None], steps, -1))
    charging = data.next_obs[..., -1] > 0.5  # [agents, slots]
    docked_in_training = charging.reshape(2 * n, episodes, steps).any(-1)
    expert, learners = docked_in_training[demo].mean(), docked_in_training[:n].mean()
    assert expert > 0.6 and learners < expert / 3, (expert, learners)
    parked = charging & data.demo & np.all(data.expert_action == 0.0, axis=-1)
    assert parked[n:].sum(1).min() > 0 and not np.any(np.all(data.action[parked] == 0.0, axis=-1))
    docked = np.asarray(metrics["eval_solved"])[-1]  # [agents, tests]
    assert docked[n:].sum() >= 10 and docked[n:].sum() > 3 * docked[:n].sum(), docked.sum(-1)  # 15 and 0 (AVX2 EPYC)
