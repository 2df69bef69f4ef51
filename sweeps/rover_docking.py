"""Issue 16: the real rover learns to dock (the thesis's real agent never charged, 4.4).

Table 4.1's method (DDPG + OU + EXPR, sweeps/rover.py) on the kinematic
backend, the real rover only, with what the probes (benchmarks/rover_probes.py,
benchmarks/RESULTS.md) point to: training episodes start from the curriculum
with probability 0.8 (``rover_curriculum``: anywhere between docked and a
thesis start, since OU noise from a thesis start docks in 0.2 % of episodes),
the ``docking`` reward (eq. 4.2 less an energy cost, so a charging rover does
best standing still), and a smaller, faster-learning network (128/128, actor
lr 1e-3, tau 0.005: the pilot runs' best).  Tests and the docking-rate
evaluation (benchmarks/rover_docking.py) start from the thesis's
distribution.  800 episodes x 3 seeds: about an hour on the 2-core CPU.
"""
from sles_jax.engine.grid import Grid
from sweeps.rover import TABLE_4_1

GRID = Grid(
    name="rover_docking",
    description="issue 16: real rover, kinematic, table 4.1's method + start curriculum 0.8 + docking reward, "
                "128/128, actor lr 1e-3, tau 0.005; 800 episodes x 3 seeds",
    base={**TABLE_4_1, "rover_agent": "real", "rover_backend": "kinematic", "rover_curriculum": 0.8,
          "reward": "docking", "hidden": (128, 128), "actor_lr": 1e-3, "tau": 0.005, "episodes": 800,
          "warmup_steps": 20 * 500, "eval_every": 50, "eval_episodes": 10, "chunk_episodes": 10},
    seeds=3,
)
