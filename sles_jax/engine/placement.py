"""Where agents live: the agent axis sharded over every device of every process.

A sweep's agents are independent, so splitting the agent axis across devices
needs no communication; the agent count is padded to a multiple of the
device count (copies of the last agent, dropped from the results).  One
process sees its local devices; with ``jax.distributed`` (``--distributed``)
every host runs the same command and ``jax.devices()`` spans them all: arrays
are assembled from each process's shards and gathered back the same way, so
single- and multi-host runs take this one code path.

A sweep with a pipelined graph (``pipeline``, ``engine/pipeline.py``) places
its agents over device pairs: a mesh of ``agents`` x ``stage`` (2), each
agent's actors on one device of its pair and its learner on the other.
"""
from __future__ import annotations

import math

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from sles_jax.engine.config import ConfigError


class Placement:
    """``graphs``: the agent counts of the graphs to place; on one host only as many devices are used as
    shorten the slowest chunk (sum over graphs of ``ceil(agents / devices)``, ties to fewer devices), so
    one agent on a 2-core CPU is not padded to two (``engine/codegen.py`` makes a device per core).
    ``stages`` 2: every device pair is one place for agents (:func:`stages_for`)."""

    def __init__(self, devices=None, graphs=(), stages: int = 1):
        devices = list(devices or jax.devices())
        if stages > 1:
            self.devices, self.mesh = devices, pair_mesh(devices)
        else:
            if graphs and jax.process_count() == 1:
                used = min(range(1, len(devices) + 1), key=lambda d: (sum(math.ceil(a / d) for a in graphs), d))
                devices = devices[:used]
            self.devices, self.mesh = devices, Mesh(np.array(devices), ("agents",))
        self.agents = NamedSharding(self.mesh, PartitionSpec("agents"))
        self.replicated = NamedSharding(self.mesh, PartitionSpec())

    @classmethod
    def dividing(cls, agents: int, stages: int = 1) -> "Placement":
        """On one host, the most places (devices, or pairs with ``stages`` 2) that divide ``agents`` (a search's
        exchanges span the whole axis)."""
        devices = jax.devices()
        if stages > 1:
            pair_mesh(devices)  # refuses too few devices in one line
        if jax.process_count() == 1:
            places = max(d for d in range(1, len(devices) // stages + 1) if agents % d == 0)
            devices = devices[:places * stages]
        return cls(devices, stages=stages)

    @property
    def count(self) -> int:
        """Places for agents: devices, or device pairs with stages."""
        return self.mesh.shape["agents"]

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


def pair_mesh(devices=None) -> Mesh:
    """A pipeline's mesh over ``devices`` (default: all): ``agents`` x ``stage`` (2)."""
    devices = list(jax.devices() if devices is None else devices)
    if len(devices) < 2 or len(devices) % 2:
        raise ConfigError(f"invalid pipeline: it needs an even number of devices, at least 2 (this process has "
                          f"{len(devices)}; on a CPU the engine makes one per core, SLES_CPU_DEVICES sets it)")
    return Mesh(np.array(devices).reshape(-1, 2), ("agents", "stage"))


def stages_for(statics) -> int:
    """Devices per agent for a sweep of these graphs: 2 where any graph pipelines (the others' agents are then
    computed on both devices of their pair, alike), else 1."""
    return 2 if any(s.pipeline for s in statics) else 1


def pad_agents(items: list, count: int) -> list:
    """``items`` extended to ``count`` by repeating the last one."""
    return list(items) + [items[-1]] * (count - len(items))
