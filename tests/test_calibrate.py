"""The projection from a few seconds of a graph (``engine/calibrate.py``): what it measures, how it scales."""
import math

import jax
import pytest

from sles_jax.engine import calibrate
from sles_jax.engine.config import Config, group_configs


def graph(agents, **kw):
    base = dict(env="bitflip", n=4, episodes=4, steps_per_episode=16, eval_every=2, eval_episodes=1,
                hidden=(8, 8), batch_size=8, warmup_steps=40, **kw)  # episodes 0 and 1 warm-up only
    (static, _, configs), = group_configs([Config(seed=i, **base) for i in range(agents)])
    return static, configs


def test_the_projection_runs_the_line_through_two_measured_agent_counts(monkeypatch):
    here = len(jax.devices())
    static, configs = graph(600 * here)
    # an episode costs 0.1 s fixed and 0.01 s per agent a device (a warm-up one half that): measured at SMALL and
    # LARGE agents a device
    cost = lambda n: calibrate.Measured(2.0, (0.1 + 0.01 * n) / 2, 0.1 + 0.01 * n, 0.05, n)  # noqa: E731
    monkeypatch.setattr(calibrate, "measure", lambda s, c, agents: cost(math.ceil(agents / here)))
    # 600 agents a device: 2 warm-up episodes of 3.05 s, 2 learning ones of 6.1 s, 2 rounds of tests of 0.05 s
    assert calibrate.graph_seconds(static, configs, here) == pytest.approx(2.0 + 2 * 3.05 + 2 * 6.1 + 2 * 0.05)


def test_a_small_graph_is_measured_at_its_own_size(monkeypatch):
    static, configs = graph(3)
    seen = []
    monkeypatch.setattr(calibrate, "measure", lambda s, c, agents: seen.append(agents) or calibrate.Measured(
        1.0, 0.2, 0.5, 0.25, math.ceil(agents / len(jax.devices()))))
    assert calibrate.graph_seconds(static, configs, len(jax.devices())) == pytest.approx(
        1.0 + 2 * 0.2 + 2 * 0.5 + 2 * 0.25)
    assert seen == [3]


@pytest.mark.slow
def test_a_measurement_times_the_graphs_parts():
    static, configs = graph(6)
    m = calibrate.measure(static, configs, 6)
    assert m.compile_s > 0 and m.test_s > 0 and m.warmup_s > 0 and m.episode_s > 0
    assert m.per_device == math.ceil(6 / len(jax.devices()))


@pytest.mark.full
def test_a_rover_graph_is_measured_on_every_device():
    # the rover's MJX state holds empty arrays, which an executable returns replicated; the next chunk takes them
    # sharded over the agents, so the measurement places the carry between its chunks as a sweep does
    base = dict(env="rover", rover_backend="mjx", algorithm="ddpg", reward="docking", rover_agent="real", episodes=4,
                steps_per_episode=8, eval_every=2, eval_episodes=1, hidden=(8, 8), batch_size=4, warmup_steps=8)
    (static, _, configs), = group_configs([Config(seed=i, **base) for i in range(2 * len(jax.devices()))])
    m = calibrate.measure(static, configs, len(configs))
    assert m.episode_s > 0 and m.per_device == 2
