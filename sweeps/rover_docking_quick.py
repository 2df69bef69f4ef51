"""The rover_docking method cut to CPU size (issue 16): simple and real rover, kinematic, 60 episodes x 2 seeds.

``rover_quick`` (table 4.1's method) reaches the station with no agent in its
6 CPU minutes; this quick grid swaps in the start curriculum and the docking
reward of ``rover_docking``.  It does not reach it either (0 of 4 agents in
5.5 minutes, benchmarks/RESULTS.md): a smoke run of the method, not a result.
``rover_demo_quick`` (demonstrations of the scripted expert) does reach it.
"""
from sles_jax.engine.grid import Grid
from sweeps.rover_docking import GRID as DOCKING

GRID = Grid(
    name="rover_docking_quick",
    description="rover_docking's method (curriculum 0.8, docking reward, 128/128) on simple and real rovers, "
                "kinematic: 60 episodes x 2 seeds per agent, CPU-sized",
    base={**DOCKING.base, "episodes": 60, "steps_per_episode": 500, "warmup_steps": 2 * 500, "eval_every": 10,
          "eval_episodes": 5, "chunk_episodes": 10},
    axes={"rover_agent": ["simple", "real"]},
    seeds=2,
)
