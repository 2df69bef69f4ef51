"""What the compiled training chunk does on every environment step, counted from its HLO (issue 44).

    python benchmarks/hlo_census.py                           # every learner family, 1 and 64 agents
    python benchmarks/hlo_census.py --family ppo td3 --agents 1 --steps 64

For each family (``dqn``, ``ddqn``, ``ddpg``, ``td3``, ``sac`` -- off-policy; ``ppo``, ``a2c`` -- on-policy)
the chunk is compiled as ``benchmarks/throughput.py`` compiles it (learning from the first step, no test inside
the timed chunk), as an accelerator's program (``make_train``'s ``branch_free``; the CPU's own keeps a branch
per off-policy step), on whatever backend JAX runs, and its optimised HLO (``compiled.as_text()``) is read: the
per-step loop is the ``while`` whose known trip count is the episode's ``--steps`` (an off-policy learner's
over ``Train.cycle`` steps an iteration, counts per step: the families here learn every step, and with
``train_every`` k > 1 an iteration's act-only steps would be a loop of their own, counted once; an on-policy
learner's: its block's, gcd(steps, rollout_steps)); inside its body (and every computation it calls, nested
loops and branches included) the script counts

* ``conditional``: a ``lax.cond`` / ``lax.switch`` kept as a branch (on a GPU, XLA copies each predicate to the
  host and waits for it: the host cannot run ahead);
* ``param copies``: ``copy`` instructions (outside fusions) whose array has the shape of one of the learner's
  parameter leaves (a cond's pass-through branch forces these; another array of that shape, a layer's
  activations of one agent say, counts too);
* ``scatter``: scatter instructions, inside fusions too;
* ``fusion``: fused kernels, the launches of a GPU step;
* ``while``: nested loops.

It prints a Markdown table, one row per family and agent count, with the device.  ``tests/test_hlo_census.py``
holds the CPU counts to a ceiling, so a change that adds a branch or a copy to the step is caught without a GPU.

``--by-scope`` adds a table of the step's fusions by the part of the step each comes from (the engine's named
scopes, ``benchmarks/breakdown.py``'s ``SCOPES``: ``learner_update``, ``replay_sample``, ``act``, ...).
``--stage NAME`` counts the graphs of a stage of ``reproduce --scale thesis`` instead (8 agents each, as the
accelerator compiles them after the warm-up): there every agent runs every memory's and exploration's program
under ``vmap``, and a graph of a few hundred agents is bound by its step's launches, not its work (the
pendulum's 160 agents: about 1.0 ms a step on an H100, about as long at 40), so these counts say where to cut.
"""
from __future__ import annotations

import argparse
import math
import re
import sys
from collections import Counter
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks/ is a package of the root
from algorithms.replay import Transition  # noqa: E402
from benchmarks.breakdown import SCOPES, op_scopes  # noqa: E402
from benchmarks.throughput import prepare  # noqa: E402

FAMILIES = {  # family -> (throughput.py's task, its overrides)
    "dqn": ("ddqn", {"algorithm": "dqn"}),
    "ddqn": ("ddqn", {}),
    "ddpg": ("ddpg", {}),
    "td3": ("td3", {}),
    "sac": ("ddpg", {"algorithm": "sac", "exploration": "none"}),
    "ppo": ("ppo", {}),
    "a2c": ("ppo", {"algorithm": "a2c", "rollout_steps": 16}),  # T dividing the episode (its 5 would not 64)
}
KINDS = ("conditional", "param copies", "scatter", "fusion", "while")
HEADER = re.compile(r"^(?:ENTRY )?%?([\w.\-]+) \(.*\{$")
CALLED = re.compile(r"(?:calls|to_apply|body|condition|true_computation|false_computation)=%?([\w.\-]+)")
BRANCHES = re.compile(r"branch_computations=\{([^}]*)\}")
TRIP = re.compile(r'"known_trip_count":\{"n":"(\d+)"\}')
SHAPE = re.compile(r"^[a-z]\w*\[([\d,]*)\]")


