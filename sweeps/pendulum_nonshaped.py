"""Thesis fig. 3.9: the pendulum with the non-shaped reward (eq. 3.7: +1 within 1 degree of upright).

Same methods and protocol as ``pendulum_shaped``.
"""
from sles_jax.grid import Grid
from sweeps.pendulum_shaped import METHODS, PROTOCOL

GRID = Grid(
    name="pendulum_nonshaped",
    description="fig 3.9: pendulum, non-shaped reward: DDPG x {EGC, OU}, DQN/DDQN x EG, EXPR x batch 16..128",
    base={**PROTOCOL, "reward": "nonshaped"},
    axes={"method": METHODS, "batch_size": [16, 32, 64, 128]},
    seeds=5,
)
