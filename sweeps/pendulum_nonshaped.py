"""Thesis fig. 3.9: the pendulum with the non-shaped reward (eq. 3.7: +1 within 1 degree of upright).

The learners and protocol of ``pendulum_shaped``, each with EXPR, PPROP,
HERGD and HER (both over EXPR).  HERGD's goal is the first state reached
within 1 degree of upright; HER is given the upright goal.  The thesis ran
HER and left it out of fig. 3.9 as "quite the same result as HERGD" (3.4.3).
"""
from sles_jax.engine.grid import Grid
from sweeps.pendulum_shaped import LEARNERS, PROTOCOL
from sweeps.pendulum_shaped import PLAIN

METHODS = PLAIN + [{**m, "replay": "expr", "hindsight": h} for m in LEARNERS for h in ("hergd", "her")]

GRID = Grid(
    name="pendulum_nonshaped",
    description="fig 3.9: pendulum, non-shaped reward: DDPG x {EGC, OU}, DQN/DDQN x EG, {EXPR, PPROP, HERGD, HER} "
                "x batch 16..128",
    base={**PROTOCOL, "reward": "nonshaped"},
    axes={"method": METHODS, "batch_size": [16, 32, 64, 128]},
    seeds=5,
)
