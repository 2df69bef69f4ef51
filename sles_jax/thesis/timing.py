"""Training time per method and batch size (thesis fig. 3.5), each training program timed in a graph of its own.

Agents that share a graph pay the same per step (under ``vmap`` every branch
runs for every agent), so a sweep's wall time cannot tell methods apart.  Here
each distinct program -- learner family (DQN and DDQN are one program: the
double-Q switch is data and both targets are computed) x memory program (EXPR;
PPROP; HER and HERGD are one program: goal inputs and relabelling;
HERGD(PPROP)) x batch size -- is compiled for one agent (the thesis trained one
at a time) and timed over whole chunks of ``eval_every`` training episodes
(each with its greedy test), after the warm-up.  The timed repeats run in
interleaved rounds, every program once per round, so a change in the machine's
load falls on all programs alike.  The rounds run in ``sessions`` processes one
after another, each with its own memory layout and clock state, which are then
part of the spread (two invocations' intervals of one ratio were disjoint when
the repeats of one process were the units: 1.41x [1.28, 1.55] and 1.81x [1.66,
1.97], on a CPU, whose compilation is deterministic; issue 45), and the claims
take a session's mean as the unit (``measures``).  The first session of a
:func:`run` traces its programs and compiles them side by side, in the invoking
command line's device mode (``codegen.configure``), and hands each case's
executable and initial state, as soon as that case is compiled, to the later
sessions (``jax.experimental.serialize_executable``; :func:`programs_folder`):
they load them instead of tracing and compiling again (on an H200 at 49dd9ea,
before the initial states left the tracing thread, the thesis's 52 cases, one
program each, traced in 284 s with their compiling beside, and loaded in 8 s;
each session's warm-up and timed rounds took about 70 s). A case
is one program: on an accelerator the one a sweep runs after the warm-up
(``Train.after_warmup``), which runs the warm-up chunks too -- learning from
the first step on the memory as it fills, which changes what the untimed chunks
learn, not what a timed chunk costs (its shapes and kernels are the same
whatever the data) -- so that no case compiles the warm-up's program only to
run it once or twice. ``timing.csv`` is rewritten after every round; a rerun
keeps the finished rounds and sessions and, with the compilation cache on, the
cases saved so far.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np
from jax.experimental import serialize_executable
from tqdm import tqdm

import algorithms
import envs_mjx
import sles_jax
from sles_jax.engine import codegen, results
from sles_jax.engine.config import Config, group_configs, stack_hparams
from sles_jax.engine.train import make_train
from sles_jax.thesis.plots import subplots, wrap

MEMORIES = {"expr": {"replay": "expr", "hindsight": "none"}, "pprop": {"replay": "pprop", "hindsight": "none"},
            "her": {"replay": "expr", "hindsight": "her"}, "hergd_pprop": {"replay": "pprop", "hindsight": "hergd"}}
FAMILY_ALGORITHM = {"dqn": "ddqn", "ddpg": "ddpg"}
# thesis method -> (family, memory program) it runs
PROGRAM_OF = {"EXPR": "expr", "PPROP": "pprop", "HER": "her", "HERGD": "her", "HERGD(PPROP)": "hergd_pprop"}


def cases(env: str, base: dict, families, memories, batches) -> list[dict]:
    """The programs to time: one per (family, memory program, batch size) on ``base`` (a config dict)."""
    return [{"env": env, "family": f, "memory": m, "batch_size": b, "base": base}
            for f in families for m in memories for b in batches]


def chunk_episodes(case: dict) -> int:
    """Episodes per timed chunk: whole test periods (``eval_every``), at least about 1 000 steps."""
    every = case["base"].get("eval_every", 1)
    return every * max(1, -(-1000 // (every * case["base"]["steps_per_episode"])))


def warmup_chunks(case: dict) -> int:
    """Chunks run before timing: past the warm-up steps, plus one for the compiled chunk's first call."""
    chunk_eps = chunk_episodes(case)
    return -(-case["base"].get("warmup_steps", 128) // (chunk_eps * case["base"]["steps_per_episode"])) + 1


def _config(case: dict, repeats: int) -> Config:
    """The one agent a case trains: its warm-up chunks and then one timed chunk per repeat."""
    chunk = chunk_episodes(case)
    return Config(**{**case["base"], "env": case["env"], "algorithm": FAMILY_ALGORITHM[case["family"]],
                     **MEMORIES[case["memory"]], "batch_size": case["batch_size"], "max_batch": case["batch_size"],
                     "episodes": chunk * (warmup_chunks(case) + repeats), "chunk_episodes": chunk, "seed": 0})


def _graph_name(case: dict) -> str:
    return f"{case['env']}-{case['base']['reward']}/{case['family']}/{case['memory']}/{case['batch_size']}"


def _read(run_dir: Path) -> list[dict]:
    """The timed rows so far (rows of a run before sessions count as session 0)."""
    rows = results.read_csv(run_dir / "timing.csv") if (run_dir / "timing.csv").is_file() else []
    return [{**r, "session": int(r.get("session") or 0), "repeat": int(r["repeat"])} for r in rows]


def run(run_dir: Path, todo: list[dict], repeats: int, progress: bool = True, sessions: int = 1) -> list[dict]:
    """Time every case ``repeats`` times in each of ``sessions`` processes (one after another) into
    ``run_dir/timing.csv``: a new run directory, or one to finish."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        run_dir.mkdir(parents=True, exist_ok=True)
        groups = [group_configs([_config(c, repeats)])[0] for c in todo]  # one graph per case, one agent each
        results.write_json(run_dir / "config.json", {
            "grid": "timing", "task": "timing", "device": results.device_description(), "versions": results.versions(),
            "cases": [{k: v for k, v in c.items()} for c in todo], "repeats": repeats, "sessions": sessions,
            "agents": [configs[0].to_dict() for _, _, configs in groups],
            "graphs": [{"static": vars(static), "agents": [i]} for i, (static, _, _) in enumerate(groups)]})
    elif (run_dir / "summary.csv").is_file() and {r["session"] for r in _read(run_dir)} >= set(range(sessions)):
        return _read(run_dir)
    # A session compiles its programs afresh (on the CPU an executable loaded from JAX's compilation cache
    # serializes without its code) in the invoking command line's device mode, which XLA_FLAGS carry.
    env = {**os.environ, codegen.CACHE_ENV: codegen.CACHE_OFF[0]}
    cache = jax.config.jax_compilation_cache_dir  # the invoking command line's (None: turned off)
    with tempfile.TemporaryDirectory(prefix="sles-timing-") as scratch:
        programs = Path(scratch) if cache is None else programs_folder(Path(cache), run_dir)
        programs.mkdir(parents=True, exist_ok=True)
        for session in range(sessions):
            command = [sys.executable, "-m", "sles_jax.thesis.timing", str(run_dir), "--session", str(session),
                       "--repeats", str(repeats), "--programs", str(programs)] + ([] if progress else ["--no-progress"])
            if subprocess.run(command, env=env).returncode != 0:
                raise RuntimeError(f"timing session {session} of {str(run_dir)!r} failed: rerun to continue it")
        shutil.rmtree(programs, ignore_errors=True)
    rows = _read(run_dir)
    results.write_csv(run_dir / "summary.csv", rows)  # its presence marks the run complete
    return rows


def programs_folder(cache: Path, run_dir: Path) -> Path:
    """Where a run's sessions share their programs, in the compilation cache so that a rerun of an interrupted
    run finds them: named by what the programs are built from (the run's config, this code, the JAX versions,
    the device and XLA_FLAGS), so a change to any of them builds afresh."""
    key = hashlib.sha256((run_dir / "config.json").read_bytes())
    for package in (sles_jax, algorithms, envs_mjx):
        for path in sorted(Path(package.__file__).parent.rglob("*.py")):
            key.update(path.read_bytes())
    key.update(repr((results.versions(), results.device_description(), os.environ.get("XLA_FLAGS", ""))).encode())
    return cache / "sles-timing" / key.hexdigest()[:32]


class Program(NamedTuple):
    """A case's compiled program, which runs every chunk of the case (:func:`timed_program`), and the state it
    starts from."""

    case: dict
    chunk: object
    carry: object
    hp: object


def timed_program(train):
    """The one program a case's chunks run: the accelerator's program after the warm-up where the graph has one
    (the warm-up chunks too: module docstring), else the graph's only chunk."""
    return train.chunk if train.after_warmup is None else train.after_warmup


class Phases(dict):
    """A session's seconds by phase, each printed as it ends: a session cut short still says where it was."""

    def __init__(self, session: int):
        super().__init__()
        self.session = session

    def __setitem__(self, phase: str, seconds: float):
        super().__setitem__(phase, seconds)
        print(f"timing session {self.session}: {phase} in {seconds:.0f} s", file=sys.stderr, flush=True)


def build(todo: dict[int, dict], repeats: int, phases: dict, progress: bool = True,
          folder: Path | None = None) -> dict[int, Program]:
    """The cases ``todo`` (by index) traced one after another on their initial states' shapes, each compiled on a
    pool thread as soon as it is traced and its initial state made there after the compile (a program of its
    own), side by side with the tracing of the next (XLA compiles without holding the interpreter),
    and written to ``folder`` (:func:`save`) as soon as it is compiled, so that a session cut short leaves what it
    finished; ``phases`` gets the seconds of the tracing and of the compiling left after it."""

    def compiled(i, case, init, hp, keys, lowered):
        program = Program(case, lowered.compile(), init(hp, keys), hp)
        if folder is not None:
            save(folder, i, program)
        return program

    jobs, start = {}, time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, min(len(todo), codegen.usable_cores()))) as pool:
        for i, case in tqdm(todo.items(), desc="tracing timed graphs (each compiled once traced)",
                            disable=not progress, file=sys.stderr):
            [(static, _, configs)] = group_configs([_config(case, repeats)])
            train = make_train(static)
            hp = jax.device_put(stack_hparams(configs))
            keys = jax.vmap(jax.random.PRNGKey)(hp.seed)
            # traced on the initial state's shapes: its own program compiles and runs beside, not here
            lowered = timed_program(train).lower(jax.eval_shape(train.init, hp, keys), hp)
            jobs[i] = pool.submit(compiled, i, case, train.init, hp, keys, lowered)
        phases["traced"], start = time.perf_counter() - start, time.perf_counter()
        out = {i: job.result() for i, job in jobs.items()}
    phases["compiled" + (" and saved" if folder is not None else "") + " after that"] = time.perf_counter() - start
    return out


