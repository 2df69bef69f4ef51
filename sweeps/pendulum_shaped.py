"""Thesis fig. 3.8: the pendulum with the shaped reward (eq. 3.6), torque limited to +-1 N*m.

DDPG x {EGC, OU} and DQN, DDQN x EG (21 discrete torques), each with EXPR and
PPROP, x batch sizes 16/32/64/128; 250 episodes x 300 steps, greedy test of
20 episodes after every 10th episode (thesis 3.4.3).  PPROP and EXPR share a
graph (EXPR is PPROP with alpha 0).  Also HER and HERGD (over EXPR) for each
learner: the thesis ran them and left them out of fig. 3.8 because they
"performed poorly" (3.4.3), a finding that needs them to be tested.
"""
from sles_jax.engine.grid import Grid

LEARNERS = [
    {"algorithm": "ddpg", "exploration": "egc"},
    {"algorithm": "ddpg", "exploration": "ou"},
    {"algorithm": "dqn", "exploration": "eg"},
    {"algorithm": "ddqn", "exploration": "eg"},
]
PLAIN = [{**m, "replay": r} for m in LEARNERS for r in ("expr", "pprop")]
METHODS = PLAIN + [{**m, "replay": "expr", "hindsight": h} for m in LEARNERS for h in ("her", "hergd")]
PROTOCOL = {"env": "pendulum", "replay": "expr", "max_torque": 1.0, "episodes": 250, "steps_per_episode": 300,
            "eval_every": 10, "eval_episodes": 20}

GRID = Grid(
    name="pendulum_shaped",
    description="fig 3.8: pendulum, shaped reward: DDPG x {EGC, OU}, DQN/DDQN x EG, {EXPR, PPROP, HER, HERGD} x "
                "batch 16..128",
    base={**PROTOCOL, "reward": "shaped"},
    axes={"method": METHODS, "batch_size": [16, 32, 64, 128]},
    seeds=5,
)
