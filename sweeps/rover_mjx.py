"""Issue 25: the real rover trained where it is judged -- ``rover_actors``' policies fine-tuned in MJX.

The kinematic model is fast (``rover_actors``: 3 seeds x 250 episodes x 16 actors in about a minute on
the 2-core CPU) but its policies dock less often in MJX, whose contacts at the station's opening it
does not model (0.78 against 0.89-0.93 kinematic, benchmarks/RESULTS.md).  This grid goes on from
them in MJX itself (``--init-from``: each agent starts from the networks of the ``rover_actors`` agent
of its seed, ``engine/warm.py``): the same method (start curriculum, ``docking`` reward,
demonstrations of the scripted expert with behaviour cloning) on the nominal MJX rover, 4 actors per
agent, four gradient steps per vector step (``updates_per_step`` 4, chosen on seeds 0-2), a fresh replay
memory filled by the trained policy for 1 000 steps before learning resumes:

    python -m sles_jax.sweep --grid rover_actors --out runs/rover_actors
    python -m sles_jax.sweep --grid rover_mjx --init-from runs/rover_actors --out runs/rover_mjx
    python -m benchmarks.rover_docking runs/rover_mjx --backend mjx --poses 200

The first two commands take 7.5-8.3 min for 3 seeds on the 2-core CPU (47-49 s kinematic, 406-449 s MJX).
Over fresh seeds 12-20, from 200 held-out thesis starts never used in tuning (``--pose-seed 31337``), the
policies dock in MJX from 0.915 of them (95 % t 0.890..0.940 over seeds; 0.860 is the lowest bound of
``benchmarks/docking_interval.py``, which also allows for skewed seeds and the shared starts) and stay docked
from 0.909.  Their docking rate was
0.735 before the fine-tuning (seeds 3-5) and 0.864 with one gradient step per vector step (seeds 3-11;
benchmarks/RESULTS.md).  Run without ``--init-from`` it trains in MJX from scratch.
"""
from sles_jax.engine.grid import Grid
from sweeps.rover_actors import GRID as ACTORS

GRID = Grid(
    name="rover_mjx",
    description="issue 25: rover_actors' method in MJX, 4 actors and 4 updates per step, 200 episodes; start it from "
                "rover_actors' networks with --init-from; real rover, 3 seeds",
    base={**ACTORS.base, "rover_backend": "mjx", "rover_randomize": 0.0, "actors": 4, "updates_per_step": 4,
          "episodes": 200, "eval_every": 25, "warmup_steps": 1_000},
    seeds=3,
)
