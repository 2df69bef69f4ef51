"""A search task: DDQN + HER on bit-flip with random goals at n = 20, where table 3.1's defaults fail.

The HER paper's bit-flip (Andrychowicz et al. 2017, sec. 3.1: random start
and goal at every reset, the goal given to the network, n flips per
episode) with the thesis's DDQN + HER (future, k = 4), non-shaped reward
(eq. 3.4) and table 3.1's defaults, 400 episodes x 20 flips; a greedy test on
50 random goals after every 40th episode (success: the goal within n flips).
Within this budget the defaults solve 0.10 of the last test (5 seeds; at
n = 16 in 640 x 16 flips they already solve 0.96, at n = 12 all):
benchmarks/RESULTS.md.  ``SPACE`` is what ``python -m sles_jax.search
--grid search_her_bitflip`` searches: the learner's, exploration's and HER's
dynamic keys and the input map, in the ranges common in DQN and HER code.
"""
from sles_jax.engine.grid import Grid
from sles_jax.engine.space import Choice, LogUniform, Space, Uniform

GRID = Grid(
    name="search_her_bitflip",
    description="DDQN + HER, bit-flip, 20 random bits, non-shaped, 400 x 20 flips: table 3.1's defaults fail",
    base={"env": "bitflip", "algorithm": "ddqn", "replay": "expr", "hindsight": "her", "reward": "nonshaped",
          "random_goal": True, "n": 20, "episodes": 400, "steps_per_episode": 20, "eval_every": 40,
          "eval_episodes": 50},
    seeds=5,
)

SPACE = Space({
    "lr": LogUniform(1e-4, 3e-3),
    "tau": LogUniform(1e-3, 5e-2),
    "gamma": Uniform(0.9, 0.99),
    "batch_size": Choice((32, 64, 128)),
    "eps_end": Uniform(0.05, 0.5),
    "her_k": Choice((2, 4, 8)),
    "input_scale": Choice((1.0, 2.0)),
    "input_shift": Choice((0.0, -1.0)),
}, score="solved")
