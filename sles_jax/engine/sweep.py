"""Running a sweep: ``run_sweep(grid)`` and ``resume_sweep(run_dir)``.

Expands a grid into agents, splits them into graphs by their static config
(one compilation each; a grid that varies only dynamic fields compiles once),
checks the memory they need, trains every graph with its agents vmapped and
sharded over all devices, checkpoints as it goes and when interrupted
(``--resume RUN_DIR`` continues after a crash or a Ctrl-C), logs each chunk's
metrics (``sles_jax.engine.progress``) and writes the run directory
(``sles_jax.engine.results``).
"""
from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import jax
import numpy as np
from jax.experimental import multihost_utils
from tqdm import tqdm

import algorithms
from sles_jax.engine import codegen, distributed, footprint, memory, presets, results, runner, tasks, warm
from sles_jax.engine.checkpoint import Checkpoints, Resume, load_partial, partial_path, save_partial
from sles_jax.engine.config import ConfigError, group_configs, learner_defaults, show, static_of
from sles_jax.engine.progress import ProgressLog, sinks, tensorboard_writer_class, wandb_module
from sles_jax.engine.grid import Grid, expand, varied_fields
from sles_jax.engine.interrupt import Interrupted, Interrupts
from sles_jax.engine.placement import Placement, stages_for
from sles_jax.engine.fuse import TRACE_COUNT

CURVE_FILL = {np.dtype(np.float32): np.nan, np.dtype(np.int32): -1, np.dtype(np.bool_): False}
CHECKPOINT_EVERY_S = 300.0


@dataclass
class SweepResult:
    run_dir: Path
    configs: list  # resolved Config per agent
    summary: list  # one dict per agent, as in summary.csv
    curves: dict  # name -> array with a leading agent axis, as in curves.npz
    compile_count: int


def pad_stack(parts: list[tuple[list, dict]], n_agents: int) -> dict:
    """Curves of all graphs ``[(agent indices, curves)]`` in one array per name, padded where lengths differ."""
    out = {}
    for k, first in parts[0][1].items():
        shape = tuple(max(c[k].shape[d] for _, c in parts) for d in range(1, first.ndim))
        arr = np.full((n_agents,) + shape, CURVE_FILL[first.dtype], first.dtype)
        for indices, c in parts:
            arr[(np.asarray(indices),) + tuple(slice(0, s) for s in c[k].shape[1:])] = c[k]
        out[k] = arr
    return out


def agent_summary(curves: dict, i: int, episodes: int) -> dict:
    """Final metrics of agent ``i`` (which ran ``episodes`` episodes) from its curves (evaluation = greedy)."""
    valid = curves["eval_episode"][i] > 0
    returns = np.nanmean(curves["eval_return"][i][valid], axis=-1)
    solved_all = curves["eval_solved"][i][valid].all(axis=-1)
    first = int(np.argmax(solved_all)) if solved_all.any() else None
    steps = curves["eval_steps_to_success"][i][valid]
    return {
        "final_return": float(returns[-1]),
        "best_return": float(returns.max()),
        "final_solved": float(curves["eval_solved"][i][valid][-1].mean()),
        "solved_episode": "" if first is None else int(curves["eval_episode"][i][valid][first]),
        "flips_to_solve": "" if first is None else float(steps[first].mean()),
        "train_return": float(curves["train_return"][i][episodes - 1]),
        "loss": float(curves["loss"][i][episodes - 1]),
        "replay_held_peak": int(curves["replay_held"][i][:episodes].max()),  # an adaptive memory's largest
        "status": "diverged" if curves["diverged_at"][i] >= 0 else "ok",
        "diverged_step": int(curves["diverged_at"][i]) if curves["diverged_at"][i] >= 0 else "",
    }


