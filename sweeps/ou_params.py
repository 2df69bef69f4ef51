"""Thesis 3.4.1: the OU / OUA parameter study (figs 3.2, 3.3) and table 3.2's conclusion.

The six (theta, sigma) settings the thesis shows, 50 runs each, noise only,
10 000 steps (OUA anneals over all of them).
"""
from sles_jax.engine.grid import Grid

GRID = Grid(
    name="ou_params",
    description="figs 3.2/3.3, table 3.2: OU and OUA noise histograms for six (theta, sigma) settings",
    base={"env": "pendulum", "algorithm": "ddpg", "episodes": 1, "steps_per_episode": 10_000},
    axes={"setting": [
        {"exploration": "ou", "ou_theta": 0.15, "ou_sigma": 0.3},
        {"exploration": "ou", "ou_theta": 0.3, "ou_sigma": 0.2},
        {"exploration": "ou", "ou_theta": 0.3, "ou_sigma": 0.3},
        {"exploration": "oua", "ou_theta": 0.3, "ou_sigma": 0.3},
        {"exploration": "oua", "ou_theta": 1.0, "ou_sigma": 0.5},
        {"exploration": "oua", "ou_theta": 0.5, "ou_sigma": 1.0},
    ]},
    seeds=50,
    task="ou_study",
)
