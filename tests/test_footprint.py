"""A whole learner's footprint (``sles_jax/engine/footprint.py``) against bytes counted by hand from each
learner's architecture (hidden 8, 8): dense layer ``i -> o`` holds ``i o`` kernel entries and ``o`` biases."""
import jax
import numpy as np
import pytest

from sles_jax.engine import footprint
from sles_jax.engine.config import Config, group_configs, stack_hparams
from sles_jax.engine.train import make_train

H = 8


def dense(i, o):
    return i * o + o


def entries(*shapes):
    """Kernel entries and output units of layers ``(i, o)``: what int8/int4 store besides float32 scales."""
    return sum(i * o for i, o in shapes), sum(o for _, o in shapes)


def measured(algorithm, env, **kw):
    cfg = Config(algorithm=algorithm, env=env, hidden=(H, H), episodes=2, steps_per_episode=10, batch_size=4,
                 warmup_steps=2, **kw)
    (static, _, configs), = group_configs([cfg])
    carry = jax.eval_shape(make_train(static).init, stack_hparams(configs), jax.ShapeDtypeStruct((1, 2), np.uint32))
    return static, footprint.of_graph(static, carry)


def quantised(layers, precision):
    """Bytes of layers at int8 / int4: kernel entries at 8 / 4 bits, a float32 scale and bias per output unit."""
    k, out = entries(*layers)
    bits = {"int8": 8, "int4": 4}[precision]
    return sum(-(-i * o * bits // 8) for i, o in layers) + 8 * out if k else 0


def test_dqn_on_four_bits_by_hand():
    static, fp = measured("dqn", "bitflip", n=4)
    layers = [(4, H), (H, H), (H, 4)]  # 4 bits in, one Q-value per bit out
    floats = sum(dense(i, o) for i, o in layers)
    assert fp["bytes_acting_float32"] == 4 * floats == 592
    assert fp["bytes_networks_float32"] == 2 * 4 * floats  # online and target networks
    assert fp["bytes_acting_int8"] == quantised(layers, "int8") == 32 + 64 + 32 + 8 * 20
    assert fp["bytes_acting_int4"] == quantised(layers, "int4") == 16 + 32 + 16 + 8 * 20
    assert fp["bytes_networks_int8"] == 2 * quantised(layers, "int8")
    assert fp["bytes_optimizer"] == 2 * 4 * floats + 4  # Adam's two moments and its int32 step count
    # replay: 20 slots (2 episodes x 10 steps) of uint8 obs and next obs (4 each), a uint8 action, a float32
    # reward, a bool terminal and an int32 step; the ring's int32 position and size
    assert static.slots == 20 and fp["bytes_replay"] == 20 * (4 + 4 + 1 + 4 + 1 + 4) + 8
    assert fp["bytes_total_int8"] == fp["bytes_networks_int8"] + fp["bytes_optimizer"] + fp["bytes_replay"]


@pytest.mark.parametrize("algorithm", ["ddpg", "td3", "sac"])
def test_actor_critic_learners_on_the_pendulum_by_hand(algorithm):
    _, fp = measured(algorithm, "pendulum")
    obs, act = 3, 1
    actor_out = 2 * act if algorithm == "sac" else act  # SAC's actor: mean and log-std
    actor = [(obs, H), (H, H), (H, actor_out)]
    # DDPG's critic takes the action at its second layer (critic_action_layer 1), TD3's and SAC's at the first
    critic = [(obs, H), (H + act, H), (H, 1)] if algorithm == "ddpg" else [(obs + act, H), (H, H), (H, 1)]
    critics = 1 if algorithm == "ddpg" else 2
    a, c = (sum(dense(i, o) for i, o in x) for x in (actor, critic))
    params = a + critics * c + (1 if algorithm == "sac" else 0)  # SAC: its log-temperature
    target = {"ddpg": a + c, "td3": a + 2 * c, "sac": 2 * c}[algorithm]  # SAC keeps no target actor
    assert fp["bytes_acting_float32"] == 4 * sum(dense(i, o) for i, o in [(obs, H), (H, H), (H, act)])
    if algorithm != "sac":
        assert fp["bytes_networks_float32"] == 4 * (params + target)
        assert fp["bytes_networks_int8"] == (quantised(actor, "int8") + critics * quantised(critic, "int8")) * 2
    else:
        assert fp["bytes_networks_float32"] == 4 * (params - 1 + target)  # log-temperature: an optimizer field
    assert fp["bytes_replay"] == 20 * (4 * obs + 4 * act + 4 + 4 * obs + 1 + 4) + 8  # float32 obs and action


@pytest.mark.parametrize("algorithm", ["ppo", "a2c"])
def test_on_policy_learners_count_their_rollout(algorithm):
    static, fp = measured(algorithm, "pendulum")
    # the rollout: rollout_steps x actors slots of float32 obs, action, reward, next obs, a bool terminal, an
    # int32 step and a bool episode end (GAE's cut); no ring counters (engine/on_policy.py writes it by step)
    assert static.memory_slots == static.rollout_steps * static.actors
    assert fp["bytes_replay"] == static.memory_slots * (4 * 3 + 4 + 4 + 4 * 3 + 1 + 4 + 1)
    # PPO's Adam keeps two moments of every trained parameter, A2C's RMSprop one
    assert fp["bytes_optimizer"] > fp["bytes_networks_float32"] if algorithm == "ppo" else (
        fp["bytes_optimizer"] < fp["bytes_networks_float32"])


@pytest.mark.full  # the footprint by hand: the tests above
def test_a_sweep_records_the_footprint_in_its_summary(tmp_path):
    from sles_jax import Grid, run_sweep

    res = run_sweep(Grid(name="fp", description="", base={"n": 4, "episodes": 2, "steps_per_episode": 10,
                                                          "hidden": (H, H), "batch_size": 4, "warmup_steps": 2},
                         axes={"capacity": [10, 20]}, seeds=1), out=tmp_path / "fp", progress=False)
    replay = [r["bytes_replay"] for r in res.summary]
    assert replay == [10 * 18 + 8, 20 * 18 + 8]  # capacity x one transition's bytes
    assert all(r["bytes_acting_float32"] == 592 for r in res.summary)


def test_the_memory_fronts_pareto_points_are_those_no_smaller_point_beats():
    from benchmarks.memory_front import pareto

    rows = [{"bytes_total": b, "success": s} for b, s in [(10, 0.1), (20, 0.1), (30, 0.5), (25, 0.4), (40, 0.45),
                                                           (50, 0.9), (15, 0.0)]]
    front = [(r["bytes_total"], r["success"]) for r in pareto(rows)]
    assert front == [(10, 0.1), (25, 0.4), (30, 0.5), (50, 0.9)]
    for b, s in ((r["bytes_total"], r["success"]) for r in rows):  # every other point is beaten by a front one
        assert (b, s) in front or any(fb <= b and fs >= s for fb, fs in front)