def run_sweep(grid: Grid, *, out: str | Path | None = None, seeds: int | None = None,
              overrides: dict | None = None, progress: bool = True, root: str | Path = "runs",
              checkpoint_every: float | None = CHECKPOINT_EVERY_S, tensorboard: bool = False,
              wandb: str | None = None, fuse: bool | None = None, deterministic: bool | None = None,
              slice_: tuple[int, int] | None = None, init_from: str | Path | None = None) -> SweepResult:
    """Run every agent of ``grid`` and write its run directory; returns what was written.

    The grid's graphs (one per static config) run as one compiled executable (``engine/fuse.py``) when
    they fit the device together and fusing pays there (``fuse=None``: :func:`fuse_by_default`);
    ``fuse=True`` / ``False`` asks for it or against it.  ``deterministic=False`` lets a GPU use its faster,
    nondeterministic scatters and reductions (``engine/codegen.py``; None: as configured, by default
    deterministic).
    ``checkpoint_every``: seconds between checkpoints (0: after every chunk, None: only when interrupted).
    ``tensorboard``: also write the live progress as TensorBoard event files (``sles_jax.engine.progress``).
    ``wandb``: a W&B project to log the live progress to as well, a run per series (offline without network).
    ``slice_=(i, n)``: only the i-th of n balanced ranges of the grid's agents (:func:`slice_of`; a job
    array's task), recorded in ``config.json`` for ``python -m sles_jax.merge``.
    ``init_from``: a finished run directory whose trained networks start the agents (``engine/warm.py``).
    """
    codegen.configure(deterministic)  # before anything starts JAX (a program's own setup is kept)
    if out is not None and not str(out).strip():
        raise ConfigError(f"invalid output directory {str(out)!r}: must be a directory path")
    if tensorboard:
        tensorboard_writer_class()  # refuse before anything is written if tensorboardX is missing
    if wandb:
        wandb_module()  # and wandb
    task = tasks.get(grid.task)
    if task.prepare:
        grid = task.prepare(grid, overrides or {})
    configs = expand(grid, overrides, seeds)
    for line in overridden_defaults(configs, overrides or {}) + presets.lines(configs):
        print(line, file=sys.stderr)
    groups = group_configs(configs)
    picked, total = None, len(configs)
    source = warm.Source.of_run(init_from, configs) if init_from is not None else None
    if source is not None and task.run:
        raise ConfigError(f"invalid --init-from for grid {grid.name!r}: a {grid.task} run trains no agents to start")
    if slice_ is not None:
        if task.run:
            raise ConfigError(f"invalid --slice for grid {grid.name!r}: a {grid.task} run trains no agents to split")
        picked = slice_of(total, *slice_)
        configs, groups = sliced(configs, groups, picked)
    resolved = list(configs)
    for _, indices, group in groups:
        for i, c in zip(indices, group):
            resolved[i] = c
    placement = Placement(graphs=[len(indices) for _, indices, _ in groups],
                          stages=stages_for(static for static, _, _ in groups))
    graphs = [runner.prepare(g, static, indices, group, placement)
              for g, (static, indices, group) in enumerate(groups)] if not task.run else []
    for g in graphs:  # refuse networks of other shapes before anything is written
        warm.starter(source, picked)(g)
    fuse = fuse_by_default(placement.devices) if fuse is None else fuse
    batches, memory_line = memory.plan([runner.estimate(g) for g in graphs], placement.devices, len(configs),
                                       max(g.static.memory_slots for g in graphs), fuse) if graphs else ([], None)
    run_dir = results.make_run_dir(Path(out) if out is not None else
                                   Path(root) / f"{grid.name}-{datetime.now():%Y%m%d-%H%M%S}")
    meta = {"grid": grid.name, "description": grid.description, "task": grid.task,
            "varied": varied_fields(grid, overrides), "overrides": {k: str(v) for k, v in (overrides or {}).items()},
            "command": sys.argv if progress else None, "started": datetime.now().isoformat(timespec="seconds"),
            "device": results.device_description(), "versions": results.versions(),
            "tensorboard": tensorboard, "wandb": wandb or None,
            "graphs": [{"static": vars(s), "agents": idx} for s, idx, _ in groups],
            "devices": len(placement.devices), "processes": jax.process_count(), "determinism": codegen.mode(),
            "fuse": fuse,
            "batches": batches,
            "presets": presets.used(resolved),
            "agents": [c.to_dict() for c in resolved]}
    if source is not None:
        meta["init_from"] = source.record()
    if picked is not None:
        meta["slice"] = {"index": slice_[0], "count": slice_[1], "agents": list(picked), "of": total}
    results.write_json(run_dir / "config.json", meta)
    print(f"{grid.name}: {len(configs)} agents in {len(groups)} graph(s) on {meta['device']} -> {run_dir}",
          file=sys.stderr)
    if task.run:
        rows = task.run(resolved, run_dir)
        return SweepResult(run_dir, resolved, rows, {}, 0)
    print(memory_line, file=sys.stderr)
    return _execute(run_dir, meta, resolved, graphs, placement, progress, checkpoint_every, tensorboard, wandb)


