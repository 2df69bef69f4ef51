"""A CI-size learning check of an actor-critic learner's own defaults on the standard pendulum (torque +-2 N*m).

The learner's defaults as ``--set algorithm=X`` alone gives them (``algorithm``'s DEFAULTS: TD3's and SAC's
papers', DDPG's table 3.1), but for two CI-size changes: hidden 64/64 and 6 000 steps (60 episodes of 100),
3 seeds, against the same agents with both learning rates 0 in the same graph (so the check fails when the
update does nothing): returns the final greedy test returns (10 test episodes of 100 steps each) of the
learning and of the frozen agents.
"""
import numpy as np

from sles_jax import Grid, run_sweep


def learned_vs_frozen(tmp_path, algorithm: str, **extra):
    res = run_sweep(Grid(name=algorithm, description="", base={
        "env": "pendulum", "algorithm": algorithm, "max_torque": 2.0, "episodes": 60, "steps_per_episode": 100,
        "eval_every": 60, "eval_episodes": 10, "hidden": (64, 64), **extra},
        axes={"method": [{}, {"actor_lr": 0.0, "critic_lr": 0.0}]}, seeds=3),
        out=tmp_path / algorithm, progress=False, checkpoint_every=None)
    final = np.array([r["final_return"] for r in res.summary])
    return final[:3], final[3:]
