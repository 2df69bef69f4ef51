"""Agent-steps per second of the training graph (one env step + one gradient step per agent-step).

    python benchmarks/throughput.py                          # both tasks, 1, 64, 1024 agents
    python benchmarks/throughput.py --task ddpg --agents 1 64 --steps 50

Tasks: ``ddqn`` -- DDQN + EXPR + EG on shaped bit-flip (n = 12); ``ddpg`` --
DDPG + EXPR + OU on the shaped pendulum (torque +-2); ``td3`` -- the same with
TD3 (``benchmarks/anchors.py`` sets it like rejax's); ``rover_mjx`` -- the
real rover in MJX as ``--grid rover_mjx`` trains it (its 128-128 networks, 4
actors, 4 gradient steps per vector step, demonstrations; one agent only: the
runner places an MJX state over several devices, this script does not).  The
others with the thesis's networks (hidden 64/128); all with batch 64 (``--set
batch_size=...``), a gradient step from the first step on (no warm-up) and no
evaluation inside the timed chunks.  Compilation and a first warm chunk are
excluded; the time is the median over ``--repeats`` chunk calls of
``--steps`` steps each.  The agents are placed as a sweep places them: on the
CPU over one device per core (``SLES_CPU_DEVICES=1`` for one), padded to a
multiple of the devices used (only the asked-for agents count).  Prints a
Markdown table row per task and agent count, with the device; ``--set
key=value`` changes the measured config (``--set pipeline=K``: actors and
learner on two devices, ``engine/pipeline.py``).
"""
from __future__ import annotations

import argparse
import statistics
import time

import jax
import numpy as np

from sles_jax.engine import codegen
from sles_jax.engine.config import Config, group_configs, parse_set, stack_hparams
from sles_jax.engine.placement import Placement, pad_agents, stages_for
from sles_jax.engine.results import device_description
from sles_jax.engine.train import make_train
from sweeps.rover_mjx import GRID as ROVER_MJX


SCHEDULE = ("episodes", "eval_every", "eval_episodes", "chunk_episodes", "warmup_steps", "steps_per_episode")
TASKS = {
    "ddqn": dict(env="bitflip", algorithm="ddqn", n=12, reward="shaped"),
    "ddpg": dict(env="pendulum", algorithm="ddpg", exploration="ou", max_torque=2.0, reward="shaped"),
    # TD3 as it was measured before it had defaults of its own (issue 24): the thesis's networks and critic
    "td3": dict(env="pendulum", algorithm="td3", exploration="ou", max_torque=2.0, reward="shaped", hidden=(64, 128),
                critic_action_layer=1),
    "ppo": dict(env="gymnax:CartPole-v1", algorithm="ppo", reward="env"),  # its defaults: 8 actors, T 128
    # the real rover in MJX as --grid rover_mjx trains it: 4 actors, 4 gradient steps per vector step, demonstrations
    "rover_mjx": {k: v for k, v in ROVER_MJX.base.items() if k not in SCHEDULE},
}


def prepare(task: str, agents: int, steps: int, overrides: dict | None = None, chunks: int = 2,
            branch_free: bool | None = None):
    """The task's graph for ``agents`` agents, compiled: ``(train, compiled chunk, carry, hparams, compile s)``
    (``branch_free``: ``make_train``'s; default the device's own loop).

    ``overrides`` may set ``episodes`` to size the replay memory as a long run
    would (only ``chunks`` chunks are meant to run; the evaluation at the end never does)."""
    episodes = max(chunks + 1, (overrides or {}).get("episodes", 0))
    cfg = Config(**{**TASKS[task], "batch_size": 64, "steps_per_episode": steps,
                    "warmup_steps": (overrides or {}).get("pipeline", 0),  # a pipeline's memory lags K steps
                    **(overrides or {}), "episodes": episodes, "eval_every": episodes})
    [(static, _, configs)] = group_configs([cfg.replace(seed=i) for i in range(agents)])
    placement = Placement(graphs=[agents], stages=stages_for([static]))  # as a sweep places them
    train = make_train(static, placement.mesh, branch_free)
    configs = pad_agents(configs, placement.padded(agents))
    hp = placement.put(stack_hparams(configs))
    carry = placement.place(train.init(hp, placement.put(np.asarray(jax.vmap(jax.random.PRNGKey)(np.asarray(hp.seed))))))
    start = time.perf_counter()
    chunk = train.chunk.lower(carry, hp).compile()
    return train, chunk, carry, hp, time.perf_counter() - start