def save(folder: Path, index: int, program: Program) -> None:
    """Case ``index``'s executable and initial state written to ``folder`` (whole or not at all); nothing where
    this backend cannot serialize its executables (the later sessions then build their own)."""
    try:
        blob = (program.case, serialize_executable.serialize(program.chunk), jax.device_get((program.carry, program.hp)))
    except (ValueError, NotImplementedError, jax.errors.JaxRuntimeError):
        return
    partial = folder / f"case-{index}.pkl.partial"
    with open(partial, "wb") as f:
        pickle.dump(blob, f, protocol=pickle.HIGHEST_PROTOCOL)
    partial.replace(folder / f"case-{index}.pkl")


def load(folder: Path, todo: list[dict]) -> dict[int, Program]:
    """The cases of ``todo`` that :func:`save` wrote to ``folder``, by index, loaded onto this process's first
    device, side by side (XLA loads an executable without holding the interpreter)."""
    device = jax.devices()[:1]

    def loaded(i):
        path = folder / f"case-{i}.pkl"
        if not path.is_file():
            return None
        with open(path, "rb") as f:
            case, executable, state = pickle.load(f)  # an earlier session of this run's (programs_folder)
        if case != todo[i]:
            return None
        chunk = serialize_executable.deserialize_and_load(*executable, execution_devices=device)
        return Program(case, chunk, *jax.device_put(state, device[0]))

    with ThreadPoolExecutor(max_workers=max(1, min(len(todo), codegen.usable_cores()))) as pool:
        return {i: p for i, p in enumerate(pool.map(loaded, range(len(todo)))) if p is not None}


