"""The thesis's batch-size sweep (table 3.1: 16, 32, 64, 128) on shaped bit-flip.

DDQN + EXPR + EG + shaped reward (eq. 3.5) at a fixed n = 12, 50 episodes of
200 flips (the thesis's per-attempt budget, 3.4.2), greedy test after every
episode.  The full n = 1, 2, ... protocol is the bit-flip grids' job.
"""
from sles_jax.engine.grid import Grid

GRID = Grid(
    name="batch_sizes",
    description="DDQN+EXPR+EG on shaped bit-flip (n=12, 50 episodes) x batch 16/32/64/128 x seeds",
    base={"env": "bitflip", "algorithm": "ddqn", "exploration": "eg", "replay": "expr",
          "reward": "shaped", "n": 12, "episodes": 50},
    axes={"batch_size": [16, 32, 64, 128]},
    seeds=5,
)