def computations(text: str) -> tuple[dict[str, list[str]], str]:
    """The HLO module's computations (name -> its instruction lines) and the name of its entry."""
    out, name, entry = {}, None, None
    for line in text.splitlines():
        header = HEADER.match(line)
        if header:
            name = header[1]
            out[name] = []
            entry = name if line.startswith("ENTRY") else entry
        elif line.startswith("}"):
            name = None
        elif name is not None and "=" in line:
            out[name].append(line.strip())
    return out, entry


def instruction(line: str) -> tuple[str, str]:
    """``(result shape, opcode)`` of an instruction line (``ROOT %x = f32[2]{0} add(...)``)."""
    rhs = line.split("=", 1)[1].lstrip()
    if rhs.startswith("("):  # a tuple shape: skip its balanced parentheses
        depth = 0
        for i, ch in enumerate(rhs):
            depth += ch == "("
            depth -= ch == ")"
            if depth == 0:
                break
        shape, rest = rhs[:i + 1], rhs[i + 1:].lstrip()
    else:
        shape, _, rest = rhs.partition(" ")
    return shape, rest.split("(", 1)[0]


def callees(line: str) -> list[str]:
    names = CALLED.findall(line)
    for group in BRANCHES.findall(line):
        names += [n.strip().lstrip("%") for n in group.split(",") if n.strip()]
    return names


def step_bodies(comps: dict, entry: str, steps: int) -> list[str]:
    """The bodies of the ``while`` loops that run ``steps`` times outside any conditional branch: the chunk's
    per-step training loop (the tests' greedy episodes, as long, run inside the branch of a test episode)."""
    bodies, seen, todo = [], set(), [entry]
    while todo:
        name = todo.pop()
        if name in seen or name not in comps:
            continue
        seen.add(name)
        for line in comps[name]:
            op, trip = instruction(line)[1], TRIP.search(line)
            if op == "while" and trip and int(trip[1]) == steps:
                bodies.append(re.search(r"body=%?([\w.\-]+)", line)[1])
            elif op not in ("conditional", "fusion"):
                todo += callees(line)
    return bodies


def dims(shape: str) -> tuple | None:
    match = SHAPE.match(shape)
    return None if match is None else tuple(int(d) for d in match[1].split(",") if d)


def census(text: str, steps: int, param_shapes, per_iteration: int = 1) -> Counter:
    """Counts of :data:`KINDS` per environment step in the step loop's body of an HLO module's text (every
    computation it reaches; a fusion's own computation is read for its scatters only): the body's counts over
    the ``per_iteration`` steps an iteration takes (an off-policy learning block's cycle: ``Train.cycle``); and,
    under ``"scope:NAME"``, its fusions by the named scope they come from (``breakdown.op_scopes``; ``other``
    where none)."""
    scope_of = op_scopes(text)
    comps, entry = computations(text)
    bodies = step_bodies(comps, entry, steps)
    if not bodies:
        raise ValueError(f"no while loop with a known trip count of {steps} in the module")
    params = {tuple(s) for s in param_shapes}
    count, seen, todo = Counter(loops=len(bodies)), set(), [(b, False) for b in bodies]
    while todo:
        name, fused = todo.pop()
        if (name, fused) in seen or name not in comps:
            continue
        seen.add((name, fused))
        for line in comps[name]:
            shape, op = instruction(line)
            if op == "scatter":
                count["scatter"] += 1
            if not fused:
                if op in ("conditional", "fusion", "while"):
                    count[op] += 1
                if op == "fusion":
                    count["scope:" + scope_of.get(line.split("=", 1)[0].split()[-1].lstrip("%"), "other")] += 1
                if op == "copy" and dims(shape) in params:
                    count["param copies"] += 1
            todo += [(c, fused or op == "fusion") for c in callees(line)]
    return Counter({k: v if k == "loops" else v / per_iteration for k, v in count.items()})


def compiled_chunk(family: str, agents: int, steps: int):
    """``(HLO text, the learner's parameter shapes with the agent axis, the step loop's trip count, steps per
    iteration)`` of a family's compiled chunk: the episode's steps, ``Train.cycle`` at a time (TD3's shared
    delay: 2), or an on-policy learner's blocks of gcd(steps, T) steps (``engine/on_policy.py``; T read off its
    rollout buffer, ``[agents, T, actors, ...]``)."""
    task, overrides = FAMILIES[family]
    train, chunk, carry, _, _ = prepare(task, agents, steps, overrides, branch_free=True)
    shapes = [np.shape(x) for x in jax.tree.leaves(carry.agents.learner.params)]
    replay = carry.agents.replay
    if isinstance(replay, Transition):
        return chunk.as_text(), shapes, math.gcd(steps, jax.tree.leaves(replay)[0].shape[1]), 1
    return chunk.as_text(), shapes, steps // train.cycle, train.cycle


