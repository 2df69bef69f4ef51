"""A CI-size learning check for actor-critic learners on the standard pendulum (torque +-2 N*m).

6 000 steps (60 episodes of 100), hidden 64/64, 3 seeds, against the same agents with both learning
rates 0 in the same graph (so the check fails when the update does nothing): returns the final greedy
test returns (10 test episodes of 100 steps each) of the learning and of the frozen agents.
"""
import numpy as np

from sles_jax import Grid, run_sweep


def learned_vs_frozen(tmp_path, algorithm: str, **extra):
    res = run_sweep(Grid(name=algorithm, description="", base={
        "env": "pendulum", "algorithm": algorithm, "max_torque": 2.0, "episodes": 60, "steps_per_episode": 100,
        "eval_every": 60, "eval_episodes": 10, "warmup_steps": 500, "batch_size": 64, "tau": 0.005,
        "hidden": (64, 64), **extra},
        axes={"method": [{"actor_lr": 1e-3, "critic_lr": 1e-3}, {"actor_lr": 0.0, "critic_lr": 0.0}]}, seeds=3),
        out=tmp_path / algorithm, progress=False, checkpoint_every=None)
    final = np.array([r["final_return"] for r in res.summary])
    return final[:3], final[3:]
