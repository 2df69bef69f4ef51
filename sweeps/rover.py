"""Thesis 4.4, table 4.1 and figs 4.17-4.19: the rover learns to find its charging station.

Simple vs real agent x 64 seeds, in MuJoCo MJX; 1 500 episodes x 500 steps;
DDPG (actor lr 1e-4, critic lr 1e-3, tau 0.001, L2 0.001 on the critic,
gamma 0.99, hidden 400/300, tanh output, batch 128) + OU (theta 0.3, mu 0,
sigma 0.3) + EXPR (10^6 slots) + the hybrid reward (eq. 4.2); training starts
after 20 warm-up episodes; the greedy policy is tested for 10 episodes after
every 50th.  GPU work: ``rover_quick`` is the CPU-sized version.
"""
from sles_jax.engine.grid import Grid

TABLE_4_1 = {"env": "rover", "algorithm": "ddpg", "exploration": "ou", "replay": "expr", "reward": "hybrid",
             "actor_lr": 1e-4, "critic_lr": 1e-3, "tau": 0.001, "l2": 0.001, "gamma": 0.99, "hidden": (400, 300),
             "batch_size": 128, "capacity": 1_000_000, "ou_theta": 0.3, "ou_mu": 0.0, "ou_sigma": 0.3,
             "steps_per_episode": 500}

GRID = Grid(
    name="rover",
    description="table 4.1 / fig 4.17: simple vs real rover, DDPG+OU+EXPR+hybrid, MJX, 1500 episodes x 64 seeds",
    base={**TABLE_4_1, "rover_backend": "mjx", "episodes": 1500, "warmup_steps": 20 * 500, "eval_every": 50,
          "eval_episodes": 10, "chunk_episodes": 10},
    axes={"rover_agent": ["simple", "real"]},
    seeds=64,
)
