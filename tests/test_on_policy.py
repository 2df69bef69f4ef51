"""The on-policy loop (``engine/on_policy.py``, issue 44): blocks of acting steps, the update where a rollout ends,
against a step-by-step loop written out here; and the settings it refuses."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sles_jax.engine import episodes, on_policy, train
from sles_jax.engine.agent_state import init_agent
from sles_jax.engine.config import Config, ConfigError, group_configs, stack_hparams, validate

EPISODES = 3


def one_agent(steps, rollout, **kw):
    cfg = Config(env="bitflip", n=4, algorithm="ppo", reward="shaped", episodes=EPISODES, steps_per_episode=steps,
                 rollout_steps=rollout, actors=2, minibatches=2, epochs=1, hidden=(8, 8), eval_every=EPISODES,
                 batch_size=4, **kw)
    (static, _, configs), = group_configs([cfg])
    loop = train.loop_of(static)
    hp = jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams(configs))
    return loop, hp, init_agent(loop, hp, jax.random.PRNGKey(3))


def step_by_step(loop, agent, hp):
    """Every global step in turn: the actors' step, its transitions kept, after every T-th step the update on the
    last T steps (actor e of step s at [s, e]) with that step's learn key."""
    static, kept, rewards, updates = loop.static, [], [], 0
    acting = jax.jit(lambda a, t: on_policy.acting_step(loop, a, hp, t))
    update = jax.jit(lambda a, k: on_policy.update(loop, a, k, hp))
    for e in range(EPISODES):
        agent = episodes.start_episode(loop, agent, hp, jnp.int32(e))
        for j in range(static.steps_per_episode):
            t = e * static.steps_per_episode + j
            agent, (items, r, k_learn) = acting(agent, jnp.int32(t))
            kept.append(items)
            rewards.append(r)
            if (t + 1) % static.rollout_steps == 0:
                rollout = jax.tree.map(lambda *x: jnp.stack(x), *kept[-static.rollout_steps:])
                learner, _ = update(agent._replace(replay=rollout), k_learn)
                agent, updates = agent._replace(learner=learner), updates + 1
    return agent, np.stack(rewards), updates


@pytest.mark.slow
@pytest.mark.parametrize("steps, rollout", [
    (12, 8),  # rollouts cross episodes: blocks of 4 steps, the rollout buffer written at offsets
    pytest.param(12, 4, marks=pytest.mark.full),  # T divides the episode: every block a rollout
    pytest.param(6, 12, marks=pytest.mark.full),  # a rollout spans two episodes
])
def test_the_rollout_loop_updates_where_and_on_what_a_step_by_step_loop_would(steps, rollout):
    loop, hp, agent = one_agent(steps, rollout)
    ref, ref_rewards, updates = step_by_step(loop, agent, hp)
    run = jax.jit(lambda a, e: on_policy.run_episode(loop, a, hp, e))
    rewards, losses = [], []
    for e in range(EPISODES):
        agent, metrics = run(agent, jnp.int32(e))
        losses.append(float(metrics["loss"]))
        rewards.append(float(metrics["train_return"]))
    assert updates == EPISODES * steps // rollout and float(agent.learner.updates) == updates
    assert int(agent.step) == int(ref.step) == steps and bool(jnp.all(agent.key == ref.key))
    # an episode's return: the actors' mean of its steps' rewards (float32 sums in either order)
    np.testing.assert_allclose(rewards, ref_rewards.reshape(EPISODES, steps, -1).sum(1).mean(-1), rtol=1e-6)
    # the same updates of the same rollouts: XLA may fuse the update differently inside the loop's graph
    for a, b in zip(jax.tree.leaves(agent.learner), jax.tree.leaves(ref.learner)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    has_update = [any((e * steps + j + 1) % rollout == 0 for j in range(steps)) for e in range(EPISODES)]
    assert [np.isfinite(x) for x in losses] == has_update  # NaN in an episode without a rollout's end


@pytest.mark.slow
def test_a_diverging_agent_freezes_at_a_rollouts_end_inside_an_episode():
    """The NaN hold where the update runs behind the block's branch (T = 8 in 12-step episodes)."""
    loop, hp, agent = one_agent(12, 8, pg_lr=1e38, max_grad_norm=1e30, norm_adv=False)
    run = jax.jit(lambda a, e: on_policy.run_episode(loop, a, hp, e))
    for e in range(EPISODES):
        agent, metrics = run(agent, jnp.int32(e))
    frozen = int(agent.diverged_at)
    assert frozen >= 0 and (frozen + 1) % 8 == 0  # at a rollout's end, where the parameters change
    assert all(np.isfinite(x).all() for x in jax.tree.leaves(agent.learner.params))  # its last finite ones
    assert np.isnan(float(metrics["train_return"])) and np.isnan(float(metrics["loss"]))  # masked from then on


@pytest.mark.parametrize("setting, message", [
    ({"updates_per_step": 2}, "invalid updates_per_step 2 for ppo: it updates once per rollout"),
    ({"exploration": "param"}, "invalid exploration 'param' for ppo: parameter noise adapts on a replay memory"),
    ({"hindsight": "her", "her_store_k": 2}, "invalid her_store_k 2 for ppo: store-time HER writes a replay memory"),
])
def test_settings_that_need_a_replay_memory_are_refused_for_rollout_learners(setting, message):
    with pytest.raises(ConfigError, match=message):
        validate(Config(algorithm="ppo", env="bitflip", **setting))
