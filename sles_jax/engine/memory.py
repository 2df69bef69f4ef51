"""Memory pre-check: estimate a grid's device memory before compiling anything, refuse what cannot fit.

Per graph, the estimate is its carried state -- replay memories, network
parameters, optimizer and exploration states, environment states, computed
exactly from ``jax.eval_shape`` of ``init`` -- plus a working set for one
step's minibatch activations and gradients (every agent, ``max_batch`` rows,
every layer's width, for each network pass the learner declares: 8 for DQN/DDQN, 16 for DDPG; a learning
step's several gradient steps run one after another) and for every actor's and greedy test episode's action.  The actors'
environment states and their transitions' replay slots are part of the carried state.  The chunk donates its state, so the state is
counted once.  Graphs run one after another, so the largest one decides;
with the agent axis sharded, each device holds its share.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import jax
import numpy as np

from sles_jax.engine.config import ConfigError, Static

GiB = 2**30


@dataclass
class Estimate:
    replay: int
    other_state: int
    working: int

    @property
    def total(self) -> int:
        return self.replay + self.other_state + self.working

    def describe(self) -> str:
        return (f"{size(self.total)} (replay {size(self.replay)}, networks/optimizers/envs "
                f"{size(self.other_state)}, working set {size(self.working)})")


def size(n: float) -> str:
    return f"{n / GiB:.2f} GiB" if n >= GiB / 10 else f"{n / 2**20:.1f} MiB"


def nbytes(tree) -> int:
    return sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))


def estimate(static: Static, abstract_carry, agents: int, obs_size: int) -> Estimate:
    """Bytes one graph needs on its devices (all devices together; a pipelined agent is on two)."""
    copies = 2 if static.pipeline else 1
    replay = nbytes(abstract_carry.agents.replay)
    other = nbytes(abstract_carry) - replay
    width = sum(static.hidden) + 4 * obs_size  # hidden layers plus inputs (obs, goal) and outputs
    per_row = width * 4 * static.learner.PASSES
    acting = (static.actors + static.eval_episodes) * width * 4 * 4  # every actor's and test episode's forward pass
    working = agents * (static.max_batch * per_row + acting)
    return Estimate(copies * replay, copies * other, copies * working)


def available(device) -> tuple[int, str]:
    """Bytes one device can hold, and what it is."""
    stats = device.memory_stats() if device.platform != "cpu" else None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"]), f"{device.platform} {device.device_kind}"
    with open("/proc/meminfo") as f:
        info = dict(line.split(":", 1) for line in f)
    return int(info["MemAvailable"].split()[0]) * 1024, "host memory (cpu)"


def plan(estimates: list[Estimate], devices, agents: int, slots: int, fuse: bool = True) -> tuple[list, str]:
    """Which graphs run together, and one line describing the need.

    All graphs form one executable when their summed estimate fits one device's share (they are resident
    together); if only each alone fits, they run one after another and the line says why; if the largest
    alone does not fit, ``ConfigError`` (exit 2).  ``fuse=False`` runs them apart regardless.
    ``SLES_MEMORY_LIMIT_GIB`` caps what a device may use (a shared card, or a test).
    """
    have, what = available(devices[0])
    if os.environ.get("SLES_MEMORY_LIMIT_GIB"):
        have = min(have, int(float(os.environ["SLES_MEMORY_LIMIT_GIB"]) * GiB))
    largest = max(range(len(estimates)), key=lambda i: estimates[i].total)
    share = 1 if devices[0].platform == "cpu" else len(devices)  # CPU devices (one per core) share host memory
    need_one = estimates[largest].total / share
    if need_one > have:
        raise ConfigError(f"the grid needs {size(need_one)} per device but {what} has {size(have)}: "
                          f"run fewer agents ({agents} now: fewer seeds or grid values) or a smaller replay "
                          f"capacity (--set capacity=..., {slots:,} slots now)")
    need_all = sum(e.total for e in estimates) / share
    if len(estimates) == 1 or (fuse and need_all <= have):
        line = (f"memory: {size(need_all)} per device of {what} ({size(have)}) for the "
                + (f"{len(estimates)} graphs in one executable" if len(estimates) > 1 else "graph")
                + f"; the largest: {estimates[largest].describe()}")
        return [list(range(len(estimates)))], line
    why = ("fusing is off (--no-fuse, or a GPU's default: --fuse asks for it)" if not fuse else
           f"together they need {size(need_all)} per device, {what} has {size(have)}")
    return [[i] for i in range(len(estimates))], (
        f"memory: {size(need_one)} per device of {what} ({size(have)}) for the largest graph: "
        f"{estimates[largest].describe()}; the {len(estimates)} graphs run one after another: {why}")
