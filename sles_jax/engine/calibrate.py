"""A graph's training time on the machine at hand, projected from a few seconds of running it (issue 44).

:func:`graph_seconds` compiles the graph itself (its static config: networks, memory, batch, episode length,
tests) with one episode per chunk for a few of its agents, runs two chunks, and times the second and one call
of its greedy tests -- at two agent counts (:data:`SMALL`, :data:`LARGE` agents a device, or the graph's own
count where it is smaller), since a step's cost is a fixed part plus a part per agent.  The line through the
two points, at the agents each device carries in the real run, gives::

    seconds = compile + episodes x training episode + tests x one round of tests

Every step of an episode costs the same after compilation: an off-policy learner computes its gradient step
in the warm-up too (``engine/off_policy.py``), an on-policy one updates where its rollouts end.  The devices
are the placement's of the whole stage (``engine/placement.py``).
"""
from __future__ import annotations

import dataclasses
import math
import time

import jax
import numpy as np

from sles_jax.engine.config import Static, stack_hparams
from sles_jax.engine.placement import Placement, pad_agents, stages_for
from sles_jax.engine.train import make_train

SMALL, LARGE = 8, 64  # agents a device at the two measured points


@dataclasses.dataclass(frozen=True)
class Measured:
    compile_s: float
    episode_s: float  # one training episode of the measured agents, without its tests
    test_s: float  # one round of greedy tests of the measured agents
    per_device: int  # measured agents a device


def measure(static: Static, configs: list, agents: int) -> Measured:
    """A graph's compile time and the time of one training episode and one round of tests for its first
    ``agents`` agents (``configs``: its agents' resolved configs)."""
    one = dataclasses.replace(static, chunk_episodes=1)
    placement = Placement(graphs=[agents], stages=stages_for([static]))
    train = make_train(one, placement.mesh)
    hp = placement.put(stack_hparams(pad_agents(configs[:agents], placement.padded(agents))))
    carry = placement.place(train.init(hp, placement.put(np.asarray(jax.vmap(jax.random.PRNGKey)(
        np.asarray(hp.seed))))))
    start = time.perf_counter()
    chunk = train.chunk.lower(carry, hp).compile()
    compile_s = time.perf_counter() - start
    carry, metrics = chunk(carry, hp)  # episode 0
    jax.block_until_ready(metrics)
    start = time.perf_counter()
    carry, metrics = chunk(carry, hp)  # episode 1, its tests where they are due
    jax.block_until_ready(metrics)
    chunk_s = time.perf_counter() - start
    jax.block_until_ready(train.evaluate(carry.agents, hp))  # compiled and warm
    start = time.perf_counter()
    jax.block_until_ready(train.evaluate(carry.agents, hp))
    test_s = time.perf_counter() - start
    tested = 2 % static.eval_every == 0  # episode 1 ends with tests
    return Measured(compile_s, max(chunk_s - tested * test_s, 0.0), test_s,
                    math.ceil(agents / len(placement.devices)))


def graph_seconds(static: Static, configs: list, devices: int) -> float:
    """The projected seconds of training ``configs`` (one graph) on ``devices`` devices of this machine."""
    here = len(jax.devices())
    small = measure(static, configs, min(len(configs), SMALL * here))
    large = small if len(configs) <= SMALL * here else measure(static, configs, min(len(configs), LARGE * here))
    per_device = math.ceil(len(configs) / devices)

    def at(a: float, b: float) -> float:  # the line through the two points, at the real run's agents a device
        if large.per_device == small.per_device:
            return a * per_device / small.per_device
        return a + (b - a) * (per_device - small.per_device) / (large.per_device - small.per_device)

    return large.compile_s + (static.episodes * at(small.episode_s, large.episode_s)
                              + static.num_evals * at(small.test_s, large.test_s))
