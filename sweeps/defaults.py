"""One learner on one environment with every field its default: the environment's ``default_config()``
(its steps per episode, its reward), the learner's own ``DEFAULTS`` and, where the pair has one, its tuned
preset (``sles_jax/engine/presets.py``; ``--set preset=none`` for the raw defaults); name both with
``--set``, e.g. ``--grid defaults --set env=gymnax:CartPole-v1 --set algorithm=ddqn``.  Without ``--set`` it is the
thesis's DQN (table 3.1) on the 12-bit flip task.  5 seeds.
"""
from sles_jax.engine.grid import Grid

GRID = Grid(
    name="defaults",
    description="one learner on one environment, every field its default: name them with --set env=... "
                "--set algorithm=...",
    base={},
    seeds=5,
)
