"""Where a training step's time goes: XLA's cost analysis and a profile of the compiled chunk.

    python -m benchmarks.breakdown                                  # ddqn + ddpg, 1, 64, 1024 agents
    python -m benchmarks.breakdown --task td3 --agents 64 --steps 100

Per task (``benchmarks/throughput.py``'s) and agent count it prints:

* agent-steps/s of the chunk (``throughput.measure``);
* FLOPs and bytes accessed per agent-step, from XLA's cost analysis of one
  compiled vmapped step that learns (``Train.agent_step``, off-policy; XLA counts a loop body
  once, so the chunk's own analysis is not per step);
* the achieved FLOP rate against the same machine's rates measured in the
  same run: one large float32 matrix product (NumPy) and a vmapped batch of
  small ones shaped like the agents' layers (JAX);
* the share of the profiled CPU time (``jax.profiler`` trace of one chunk
  call; every executed XLA op attributed through its HLO metadata to the named
  scope of the engine's loop it came from): ``learner_update``,
  ``replay_sample``, ``relabel``, ``replay_update`` (the priority tree),
  ``replay_add``, ``act`` (the learner's action + exploration), ``env``
  (step + reward), ``freeze`` (the NaN guard), ``keys``, ``eval``, ``other``
  (loop control, copies).
"""
from __future__ import annotations

import argparse
import collections
import glob
import re
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.profiler import ProfileData

from benchmarks.throughput import TASKS, measure, prepare
from sles_jax.engine import codegen
from sles_jax.engine.config import parse_set
from sles_jax.engine.results import device_description

SCOPES = ("eval", "learner_update", "replay_sample", "relabel", "replay_update", "replay_add", "act", "env",
          "freeze", "keys")  # eval first: its episodes contain act/env ops of their own


def matmul_rate(n: int = 2048, repeats: int = 5) -> float:
    """GFLOP/s of one ``n x n`` float32 matrix product in NumPy, best of ``repeats``."""
    a = np.random.default_rng(0).standard_normal((n, n), dtype=np.float32)
    best = min(_timed(lambda: a @ a) for _ in range(repeats))
    return 2 * n**3 / best / 1e9


def small_matmul_rate(batch: int = 1024, rows: int = 64, inner: int = 64, out: int = 128, repeats: int = 5) -> float:
    """GFLOP/s of ``batch`` vmapped ``rows x inner @ inner x out`` float32 products in JAX (a layer per agent)."""
    x = jnp.ones((batch, rows, inner), jnp.float32)
    w = jnp.ones((batch, inner, out), jnp.float32)
    f = jax.jit(jax.vmap(jnp.matmul)).lower(x, w).compile()
    f(x, w).block_until_ready()
    best = min(_timed(lambda: f(x, w).block_until_ready()) for _ in range(repeats))
    return 2 * batch * rows * inner * out / best / 1e9


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def step_cost(train, carry, hp) -> dict:
    """XLA's cost analysis of one vmapped learning step (global step past warm-up), per agent.

    A program sharded over devices is analysed per device: its share of the agents.  An on-policy or pipelined
    graph has no single step to analyse (``Train.agent_step`` is None): NaN."""
    if train.agent_step is None:
        return {"flops": float("nan"), "bytes": float("nan")}
    leaf = jax.tree.leaves(carry.agents)[0]
    agents = leaf.shape[0] / len(leaf.sharding.device_set)
    cost = train.agent_step.lower(carry.agents, hp, jnp.int32(0)).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return {"flops": cost.get("flops", 0.0) / agents, "bytes": cost.get("bytes accessed", 0.0) / agents}


def parse_hlo(hlo_text: str) -> dict:
    """Instruction name -> (opcode, its own scope or None, operand names, called computation, computation)."""
    table, computation = {}, None
    for line in hlo_text.splitlines():
        head = re.match(r"\s*(?:ENTRY )?%([\w.\-]+) \(.*\{\s*$", line)
        if head:
            computation = head.group(1)
            continue
        m = re.match(r"\s*(?:ROOT )?%([\w.\-]+) = (?:\([^=]*?\)|\S+) ([\w\-]+)\(([^)]*)\)", line)
        if not m:
            continue
        meta = re.search(r'op_name="([^"]*)"', line)
        own = next((s for s in SCOPES if f"/{s}/" in meta.group(1) + "/"), None) if meta else None
        called = re.search(r"calls=%([\w.\-]+)", line)
        table[m.group(1)] = (m.group(2), own, re.findall(r"%([\w.\-]+)", m.group(3)),
                             called.group(1) if called else None, computation)
    return table


def op_scopes(hlo_text: str) -> dict:
    """HLO instruction name -> the named scope (``SCOPES``) it belongs to, or "other".

    An instruction whose metadata names no scope (XLA drops it on some
    rewritten ops) takes the commonest scope inside the computation it calls
    (a fusion's body), else its operands' scope; control flow
    (while, conditional, call) is left out, since its body's ops are events of their own.
    """
    table = parse_hlo(hlo_text)
    inside = collections.defaultdict(collections.Counter)
    for opcode, own, _, _, computation in table.values():
        if own:
            inside[computation][own] += 1
    memo: dict = {}

    def scope(name, depth=0):
        if name in memo or name not in table or depth > 50:
            return memo.get(name)
        opcode, own, operands, called, _ = table[name]
        found = own or (inside[called].most_common(1)[0][0] if inside.get(called) else None)
        for operand in operands if found is None else ():
            found = scope(operand, depth + 1)
            if found:
                break
        memo[name] = found
        return found

    return {name: scope(name) or "other" for name, (opcode, *_) in table.items()
            if opcode not in ("while", "conditional", "call")}


