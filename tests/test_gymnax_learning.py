"""A CI-size learning check on an adapted environment (issue 26): DDQN on gymnax's CartPole-v1, judged in
Gymnasium's CartPole-v1 through ``load_policy`` (a run directory of an adapted environment reads back).

1 seed x 40 episodes of 500 steps (20 000 steps; epsilon annealed over the first 10 000), against the same
agent with learning rate 0 in the same graph, so it fails when the update does nothing.  A frozen
agent's greedy policy mostly balances the pole about 10 steps; at this budget the learning one about 210 (the
full-size check, 475 of 500, is ``benchmarks/learning_gymnax.py``).
"""
import numpy as np
import pytest

pytest.importorskip("gymnax")
pytest.importorskip("gymnasium")

from benchmarks.learning_gymnax import gym_returns  # noqa: E402
from sles_jax import Grid, load_policy, run_sweep  # noqa: E402


@pytest.mark.full
@pytest.mark.slow
def test_ddqn_learns_gymnax_cartpole_judged_in_gymnasium(tmp_path):
    res = run_sweep(Grid(name="cartpole", description="", base={
        "env": "gymnax:CartPole-v1", "algorithm": "ddqn", "preset": "none", "episodes": 40, "steps_per_episode": 500,
        "chunk_episodes": 10, "eval_every": 40, "eval_episodes": 2, "gamma": 0.99, "eps_end": 0.05,
        "explore_steps": 10_000, "tau": 0.005, "lr": 3e-4, "batch_size": 128},
        axes={"method": [{}, {"lr": 0.0}]}, seeds=1), out=tmp_path / "cartpole", progress=False,
        checkpoint_every=None)
    judged = np.array([gym_returns(load_policy(res.run_dir, i), "CartPole-v1", 5, first_seed=10_000).mean()
                       for i in range(2)])
    learned, frozen = judged[:1], judged[1:]
    # a frozen agent is its seed's initial network, which now and then balances by luck (seen: 221)
    assert learned.min() >= 150 and learned.mean() >= frozen.mean() + 50, (learned, frozen)  # frozen == learned: 0
