"""A graph's training time on the machine at hand, projected from a few seconds of running it (issue 44).

:func:`graph_seconds` compiles the graph itself (its static config: networks, memory, batch, episode length,
tests) with one episode per chunk for a few of its agents, runs two chunks and times each and one call of its
greedy tests -- at two agent counts (:data:`SMALL`, :data:`LARGE` agents a device, or the graph's own count
where it is smaller), since a step's cost is a fixed part plus a part per agent.  The line through the two
points, at the agents each device carries in the real run, gives::

    seconds = compile + warm-up episodes x one of them + learning episodes x one of them + tests x one round

An off-policy learner's warm-up skips the gradient step, so its graph is measured with a warm-up of one
episode: the first chunk times a warm-up episode, the second a learning one; the real run's warm-up episodes
are ``warmup_steps // steps_per_episode``.  An on-policy learner's two episodes are averaged (its updates fall
where its rollouts end; with T > 2 S neither may hold one, and the projection is short).  The devices are the
placement's of the whole stage (``engine/placement.py``).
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
    warmup_s: float  # one warm-up episode of the measured agents (off-policy: no gradient step)
    episode_s: float  # one learning episode of the measured agents, without its tests
    test_s: float  # one round of greedy tests of the measured agents
    per_device: int  # measured agents a device


def measure(static: Static, configs: list, agents: int) -> Measured:
    """A graph's compile time and the time of one training episode and one round of tests for its first
    ``agents`` agents (``configs``: its agents' resolved configs)."""
    one = dataclasses.replace(static, chunk_episodes=1,
                              warmup_steps=static.warmup_steps if static.on_policy else static.steps_per_episode)
    placement = Placement(graphs=[agents], stages=stages_for([static]))
    train = make_train(one, placement.mesh)
    hp = placement.put(stack_hparams(pad_agents(configs[:agents], placement.padded(agents))))
    carry = placement.place(train.init(hp, placement.put(np.asarray(jax.vmap(jax.random.PRNGKey)(
        np.asarray(hp.seed))))))
    start = time.perf_counter()
    chunks = train.compiled(carry, hp)  # an accelerator's off-policy graph: episode 1 has its own program
    compile_s = time.perf_counter() - start
    times = []
    for chunk in chunks:  # episode 0 (off-policy: the warm-up), episode 1 and its tests where they are due
        start = time.perf_counter()
        carry, metrics = chunk(carry, hp)
        carry = placement.place(carry)  # the executable returns empty arrays (MJX's) replicated: as it takes them
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - start)
    jax.block_until_ready(train.evaluate(carry.agents, hp))  # compiled and warm
    start = time.perf_counter()
    jax.block_until_ready(train.evaluate(carry.agents, hp))
    test_s = time.perf_counter() - start
    warmup_s, episode_s = times[0] - (static.eval_every == 1) * test_s, times[1] - (2 % static.eval_every == 0) * test_s
    if static.on_policy:
        warmup_s = episode_s = (warmup_s + episode_s) / 2
    return Measured(compile_s, max(warmup_s, 0.0), max(episode_s, 0.0), test_s,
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

    warm = 0 if static.on_policy else min(static.episodes, static.warmup_steps // static.steps_per_episode)
    return large.compile_s + (warm * at(small.warmup_s, large.warmup_s)
                              + (static.episodes - warm) * at(small.episode_s, large.episode_s)
                              + static.num_evals * at(small.test_s, large.test_s))
