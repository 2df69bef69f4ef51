"""The rover_demo method cut to CPU size (issue 16): the real rover, kinematic, 200 episodes x 2 seeds.

``rover_quick`` (table 4.1's method) and ``rover_docking_quick`` (start
curriculum + docking reward) reach the station with no agent in their CPU
minutes; with demonstrations of the scripted expert and behaviour cloning
(``rover_demo``) the greedy tests charge within a few minutes
(benchmarks/RESULTS.md).
"""
from sles_jax.engine.grid import Grid
from sweeps.rover_demo import GRID as DEMO

GRID = Grid(
    name="rover_demo_quick",
    description="rover_demo's method (demonstrations + behaviour cloning, curriculum 0.8, docking reward) on the "
                "real rover, kinematic: 200 episodes x 200 steps x 2 seeds, CPU-sized",
    base={**DEMO.base, "episodes": 200, "warmup_steps": 2000, "eval_every": 25, "eval_episodes": 10,
          "chunk_episodes": 25},
    seeds=2,
)
