"""Thesis figs 3.4 (success rate) and 3.5 (training time): the bit-flip protocol, non-shaped reward (eq. 3.4).

DQN, DDQN (epsilon-greedy) and DDPG (EGC, its [-1, 1] output split into n
sections) x {EXPR, PPROP, HER, HERGD, HERGD(PPROP)} x batch 16/32/64/128
(HERGD over PPROP is table 3.3's best for non-shaped rewards); the protocol of
``sles_jax/protocol.py``: n = 1 .. n_max (default 32, ``--set n_max=...``),
5 attempts (seeds) of at most 50 episodes x 200 flips, a greedy test after
every episode.  Two graphs (the DQN family and DDPG); every n, attempt,
method and batch size is data.
"""
from sles_jax.engine.grid import Grid

MEMORIES = [{"replay": "expr", "hindsight": "none"}, {"replay": "pprop", "hindsight": "none"},
            {"replay": "expr", "hindsight": "her"}, {"replay": "expr", "hindsight": "hergd"},
            {"replay": "pprop", "hindsight": "hergd"}]
METHODS = [{"algorithm": a, **m} for a in ("dqn", "ddqn", "ddpg") for m in MEMORIES]
PROTOCOL = {"env": "bitflip", "episodes": 50, "steps_per_episode": 200, "eval_every": 1, "eval_episodes": 1,
            "n_max": 32}

GRID = Grid(
    name="bitflip_nonshaped",
    description="figs 3.4/3.5: bit-flip protocol, non-shaped: DQN/DDQN/DDPG x EXPR/PPROP/HER/HERGD x batch",
    base={**PROTOCOL, "reward": "nonshaped"},
    axes={"method": METHODS, "batch_size": [16, 32, 64, 128]},
    seeds=5,
    task="bitflip_protocol",
)
