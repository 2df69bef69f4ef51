"""``keep_best``: a run's policy is its best test's parameters, not its last (``engine/episodes.py: kept_best``)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import traverse_util

from sles_jax import Grid, run_sweep
from sles_jax.engine import agent_state, episodes, train
from sles_jax.engine.config import Config, group_configs, stack_hparams

PENDULUM = {"env": "pendulum", "algorithm": "ddpg", "exploration": "ou", "max_torque": 2.0, "episodes": 8,
            "steps_per_episode": 40, "eval_every": 1, "eval_episodes": 2, "warmup_steps": 32, "hidden": (16, 16),
            "batch_size": 16, "actor_lr": 3e-3, "critic_lr": 3e-3}


def test_the_first_strictly_best_test_is_kept_and_nan_never_wins():
    hp = type("HP", (), {"keep_best": jnp.bool_(True)})()
    agent = agent_state.AgentState(*(None,) * 6, jnp.bool_(False), *(None,) * 3,
                             best=agent_state.Best(jnp.float32(0.0), jnp.float32(-jnp.inf), jnp.bool_(False)))
    scores = [-5.0, 1.0, 3.0, 3.0, np.nan, 2.0, 7.0]
    tested = [True, True, True, True, True, True, False]  # the last "test" did not run
    for i, (s, t) in enumerate(zip(scores, tested)):
        agent = agent._replace(learner=type("L", (), {"params": jnp.float32(i)})(), discovered=jnp.bool_(i >= 2))
        agent = episodes.kept_best(agent, hp, jnp.bool_(t), jnp.full((2,), s, jnp.float32))
    assert float(agent.best.params) == 2.0 and float(agent.best.score) == 3.0 and bool(agent.best.discovered)
    off = type("HP", (), {"keep_best": jnp.bool_(False)})()
    assert float(episodes.kept_best(agent, off, jnp.bool_(True), jnp.full((2,), 99.0)).best.score) == 3.0


def test_the_saved_policy_is_the_kept_one_only_where_a_test_was_kept():
    learner = type("L", (), {"params": {"w": jnp.zeros((2, 3, 4))}})()
    best = agent_state.Best({"w": jnp.ones((2, 3, 4))}, jnp.array([1.5, -jnp.inf], jnp.float32), jnp.array([False, False]))
    policy = episodes.policy(agent_state.AgentState(learner, *(None,) * 5, jnp.array([True, True]), *(None,) * 3, best=best))
    np.testing.assert_array_equal(policy.params["w"][0], 1.0)
    np.testing.assert_array_equal(policy.params["w"][1], 0.0)
    np.testing.assert_array_equal(policy.discovered, [False, True])  # the kept test's flag, else the last


def chunk_by_chunk(configs):
    """Train ``configs`` as one graph, one episode per call; the parameters and mean test returns after each."""
    (static, _, configs), = group_configs(configs)
    tr = train.make_train(static)
    hp = stack_hparams(configs)
    carry = tr.init(hp, jax.vmap(jax.random.PRNGKey)(np.array([c.seed for c in configs], np.uint32)))
    params, returns = [], []
    for _ in range(static.num_chunks):
        carry, metrics = tr.chunk(carry, hp)
        params.append(jax.tree.map(np.asarray, carry.agents.learner.params))
        returns.append(np.asarray(metrics["eval_return"])[-1].mean(-1))
    return carry, params, np.stack(returns, axis=1)  # returns: [agent, test]


@pytest.mark.slow
def test_the_saved_policy_is_the_one_of_the_best_test_and_training_is_unchanged():
    """Two agents of one graph, the same seed, one keeping its best: they train identically; the keeper's
    policy is exactly the parameters that ran its test with the highest mean return (NumPy's argmax over the
    recorded tests), the other's its last."""
    cfgs = [Config(**PENDULUM, keep_best=k) for k in (True, False)]
    carry, params, returns = chunk_by_chunk(cfgs)
    np.testing.assert_array_equal(returns[0], returns[1])
    best = int(np.argmax(returns[0]))
    assert best != len(params) - 1, "the check needs a best test before the last (pick another seed)"
    policy = jax.tree.map(np.asarray, episodes.policy(carry.agents).params)
    for kept, at_best, last in zip(jax.tree.leaves(policy), jax.tree.leaves(params[best]), jax.tree.leaves(params[-1])):
        np.testing.assert_array_equal(kept[0], at_best[0])
        np.testing.assert_array_equal(kept[1], last[1])
    assert not all(np.array_equal(a[0], b[0]) for a, b in zip(jax.tree.leaves(params[best]), jax.tree.leaves(params[-1])))


@pytest.mark.full
@pytest.mark.slow
def test_a_sweep_saves_the_kept_policy(tmp_path):
    """Through run_sweep (two CPU devices, results written): the keeper's saved parameters are the ones of its
    best test, not its last.  Within 2e-3: the sweep's layout (one agent per device) rounds XLA's kernels
    otherwise than one device with one agent, and training carries those last bits on (1e-4 seen)."""
    run = run_sweep(Grid(name="keep", description="test", base=PENDULUM, axes={"keep_best": [True, False]}, seeds=1),
                    out=tmp_path / "keep", progress=False)
    _, params, returns = chunk_by_chunk([Config(**PENDULUM, keep_best=True)])
    best = int(np.argmax(returns[0]))
    curves = np.nanmean(run.curves["eval_return"], axis=-1)
    assert int(np.argmax(curves[0])) == best and np.allclose(curves[0], returns[0], rtol=1e-5, atol=1e-3)
    with np.load(tmp_path / "keep" / "params" / "agent_00000.npz") as f:
        saved = {k: f[k] for k in f.files}
    at_best, last = ({k: x[0] for k, x in traverse_util.flatten_dict(p, sep="/").items()} for p in (params[best], params[-1]))
    assert set(saved) == set(at_best)
    for k in at_best:
        np.testing.assert_allclose(saved[k], at_best[k], rtol=0, atol=2e-3)
    assert max(np.abs(saved[k] - last[k]).max() for k in last) > 2e-2
