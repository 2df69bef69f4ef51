"""Thesis fig. 3.9: the pendulum with the non-shaped reward (eq. 3.7: +1 within 1 degree of upright).

The methods and protocol of ``pendulum_shaped`` plus HERGD (over EXPR) for
each learner: the goal is the first state reached within 1 degree of upright.
"""
from sles_jax.engine.grid import Grid
from sweeps.pendulum_shaped import LEARNERS, PROTOCOL
from sweeps.pendulum_shaped import METHODS as SHAPED_METHODS

METHODS = SHAPED_METHODS + [{**m, "replay": "expr", "hindsight": "hergd"} for m in LEARNERS]

GRID = Grid(
    name="pendulum_nonshaped",
    description="fig 3.9: pendulum, non-shaped reward: DDPG x {EGC, OU}, DQN/DDQN x EG, EXPR x batch 16..128",
    base={**PROTOCOL, "reward": "nonshaped"},
    axes={"method": METHODS, "batch_size": [16, 32, 64, 128]},
    seeds=5,
)