def time_session(run_dir: Path, session: int, repeats: int, progress: bool = True,
                 programs: Path | None = None) -> None:
    """One session (this process): the config's cases loaded from ``programs`` (a folder an earlier session of
    this run saved them to), the others built here and saved there, then the rounds it lacks, each appended to
    ``timing.csv`` as it ends."""
    run_dir = Path(run_dir)
    todo = [{**c, "base": {k: tuple(v) if isinstance(v, list) else v for k, v in c["base"].items()}}
            for c in results.read_config(run_dir)["cases"]]  # JSON gave the tuples back as lists
    done = _read(run_dir)
    mine = [r for r in done if r["session"] == session]
    rounds_done = min([sum(r["graph"] == _graph_name(c) for r in mine) for c in todo] or [0])
    rows = [r for r in done if r["session"] != session or r["repeat"] < rounds_done]
    if rounds_done >= repeats:
        return
    phases, start = Phases(session), time.perf_counter()
    folder = None if programs is None else Path(programs)
    built = {} if folder is None else load(folder, todo)
    if built:
        phases[f"loaded {len(built)}"] = time.perf_counter() - start  # cases
    if len(built) < len(todo):
        built.update(build({i: c for i, c in enumerate(todo) if i not in built}, repeats, phases, progress, folder))
    start, graphs = time.perf_counter(), []
    for p in (built[i] for i in range(len(todo))):
        carry = p.carry
        for _ in range(warmup_chunks(p.case) + rounds_done):  # past the warm-up (and the rounds already timed)
            carry, m = p.chunk(carry, p.hp)
        jax.block_until_ready(m)
        graphs.append([p.case, p.chunk, carry, p.hp, chunk_episodes(p.case)])
    phases["warmed up"], start = time.perf_counter() - start, time.perf_counter()
    device = results.device_description()
    for r in tqdm(range(rounds_done, repeats), desc=f"timing rounds, session {session}", disable=not progress,
                  file=sys.stderr):
        for g in graphs:
            case, chunk, carry, hp, chunk_eps = g
            t0 = time.perf_counter()
            carry, m = chunk(carry, hp)
            jax.block_until_ready(m)
            g[2] = carry
            rows.append({"graph": _graph_name(case), "env": case["env"], "reward": case["base"]["reward"],
                         "family": case["family"],
                         "memory": case["memory"], "batch_size": case["batch_size"], "session": session,
                         "repeat": r, "seconds_per_episode": (time.perf_counter() - t0) / chunk_eps,
                         "device": device})
        results.write_csv(run_dir / "timing.csv", rows)
    phases[f"{repeats - rounds_done} round(s) timed"] = time.perf_counter() - start
    print(f"timing session {session}: {len(todo)} graphs " + ", ".join(f"{k} in {v:.0f} s" for k, v in phases.items()),
          file=sys.stderr, flush=True)  # where a session's time goes (a GPU's: issue 44)