def measure(task: str, agents: int, steps: int, repeats: int, overrides: dict | None = None,
            branch_free: bool | None = None) -> tuple[float, float]:
    """Agent-steps per second (median over ``repeats`` chunks after a warm one) and compile seconds."""
    _, chunk, carry, hp, compile_s = prepare(task, agents, steps, overrides, chunks=repeats + 1, branch_free=branch_free)
    carry, m = chunk(carry, hp)
    jax.block_until_ready(m)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        carry, m = chunk(carry, hp)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - start)
    assert not np.isinf(np.asarray(m["loss"])).any()  # NaN = no gradient step yet (warm-up)
    return agents * steps / statistics.median(times), compile_s


def difference_graphs(task: str, agents: int, steps: int, chunks: int, overrides: dict | None = None,
                      branch_free: bool | None = None) -> list:
    """:func:`prepare`'s graphs of ``steps`` and ``2 x steps`` steps an episode for at least ``chunks`` chunks
    each, of as many steps in all (the shorter with twice the episodes: the same replay memory)."""
    episodes = max(chunks + 1, (overrides or {}).get("episodes", 0))
    return [prepare(task, agents, n, {**(overrides or {}), "episodes": e}, chunks, branch_free)
            for n, e in ((steps, 2 * episodes), (2 * steps, episodes))]


def measure_difference(task: str, agents: int, steps: int, repeats: int, overrides: dict | None = None,
                       branch_free: bool | None = None) -> tuple[float, float]:
    """``(agent-steps/s, seconds)``: the rate of ``steps`` steps beyond a chunk's own and a chunk call's fixed
    cost.  The rate is the difference between chunks of ``2 x steps`` and of ``steps`` steps (the median of
    ``repeats`` calls of each, interleaved, after a warm one), so what a call pays whatever its length -- its
    dispatch, the episode's start and end, the metrics out -- drops out, as it does from
    ``benchmarks/anchors.py``'s rate of rejax (a run of twice the steps against one of the steps); the fixed
    cost is what the shorter chunk took beyond its steps at that rate.  Both graphs run as many steps in all
    (the shorter twice the episodes), so their replay memories are the same size."""
    graphs = [list(x[1:4]) for x in difference_graphs(task, agents, steps, repeats + 1, overrides, branch_free)]
    times = [[], []]
    for rep in range(repeats + 1):
        for graph, seconds in zip(graphs, times):
            chunk, carry, hp = graph
            start = time.perf_counter()
            carry, m = chunk(carry, hp)
            jax.block_until_ready(m)
            if rep:  # the first call of each warms it
                seconds.append(time.perf_counter() - start)
            graph[1] = carry
    short, long = (statistics.median(t) for t in times)
    if long <= short:
        raise RuntimeError(f"a chunk of {2 * steps} steps was not slower than one of {steps}: the machine too noisy "
                           "to time it")
    return agents * steps / (long - short), 2 * short - long


def main() -> None:
    codegen.configure()  # as the engine's command lines run
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", choices=sorted(TASKS), nargs="+", default=["ddpg", "ddqn"])
    p.add_argument("--agents", type=int, nargs="+", default=[1, 64, 1024])
    p.add_argument("--steps", type=int, default=200, help="env steps per timed chunk")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    p.add_argument("--loop", choices=("device", "branch-free", "branch-per-step"), default="device",
                   help="an off-policy graph's program: the device's own (default), an accelerator's (no branch "
                        "per step after the warm-up) or the CPU's (a branch per step), e.g. to compare them on a GPU")
    args = p.parse_args()
    branch_free = {"device": None, "branch-free": True, "branch-per-step": False}[args.loop]
    overrides = dict(parse_set(item) for item in args.set)
    device = device_description()
    print(f"loop: {args.loop}\n| task | agents | agent-steps/s | compile s | device |\n|---|---:|---:|---:|---|")
    for task in args.task:
        for agents in args.agents:
            rate, compile_s = measure(task, agents, args.steps, args.repeats, overrides, branch_free)
            print(f"| {task} | {agents} | {rate:,.0f} | {compile_s:.1f} | {device} |", flush=True)


if __name__ == "__main__":
    main()
