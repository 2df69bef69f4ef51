"""Issue 25: many rovers, one learner -- the real rover trained with parallel actors on a randomised model.

``rover_demo``'s method (the start curriculum, the ``docking`` reward, 128/128, demonstrations of
the scripted expert at ``demo_prob`` 0.5 with behaviour cloning 25, 200-step episodes) with 16
actors per agent -- 16 rovers stepping into one replay memory, each drawing its own expert
episodes -- on the kinematic backend with domain randomisation (``rover_randomize``: every
training reset draws the rover's slip, wheel gains and sensor noise, ``envs_mjx/rover``), so
that the policy learnt on the fast planar model holds in MJX, where it is judged
(``benchmarks/rover_docking.py``, 200 held-out thesis starts).  3 seeds.
"""
from sles_jax.engine.grid import Grid
from sweeps.rover_demo import GRID as DEMO

GRID = Grid(
    name="rover_actors",
    description="issue 25: rover_demo's method with 16 actors per agent on a randomised kinematic model; "
                "real rover, 3 seeds",
    base={**DEMO.base, "actors": 16, "rover_randomize": 1.0, "episodes": 250, "eval_every": 25,
          "warmup_steps": 1_000, "chunk_episodes": 5},
    seeds=3,
)
