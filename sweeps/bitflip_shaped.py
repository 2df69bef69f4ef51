"""Thesis fig. 3.6: the bit-flip protocol with the shaped reward (eq. 3.5); as ``bitflip_nonshaped``."""
from sles_jax.engine.grid import Grid
from sweeps.bitflip_nonshaped import METHODS, PROTOCOL

GRID = Grid(
    name="bitflip_shaped",
    description="fig 3.6: bit-flip protocol, shaped: DQN/DDQN/DDPG x EXPR/PPROP/HER/HERGD x batch",
    base={**PROTOCOL, "reward": "shaped"},
    axes={"method": METHODS, "batch_size": [16, 32, 64, 128]},
    seeds=5,
    task="bitflip_protocol",
)