def seconds_per_episode(rows: list[dict], env: str, reward: str) -> dict[tuple, np.ndarray]:
    """``{(family, memory program, batch size): seconds per episode of each repeat}`` of one environment and
    reward."""
    out: dict[tuple, list[float]] = {}
    for r in rows:
        if r["env"] == env and r["reward"] == reward:
            out.setdefault((r["family"], r["memory"], int(r["batch_size"])), []).append(float(r["seconds_per_episode"]))
    return {k: np.array(v) for k, v in out.items()}


def draw_fig_3_5(path: Path, rows: list[dict], protocol_rows: list[dict] | None, title: str) -> Path:
    """Fig. 3.5: seconds per training episode per thesis method and batch size (mean and std over timed
    repeats) and, from the protocol's ``protocol.csv``, the training time per attempt (episodes used x that)."""
    per = seconds_per_episode(rows, "bitflip", "nonshaped")
    batches = sorted({k[2] for k in per})
    methods = [f"{a}, {m}" for a in ("DQN", "DDQN", "DDPG") for m in PROGRAM_OF]
    panels = 2 if protocol_rows else 1
    fig, axes = subplots(panels, 1, figsize=(11, 3.4 * panels), squeeze=False, layout="constrained")
    width = 0.8 / len(batches)
    x = np.arange(len(methods))
    for j, b in enumerate(batches):
        offset = (j - (len(batches) - 1) / 2) * width
        times = [per.get(("ddpg" if m.startswith("DDPG") else "dqn", PROGRAM_OF[m.split(", ")[1]], b)) for m in methods]
        mean = [t.mean() * 1e3 if t is not None else np.nan for t in times]
        std = [t.std() * 1e3 if t is not None else 0 for t in times]
        axes[0][0].bar(x + offset, mean, width, yerr=std, label=f"batch {b}")
        if protocol_rows:
            attempt = []
            for m, t in zip(methods, times):
                row = next((r for r in protocol_rows if r["method"] == m and int(r["batch_size"]) == b), None)
                attempt.append(float(row["episodes_per_attempt"]) * t.mean() if row and t is not None else np.nan)
            axes[1][0].bar(x + offset, attempt, width, label=f"batch {b}")
    axes[0][0].set_ylabel("ms per training episode\n(200 flips + greedy test)")
    axes[0][0].set_title(wrap(f"{title}: cost of each program, one agent in a graph of its own (bars: mean, "
                              "whiskers: +- 1 std over timed repeats)", 11, 9), fontsize=9)
    if protocol_rows:
        axes[1][0].set_ylabel("training time per attempt (s)")
        axes[1][0].set_title("average training time per attempt = episodes used (until solved, at most the "
                             "budget) x ms per episode above", fontsize=9)
    for ax in axes[:, 0]:
        ax.set_xticks(x, methods, rotation=30, ha="right", fontsize=8)
        ax.set_xlabel("method (DQN and DDQN, HER and HERGD run the same program)")
        ax.legend(fontsize=8, ncols=len(batches))
        ax.grid(axis="y", alpha=0.3)
    fig.savefig(path, dpi=110)
    return path


def main(argv=None) -> int:
    """``python -m sles_jax.thesis.timing RUN_DIR --session S --repeats R``: one timing session (``run``
    starts each in a process of its own)."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("run_dir")
    parser.add_argument("--session", type=int, required=True)
    parser.add_argument("--repeats", type=int, required=True)
    parser.add_argument("--programs", help="a folder the first session saves its compiled programs to, the rest load")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    inherited = codegen.DETERMINISTIC_FLAG in os.environ.get("XLA_FLAGS", "").split()  # the invoking process's
    codegen.configure(deterministic=inherited)  # device mode (run); its programs are its own or loaded:
    jax.config.update("jax_enable_compilation_cache", False)  # none from JAX's cache (run)
    time_session(Path(args.run_dir), args.session, args.repeats, not args.no_progress, args.programs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