def sliced(configs: list, groups: list, picked: range) -> tuple[list, list]:
    """The agents ``picked`` of a grid and their graphs, each graph compiled as the whole grid's (its statics
    resolved over all its agents, so an agent runs the same program in a slice as in the whole run)."""
    local = {i: j for j, i in enumerate(picked)}
    kept = [(static, [local[i] for i in idx if i in local], [c for i, c in zip(idx, group) if i in local])
            for static, idx, group in groups]
    return [configs[i] for i in picked], [g for g in kept if g[1]]


def slice_of(agents: int, index: int, count: int) -> range:
    """The ``index``-th of ``count`` contiguous ranges of ``agents`` agents, their sizes within one of each
    other; ``ConfigError`` where there are fewer agents than slices or ``index`` is out of range."""
    if not 0 <= index < count:
        raise ConfigError(f"invalid --slice {index}/{count}: the index must be in [0, {count - 1}]")
    if count > agents:
        raise ConfigError(f"invalid --slice {index}/{count}: the grid has {agents} agents, fewer than {count} slices")
    return range(index * agents // count, (index + 1) * agents // count)


def overridden_defaults(configs: list, overrides: dict) -> list[str]:
    """A line per learner whose own defaults the grid (not the user's ``--set``) sets otherwise, so a grid
    written for the thesis's DDPG does not silently run TD3 with DDPG's settings."""
    by_family: dict = {}
    for c in configs:
        family = algorithms.family_of(c.algorithm)
        for name, value in learner_defaults(family).items():
            if name not in overrides and name not in c.from_learner and getattr(c, name) != value:
                by_family.setdefault(family, {}).setdefault(name, set()).add(getattr(c, name))
    return [f"{family}: the grid sets " + ", ".join(f"{name}={'/'.join(map(show, sorted(values)))} (its own: "
                                                      f"{show(learner_defaults(family)[name])})"
                                                      for name, values in fields.items())
            + "; --set KEY=auto takes the learner's own" for family, fields in by_family.items()]


def fuse_by_default(devices) -> bool:
    """Whether a grid's graphs share one executable unless asked otherwise: on the CPU, yes (one compilation
    instead of one per graph, and the same training time: benchmarks/RESULTS.md, fuse_cost); on a GPU, no
    (the one measurement, pendulum_shaped on an H100: fused 15.8 s of compilation against 11.5 s for the two
    graphs apart, the same 44.3 s of training, issue 31)."""
    return devices[0].platform == "cpu"


def resume_sweep(run_dir: str | Path, *, progress: bool = True,
                 checkpoint_every: float | None = CHECKPOINT_EVERY_S, tensorboard: bool = False,
                 wandb: str | None = None) -> SweepResult:
    """Continue a sweep that was interrupted, from its newest intact checkpoint and finished graphs (logging
    where it started logging: TensorBoard, its W&B project, unless ``wandb`` names another)."""
    run_dir = Path(run_dir)
    meta = results.read_config(run_dir)
    codegen.configure(meta.get("determinism", {}).get("gpu_deterministic_ops", True))  # as it started
    if (run_dir / "summary.csv").is_file():
        raise ConfigError(f"{str(run_dir)!r} is complete (summary.csv exists): nothing to resume")
    if tasks.get(meta.get("task", "train")).run:
        raise ConfigError(f"{str(run_dir)!r} is a {meta['task']} run: it trains nothing and has no checkpoints; "
                          "run it again")
    configs = results.agent_configs(meta)
    groups = group_configs(configs)
    if [idx for _, idx, _ in groups] != [g["agents"] for g in meta["graphs"]]:
        raise ConfigError(f"{str(run_dir)!r}: its graphs do not match its agents (config.json was edited?)")
    if "slice" in meta:  # its graphs are the whole grid's: statics as recorded, not from the slice's agents
        groups = [(static_of(g), idx, group) for g, (_, idx, group) in zip(meta["graphs"], groups)]
    # the devices it started on, so its checkpoints' padded agent axis reads back (runs from before the
    # engine made a CPU device per core used one CPU device)
    started = meta.get("processes", 1)
    if started != jax.process_count():
        raise ConfigError(f"{str(run_dir)!r} ran in {started} process(es): resume it in as many "
                          f"(this is {jax.process_count()}; --distributed starts more)")
    cpu = jax.devices()[0].platform == "cpu"
    placement = Placement(jax.devices()[:meta.get("devices", 1 if cpu else len(jax.devices()))],
                          stages=stages_for(static for static, _, _ in groups))
    graphs = [runner.prepare(g, static, indices, group, placement)
              for g, (static, indices, group) in enumerate(groups)]
    print(f"resuming {meta['grid']} in {run_dir}", file=sys.stderr)
    return _execute(run_dir, meta, configs, graphs, placement, progress, checkpoint_every,
                    tensorboard or meta.get("tensorboard", False), wandb or meta.get("wandb"), resuming=True)


def _execute(run_dir: Path, meta: dict, configs: list, graphs: list, placement: Placement, progress: bool,
             checkpoint_every: float | None, tensorboard: bool, wandb: str | None,
             resuming: bool = False) -> SweepResult:
    """Compile and train every batch of graphs not finished yet (``meta["batches"]``), then write the results.

    SIGINT/SIGTERM stop it at the next chunk's end with a checkpoint (``Interrupted``, exit 130 in the CLI).
    """
    checkpoints = Checkpoints(run_dir)
    batches = [runner.Batch([graphs[i] for i in b]) for b in meta.get("batches") or [[g.index] for g in graphs]]
    todo = [b for b, batch in enumerate(batches) if not all(partial_path(run_dir, i).is_file() for i in batch.indices)]
    offsets = [int(x) for x in np.cumsum([0] + [batch.calls for batch in batches])]
    total = offsets[-1]
    start = checkpoints.newest_intact(batches[todo[0]].indices,
                                      {str(g.index): g.abstract_carry for g in batches[todo[0]].graphs}) \
        if todo else Resume()
    log = ProgressLog(run_dir, meta["varied"], configs, graphs,
                      sinks(run_dir, meta, tensorboard=tensorboard, wandb=wandb))
    done = offsets[todo[0]] + (start.info["chunks_done"] if start.info is not None else 0) if todo else total
    if resuming:
        _say_where(batches, todo, start, done, total)
        kept = done - offsets[todo[0]] if todo else 0
        log.resume(done, {g.index: min(kept, g.static.num_chunks) * g.static.chunk_episodes + 1
                          for b in todo for g in batches[b].graphs})
    if checkpoint_every is not None:
        print(f"checkpoints: {checkpoints.dir} (the newest two, every {checkpoint_every:g} s and when "
              "interrupted)", file=sys.stderr)
    traces_before = TRACE_COUNT["fused"]
    with Interrupts() as interrupts:
        if todo:
            print(f"compiling {len(todo)} executable(s) for {sum(len(batches[b].graphs) for b in todo)} graph(s) "
                  f"({sum(len(g.agents) for b in todo for g in batches[b].graphs)} agents) ...", file=sys.stderr)
        with contextlib.closing(runner.compile_batches([batches[b] for b in todo], placement)) as compiled:
            for _ in compiled:
                if distributed.agree(interrupts.requested is not None)[0]:
                    raise Interrupted(done, total, run_dir)
        compile_count = TRACE_COUNT["fused"] - traces_before
        # the bar starts at the chunks already done, so its rate and ETA count only the chunks run from here
        bar = tqdm(total=total, initial=done, unit="chunk", disable=not progress, file=sys.stderr,
                   dynamic_ncols=True)
        start_params = warm.starter(warm.Source.from_record(meta.get("init_from")), meta.get("slice", {}).get("agents"))
        session = runner.Session(run_dir, bar, checkpoints, checkpoint_every, offsets, total, interrupts, log,
                                 start_params)
        try:
            for b in todo:
                batch = batches[b]

                def finished(g, curves, params, train_s, batch=batch):
                    peak = runner.device_peak_bytes(placement)
                    used = {"estimated_bytes": runner.estimate(g).total, "xla_plan_bytes": batch.xla_bytes,
                            "device_peak_bytes": peak, "fused_with": batch.indices}
                    bar.write(f"graph {g.index}: memory estimated {memory.size(used['estimated_bytes'])}, XLA plan "
                              f"{memory.size(batch.xla_bytes)} (its executable)"
                              + (f", device peak so far {memory.size(peak)}" if peak else ""), file=sys.stderr)
                    save_partial(run_dir, g.index, curves, params,
                                 {"compile_s": batch.compile_s, "train_s": train_s, **used})

                begin = start if b == todo[0] else Resume()
                runner.train_batch(batch, b, placement, session, begin, finished)
                if b != todo[-1] and distributed.agree(interrupts.requested is not None)[0]:
                    raise Interrupted(offsets[b + 1], total, run_dir)
        except BaseException:
            log.close(failed=True)
            raise
        finally:
            bar.close()
            log.close()
        if jax.process_count() > 1:  # process 0 writes the partials; the others read them once it has
            multihost_utils.sync_global_devices("partials written")
        parts = [load_partial(run_dir, g.index) for g in graphs]
        return _write_results(run_dir, meta, configs, graphs, parts, compile_count)


def _say_where(batches: list, todo: list, start: Resume, done: int, total: int) -> None:
    """Tell where a resumed sweep continues: finished graphs, damaged checkpoints passed over, the chunk."""
    finished = [i for b, batch in enumerate(batches) if b not in todo for i in batch.indices]
    if finished:
        print(f"graph(s) {', '.join(str(i) for i in finished)} finished before (kept in partial/)", file=sys.stderr)
    for note in start.notes:
        print(note, file=sys.stderr)
    if not todo:
        print("every graph has finished: writing the results", file=sys.stderr)
    elif start.info is not None:
        print(f"continuing from the checkpoint at chunk {done}/{total}"
              + (" (the newest intact one)" if start.notes else ""), file=sys.stderr)
    else:
        print(f"starting graph(s) {', '.join(str(i) for i in batches[todo[0]].indices)} over at chunk {done}/{total}: "
              "no checkpoint of them was saved before the sweep stopped", file=sys.stderr)


def _write_results(run_dir, meta, configs, graphs, parts, compile_count) -> SweepResult:
    curves = pad_stack([(g.agents, p[0]) for g, p in zip(graphs, parts)], len(configs))
    for g, (_, params, _) in zip(graphs, parts):
        for j, i in enumerate(g.agents):
            results.save_params(run_dir, i, jax.tree.map(lambda x: x[j], params))
    graph_of = {i: g.index for g in graphs for i in g.agents}
    bytes_of = {g.index: footprint.of_graph(g.static, g.abstract_carry) for g in graphs}
    rows = []
    for i, c in enumerate(configs):
        info = parts[graph_of[i]][2]
        rows.append({"agent": i, "graph": graph_of[i], **{k: getattr(c, k) for k in meta["varied"]},
                     **agent_summary(curves, i, c.episodes), "compile_s": round(info["compile_s"], 3),
                     "wall_time_s": round(info["train_s"], 3), **bytes_of[graph_of[i]]})
    results.write_npz(run_dir / "curves.npz", curves)
    meta["finished"] = datetime.now().isoformat(timespec="seconds")
    meta["compile_count"] = compile_count
    meta["graphs"] = [{"static": vars(g.static), "agents": g.agents, **p[2]} for g, p in zip(graphs, parts)]
    results.write_json(run_dir / "config.json", meta)
    results.write_csv(run_dir / "summary.csv", rows)  # last: its presence marks the run complete
    report = tasks.get(meta["task"]).report
    if report and jax.process_index() == 0:  # figures and tables: written where the results are
        report(run_dir, configs, rows, meta)
    if meta["task"] == "train":
        print_summary(rows, [k for k in meta["varied"] if k != "seed"])
    diverged = sum(r["status"] == "diverged" for r in rows)
    print(f"training compiled {compile_count} time(s) for {len(configs)} agents in {len(graphs)} graph(s)"
          f"{f', {diverged} diverged' if diverged else ''}; results in {run_dir}")
    return SweepResult(run_dir, configs, rows, curves, compile_count)


def print_summary(rows: list[dict], keys: list[str], limit: int = 24) -> None:
    """One line per value of the varied fields (at most ``limit``): mean +- std over seeds."""
    table: dict[tuple, list[dict]] = {}
    for r in rows:
        table.setdefault(tuple(r[k] for k in keys), []).append(r)
    header = [*keys, "agents", "final_return", "solved(ever)", "solved_episode", "final_solved"]
    lines = [header]
    for key, rs in list(table.items())[:limit]:
        fr = np.array([r["final_return"] for r in rs])
        ever = [r["solved_episode"] for r in rs if r["solved_episode"] != ""]
        lines.append([*(f"{v:.3g}" if isinstance(v, float) else str(v) for v in key), str(len(rs)),
                      f"{fr.mean():.3g} ± {fr.std():.2g}", f"{len(ever)}/{len(rs)}",
                      f"{np.mean(ever):.3g}" if ever else "-", f"{np.mean([r['final_solved'] for r in rs]):.2f}"])
    if len(table) > limit:
        print(f"(first {limit} of {len(table)} rows; all in summary.csv)")
    widths = [max(len(line[c]) for line in lines) for c in range(len(header))]
    for line in lines:
        print("  ".join(cell.rjust(w) for cell, w in zip(line, widths)))
