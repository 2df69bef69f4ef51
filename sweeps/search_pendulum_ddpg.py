"""A search task: DDPG on the pendulum with the non-shaped reward (eq. 3.7: +1 within 1 degree of upright).

Gymnasium's Pendulum-v1 (torque +-2 N*m, 200-step episodes; the thesis's
+-1 N*m needs several swings and hundreds of episodes, fig. 3.9), 40
episodes, a greedy test of 5 episodes after every 4th; table 3.1's DDPG
defaults with OU noise and EXPR.  ``SPACE``: learning rates, tau, gamma,
batch size, the exploration method (thesis E: EGC, OU, OUA) and its noise, in the
ranges common in DDPG code.
"""
from sles_jax.engine.grid import Grid
from sles_jax.engine.space import Choice, LogUniform, Space, Uniform

GRID = Grid(
    name="search_pendulum_ddpg",
    description="DDPG + OU + EXPR, pendulum +-2 N*m, non-shaped reward, 40 x 200 steps",
    base={"env": "pendulum", "algorithm": "ddpg", "exploration": "ou", "replay": "expr", "reward": "nonshaped",
          "max_torque": 2.0, "episodes": 40, "steps_per_episode": 200, "eval_every": 4, "eval_episodes": 5,
          "warmup_steps": 1000},
    seeds=5,
)

SPACE = Space({
    "actor_lr": LogUniform(1e-4, 1e-2),
    "critic_lr": LogUniform(1e-4, 1e-2),
    "tau": LogUniform(1e-3, 1e-1),
    "gamma": Uniform(0.9, 0.99),
    "batch_size": Choice((32, 64, 128)),
    "exploration": Choice(("egc", "ou", "oua")),
    "ou_sigma": LogUniform(0.1, 1.0),
    "eps_end": Uniform(0.0, 0.3),
})
