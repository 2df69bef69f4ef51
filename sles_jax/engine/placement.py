"""Where agents live: the agent axis sharded over every device of every process.

A sweep's agents are independent, so splitting the agent axis across devices
needs no communication; the agent count is padded to a multiple of the
device count (copies of the last agent, dropped from the results).  One
process sees its local devices; with ``jax.distributed`` (``--distributed``)
every host runs the same command and ``jax.devices()`` spans them all: arrays
are assembled from each process's shards and gathered back the same way, so
single- and multi-host runs take this one code path.
"""
from __future__ import annotations

import math

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec


class Placement:
    """``graphs``: the agent counts of the graphs to place; on one host only as many devices are used as
    shorten the slowest chunk (sum over graphs of ``ceil(agents / devices)``, ties to fewer devices), so
    one agent on a 2-core CPU is not padded to two (``engine/codegen.py`` makes a device per core)."""

    def __init__(self, devices=None, graphs=()):
        devices = list(devices or jax.devices())
        if graphs and jax.process_count() == 1:
            used = min(range(1, len(devices) + 1), key=lambda d: (sum(math.ceil(a / d) for a in graphs), d))
            devices = devices[:used]
        self.devices = devices
        self.mesh = Mesh(np.array(self.devices), ("agents",))
        self.agents = NamedSharding(self.mesh, PartitionSpec("agents"))
        self.replicated = NamedSharding(self.mesh, PartitionSpec())

    @classmethod
    def dividing(cls, agents: int) -> "Placement":
        """On one host, the most devices that divide ``agents`` (a search's exchanges span the whole axis)."""
        devices = jax.devices()
        if jax.process_count() == 1:
            devices = devices[:max(d for d in range(1, len(devices) + 1) if agents % d == 0)]
        return cls(devices)

    @property
    def count(self) -> int:
        return len(self.devices)

    def padded(self, agents: int) -> int:
        return self.count * math.ceil(agents / self.count)

    def sharding_of(self, x) -> NamedSharding:
        """Agent-sharded for arrays with a leading agent axis, replicated for scalars."""
        return self.agents if np.ndim(x) else self.replicated

    def put(self, tree):
        """Host arrays (identical on every process) -> global arrays, agent axis sharded."""
        def one(x):
            x = np.asarray(x)
            return jax.make_array_from_callback(x.shape, self.sharding_of(x), lambda index: x[index])
        return jax.tree.map(one, tree)

    def place(self, tree):
        """Device arrays (e.g. what ``Train.init`` returned, whose shardings XLA chose) -> this placement's."""
        return jax.device_put(tree, jax.tree.map(self.sharding_of, tree))

    def abstract(self, tree):
        """ShapeDtypeStructs of ``tree`` with this placement's shardings (for compiling and restoring)."""
        return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=self.sharding_of(x)), tree)

    def get(self, tree):
        """Global arrays -> NumPy on every process."""
        if jax.process_count() == 1:
            return jax.device_get(tree)
        return multihost_utils.process_allgather(tree, tiled=True)


def pad_agents(items: list, count: int) -> list:
    """``items`` extended to ``count`` by repeating the last one."""
    return list(items) + [items[-1]] * (count - len(items))