def stage_graphs(stage: str, agents: int = 8):
    """``(name, HLO text, parameter shapes, trip count, steps per iteration)`` of each graph of ``reproduce
    --scale thesis``'s ``stage``, for its first ``agents`` agents, compiled as an accelerator runs it after the
    warm-up."""
    from sles_jax.engine import runner
    from sles_jax.engine.config import ConfigError, stack_hparams
    from sles_jax.engine.placement import Placement
    from sles_jax.engine.train import make_train
    from sles_jax.thesis import reproduce, timing

    found = [s for s in reproduce.stages("thesis") if s.name == stage]
    if not found or found[0].timing_cases or found[0].grid.task == "ou_study":
        raise ConfigError(f"invalid stage {stage!r}: allowed are the thesis scale's grid stages ("
                          + ", ".join(s.name for s in reproduce.stages("thesis")
                                      if not s.timing_cases and s.grid.task != "ou_study") + ")")
    out = []
    for static, _, configs in reproduce._expand(found[0]):
        placement = Placement(graphs=[min(agents, len(configs))])
        graph = runner.prepare(0, static, list(range(len(configs[:agents]))), configs[:agents], placement)
        train = make_train(static, placement.mesh, branch_free=True)
        hp = placement.abstract(stack_hparams(graph.configs))
        program = timing.timed_program(train)  # the accelerator's program after the warm-up, where there is one
        shapes = [x.shape for x in jax.tree.leaves(graph.abstract_carry.agents.learner.params)]
        name = f"{stage}: {static.learner.__name__.split('.')[-1]}, {len(configs)} agents, batch <= {static.max_batch}"
        out.append((name, program.lower(graph.abstract_carry, hp).compile().as_text(), shapes,
                    static.steps_per_episode // train.cycle, train.cycle))
    return out


def main(argv=None) -> None:
    from sles_jax.engine import codegen
    from sles_jax.engine.results import device_description

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--family", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    p.add_argument("--agents", nargs="+", type=int, default=[1, 64])
    p.add_argument("--steps", type=int, default=64, help="steps per episode: the per-step loop's trip count")
    p.add_argument("--by-scope", action="store_true", help="also the step's fusions by the part of the step")
    p.add_argument("--stage", help="the graphs of this stage of `reproduce --scale thesis` (8 agents each)")
    args = p.parse_args(argv)
    codegen.configure()
    if args.stage:
        from sles_jax.engine.config import ConfigError
        try:
            rows = [(name, census(text, trip, shapes, per)) for name, text, shapes, trip, per in stage_graphs(args.stage)]
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            raise SystemExit(2) from None
        print(f"device: {device_description()}; per-step loop body of each graph's compiled chunk after the warm-up")
    else:
        print(f"device: {device_description()}; per-step loop body of the compiled chunk, {args.steps} steps an episode")
        rows = []
        for family in args.family:
            for agents in args.agents:
                text, shapes, trip, per = compiled_chunk(family, agents, args.steps)
                rows.append((f"{family} | {agents}", census(text, trip, shapes, per)))
    print(("| graph | " if args.stage else "| family | agents | ") + " | ".join(KINDS) + " |")
    print(("|---|" if args.stage else "|---|---:|") + "---:|" * len(KINDS))
    for name, count in rows:
        print(f"| {name} | " + " | ".join(f"{count[k]:g}" for k in KINDS) + " |", flush=True)
    if args.by_scope:
        scopes = (*SCOPES, "other")
        print("\nfusions per step by the part of the step they come from\n")
        print("| " + ("graph" if args.stage else "family | agents") + " | " + " | ".join(scopes) + " |")
        print(("|---|" if args.stage else "|---|---:|") + "---:|" * len(scopes))
        for name, count in rows:
            print(f"| {name} | " + " | ".join(f"{count['scope:' + k]:g}" for k in scopes) + " |", flush=True)


if __name__ == "__main__":
    main()
