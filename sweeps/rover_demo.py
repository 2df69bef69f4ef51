"""Issue 16: the real rover learns to dock from demonstrations of a scripted expert.

``rover_docking``'s method (start curriculum 0.8, the ``docking`` reward,
128/128, actor lr 1e-3, tau 0.005, 200-step episodes; kinematic backend) plus
demonstrations (``algorithms/demonstrations.py``): half the training
episodes (``demo_prob`` 0.5) are driven by the scripted docking controller
(``envs_mjx/rover/expert.py``, which sees the true pose) through the agent's
own OU noise, their transitions in the same replay memory, and the actor is
also pulled towards the expert's noise-free actions (``bc_weight``
25.0, TD3+BC-style weighting; ``algorithms/ddpg.py``).  The probes
(benchmarks/RESULTS.md) say why: OU noise docks in 0.2 % of thesis-start
episodes, the expert in 95.6 %, and a clone of the expert on the sensed
state alone docks from 91 % of held-out starts.  Tests and the docking-rate
evaluation (benchmarks/rover_docking.py, 500 steps) start from the thesis's
distribution and drive the learner only.  3 seeds x 1000 episodes: 8.5 minutes
on the 2-core CPU; docking from held-out thesis starts 0.885 kinematic / 0.753 MJX (seeds 0-2),
0.899 / 0.773 over seeds 0-5 (benchmarks/RESULTS.md).
"""
from sles_jax.engine.grid import Grid
from sweeps.rover_docking import GRID as DOCKING

DEMOS = {"demo_prob": 0.5, "bc_weight": 25.0}

GRID = Grid(
    name="rover_demo",
    description="issue 16: rover_docking + demonstrations of the scripted expert (demo_prob 0.5, behaviour "
                "cloning bc_weight 25.0); real rover, kinematic, 1000 episodes x 200 steps x 3 seeds",
    base={**DOCKING.base, **DEMOS, "episodes": 1000, "eval_every": 50},
    seeds=3,
)