def _timed_lines(plane) -> list:
    """The lines of a profile plane whose events are the executed ops: a GPU's kernels run on its stream
    lines (its "XLA Ops" line repeats them per op); the CPU's ops are its host threads' events."""
    lines = list(plane.lines)
    if "/device:GPU" in plane.name:
        return [line for line in lines if line.name.startswith("Stream")]
    return lines


def profile_shares(chunk, carry, hp) -> tuple[dict, float, dict]:
    """Share of the profiled op time per scope over one chunk call (which consumes ``carry``), that time in
    seconds, and the number of ops (on a GPU: kernels) per scope; the chunk's wall time beyond the op time is
    the runtime's dispatch between ops."""
    scopes = op_scopes(chunk.as_text())
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp)
        jax.block_until_ready(chunk(carry, hp))
        jax.profiler.stop_trace()
        [path] = glob.glob(f"{tmp}/**/*.xplane.pb", recursive=True)
        data = ProfileData.from_file(path)
    total, count, seen = collections.Counter(), collections.Counter(), collections.Counter()
    for plane in data.planes:
        for line in _timed_lines(plane):
            for event in line.events:
                op = dict(event.stats).get("hlo_op")
                seen[(plane.name, line.name, op in scopes)] += 1
                if op in scopes:
                    total[scopes[op]] += event.duration_ns
                    count[scopes[op]] += 1
    if not total:  # a profile laid out otherwise than expected: say what it held
        print("profile: no event named an op of the chunk; planes/lines seen:", dict(seen.most_common(12)))
    whole = sum(total.values()) or 1
    return {s: total[s] / whole for s in (*SCOPES, "other")}, whole / 1e9, count


def profile_ops(fn, *args) -> tuple[float, int]:
    """Seconds of executed ops (on a GPU: kernels) and their number over one call ``fn(*args)``, from the
    profiler (any compiled program: rejax's too)."""
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp)
        jax.block_until_ready(fn(*args))
        jax.profiler.stop_trace()
        [path] = glob.glob(f"{tmp}/**/*.xplane.pb", recursive=True)
        data = ProfileData.from_file(path)
    ns, count = 0, 0
    for plane in data.planes:
        for line in _timed_lines(plane):
            for event in line.events:
                if "hlo_op" in dict(event.stats):
                    ns, count = ns + event.duration_ns, count + 1
    return ns / 1e9, count


def device_rates(n: int = 8192, repeats: int = 5) -> tuple[float, float]:
    """GFLOP/s of an ``n x n`` float32 matrix product and GB/s of an elementwise pass (bytes read + written)
    on JAX's default device, best of ``repeats`` (the card's own rates, beside the NumPy one)."""
    a = jnp.ones((n, n), jnp.float32)
    mm = jax.jit(lambda x: x @ x).lower(a).compile()
    add = jax.jit(lambda x: x + 1.0).lower(a).compile()
    mm(a).block_until_ready(), add(a).block_until_ready()
    t_mm = min(_timed(lambda: mm(a).block_until_ready()) for _ in range(repeats))
    t_add = min(_timed(lambda: add(a).block_until_ready()) for _ in range(repeats))
    return 2 * n**3 / t_mm / 1e9, 2 * a.nbytes / t_add / 1e9


def main() -> None:
    codegen.configure()  # as the engine's command lines run
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", choices=sorted(TASKS), nargs="+", default=["ddqn", "ddpg"])
    p.add_argument("--agents", type=int, nargs="+", default=[1, 64, 1024])
    p.add_argument("--steps", type=int, default=200, help="env steps per chunk")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    args = p.parse_args()
    overrides = dict(parse_set(item) for item in args.set)
    on_gpu = jax.devices()[0].platform == "gpu"
    big, small = matmul_rate(), small_matmul_rate()
    card, bandwidth = device_rates() if on_gpu else (big, 0.0)
    print(f"device: {device_description()}; large matmul (NumPy, 2048^2 float32) {big:.0f} GFLOP/s; "
          f"vmapped small matmuls (JAX, 1024 x 64x64 @ 64x128) {small:.0f} GFLOP/s"
          + (f"; on the card: 8192^2 float32 matmul {card:.0f} GFLOP/s, elementwise {bandwidth:.0f} GB/s"
             if on_gpu else "") + "\n")
    columns = (*SCOPES, "other")
    print("| task | agents | agent-steps/s | MFLOP / agent-step | kB / agent-step | GFLOP/s | of large matmul | "
          "GB/s | op us / agent-step | ops / step | "
          + " | ".join(columns) + " |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|" + "---:|" * len(columns))
    for task in args.task:
        for agents in args.agents:
            rate, _ = measure(task, agents, args.steps, args.repeats, overrides)
            train, chunk, carry, hp, _ = prepare(task, agents, args.steps, overrides)
            cost = step_cost(train, carry, hp)
            carry, m = chunk(carry, hp)  # warm
            jax.block_until_ready(m)
            shares, op_s, ops = profile_shares(chunk, carry, hp)
            gflops = cost["flops"] * rate / 1e9
            print(f"| {task} | {agents} | {rate:,.0f} | {cost['flops'] / 1e6:.2f} | {cost['bytes'] / 1e3:.0f} | "
                  f"{gflops:.1f} | {gflops / card:.0%} | {cost['bytes'] * rate / 1e9:.1f} | "
                  f"{op_s / (agents * args.steps) * 1e6:.2f} | {sum(ops.values()) / args.steps:.0f} | "
                  + " | ".join(f"{shares[c]:.0%}" for c in columns) + " |",
                  flush=True)
            if on_gpu:
                print(f"|   kernels per step by scope: " + ", ".join(f"{c} {ops[c] / args.steps:.0f}"
                                                                    for c in columns if ops[c]) + " |", flush=True)


if __name__ == "__main__":
    main()
