"""The rover experiment cut to CPU size: table 4.1's method, the kinematic backend, 60 episodes, 2 seeds."""
from sles_jax.engine.grid import Grid
from sweeps.rover import TABLE_4_1

GRID = Grid(
    name="rover_quick",
    description="rover (table 4.1 method) on the kinematic backend: 60 episodes x 2 seeds per agent, CPU-sized",
    base={**TABLE_4_1, "rover_backend": "kinematic", "episodes": 60, "warmup_steps": 2 * 500, "eval_every": 10,
          "eval_episodes": 5},
    axes={"rover_agent": ["simple", "real"]},
    seeds=2,
)
