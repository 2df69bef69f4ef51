"""Issue 16: the real rover learns to dock (the thesis's real agent never charged, 4.4).

Table 4.1's method (DDPG + OU + EXPR, sweeps/rover.py) on the kinematic
backend, the real rover only, with what the probes (benchmarks/rover_probes.py,
benchmarks/RESULTS.md) point to: training episodes start from the curriculum
with probability 0.8 (``rover_curriculum``: anywhere between docked and a
thesis start, since OU noise from a thesis start docks in 0.2 % of episodes),
the ``docking`` reward (eq. 4.2 less an energy cost, so a charging rover does
best standing still), a smaller, faster-learning network (128/128, actor
lr 1e-3, tau 0.005: the pilot runs' best), and 200-step episodes (the
scripted expert docks within 136 steps: more, shorter episodes give more
curriculum starts for the same 400 000 steps; 2 000 episodes).  Tests and the
docking-rate evaluation (benchmarks/rover_docking.py, 500 steps) start from
the thesis's distribution.  3 seeds: about 25 minutes on the 2-core CPU.
"""
from sles_jax.engine.grid import Grid
from sweeps.rover import TABLE_4_1

GRID = Grid(
    name="rover_docking",
    description="issue 16: real rover, kinematic, table 4.1's method + start curriculum 0.8 + docking reward, "
                "128/128, actor lr 1e-3, tau 0.005; 2000 episodes x 200 steps x 3 seeds",
    base={**TABLE_4_1, "rover_agent": "real", "rover_backend": "kinematic", "rover_curriculum": 0.8,
          "reward": "docking", "hidden": (128, 128), "actor_lr": 1e-3, "tau": 0.005, "episodes": 2000,
          "steps_per_episode": 200, "warmup_steps": 10_000, "eval_every": 100, "eval_episodes": 10,
          "chunk_episodes": 20},
    seeds=3,
)
