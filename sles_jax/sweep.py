"""Sweep runner: ``python -m sles_jax.sweep --grid NAME`` and ``run_sweep(grid)``.

Expands a grid into agents, splits them into graphs by their static config
(one compilation each; a grid that varies only dynamic fields compiles once),
trains every graph with all its agents vmapped, and writes the run directory
(see ``sles_jax.results``).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

import sweeps
from sles_jax import figures, ou_study, protocol, results
from sles_jax.config import Config, ConfigError, Static, describe_fields, group_configs, parse_set, stack_hparams
from sles_jax.grid import Grid, expand, varied_fields
from sles_jax.train import TRACE_COUNT, make_train

CURVE_FILL = {np.dtype(np.float32): np.nan, np.dtype(np.int32): -1, np.dtype(np.bool_): False}


@dataclass
class SweepResult:
    run_dir: Path
    configs: list  # resolved Config per agent
    summary: list  # one dict per agent, as in summary.csv
    curves: dict  # name -> array with a leading agent axis, as in curves.npz
    compile_count: int


@dataclass
class GroupRun:
    static: Static
    indices: list
    curves: dict
    params: object  # learner params with a leading agent axis
    compile_s: float
    train_s: float


def compile_group(static: Static, configs: list[Config]):
    """Build and compile one graph from shapes alone (nothing allocated yet)."""
    train = make_train(static)
    hp = stack_hparams(configs)
    keys = jax.ShapeDtypeStruct((len(configs), 2), np.uint32)
    start = time.perf_counter()
    chunk = train.chunk.lower(jax.eval_shape(train.init, hp, keys), hp).compile()
    return train, chunk, time.perf_counter() - start


def train_group(train, chunk, static: Static, configs: list[Config], bar: tqdm) -> tuple[dict, object, float]:
    """Train one graph's agents with its compiled chunk; returns per-agent curves, final params, seconds."""
    hp = jax.device_put(stack_hparams(configs))
    carry = train.init(hp, jax.vmap(jax.random.PRNGKey)(hp.seed))
    start = time.perf_counter()
    pending, chunks = None, []
    steps_per_chunk = len(configs) * static.chunk_episodes * static.steps_per_episode
    for _ in range(static.num_chunks):
        carry, metrics = chunk(carry, hp)  # dispatched asynchronously
        if pending is not None:
            chunks.append(_report(jax.device_get(pending), bar, steps_per_chunk, start, len(configs)))
        pending = metrics
    chunks.append(_report(jax.device_get(pending), bar, steps_per_chunk, start, len(configs)))
    per_episode = {k: np.concatenate([c[k] for c in chunks]).swapaxes(0, 1) for k in chunks[0]}
    curves = _curves(static, per_episode)
    curves["goal_discovered"] = np.asarray(carry.agents.discovered)
    return curves, carry.agents.learner.params, time.perf_counter() - start


def _report(metrics: dict, bar: tqdm, steps_per_chunk: int, start: float, agents: int) -> dict:
    bar.update(1)
    evals = metrics["eval_return"]
    if np.isfinite(evals).any():
        bar.set_postfix_str(f"agents {agents}, eval return {np.nanmean(evals):.3g}", refresh=False)
    bar.set_description(f"{bar.n * steps_per_chunk / max(time.perf_counter() - start, 1e-9):.3g} env steps/s",
                        refresh=False)
    return metrics


def _curves(static: Static, per_episode: dict) -> dict:
    """Per-episode metrics -> curves: training curves per episode, evaluation rows only where evaluated."""
    evaluated = np.arange(static.eval_every - 1, static.episodes, static.eval_every)
    out = {"train_return": per_episode["train_return"], "loss": per_episode["loss"]}
    for k in ("eval_return", "eval_steps_to_success", "eval_solved"):
        out[k] = per_episode[k][:, evaluated]
    out["eval_episode"] = np.broadcast_to(evaluated + 1, out["eval_return"].shape[:2]).astype(np.int32)
    return out


def _pad_stack(runs: list[GroupRun], n_agents: int) -> dict:
    """Curves of all graphs in one array per name, padded where graphs differ in length."""
    out = {}
    for k, first in runs[0].curves.items():
        shape = tuple(max(r.curves[k].shape[d] for r in runs) for d in range(1, first.ndim))
        arr = np.full((n_agents,) + shape, CURVE_FILL[first.dtype], first.dtype)
        for r in runs:
            c = r.curves[k]
            arr[(np.asarray(r.indices),) + tuple(slice(0, s) for s in c.shape[1:])] = c
        out[k] = arr
    return out


def agent_summary(curves: dict, i: int) -> dict:
    """Final metrics of agent ``i`` from its curves (evaluation = greedy policy)."""
    valid = curves["eval_episode"][i] > 0
    returns = np.nanmean(curves["eval_return"][i][valid], axis=-1)
    solved_all = curves["eval_solved"][i][valid].all(axis=-1)
    first = int(np.argmax(solved_all)) if solved_all.any() else None
    steps = curves["eval_steps_to_success"][i][valid]
    episodes = (~np.isnan(curves["train_return"][i])).sum()
    return {
        "final_return": float(returns[-1]),
        "best_return": float(returns.max()),
        "final_solved": float(curves["eval_solved"][i][valid][-1].mean()),
        "solved_episode": "" if first is None else int(curves["eval_episode"][i][valid][first]),
        "flips_to_solve": "" if first is None else float(steps[first].mean()),
        "train_return": float(curves["train_return"][i][episodes - 1]),
        "loss": float(curves["loss"][i][episodes - 1]),
    }


def run_sweep(grid: Grid, *, out: str | Path | None = None, seeds: int | None = None,
              overrides: dict | None = None, progress: bool = True, root: str | Path = "runs") -> SweepResult:
    """Run every agent of ``grid`` and write its run directory; returns what was written."""
    if grid.task == "bitflip_protocol":
        grid = protocol.with_n_axis(grid, overrides or {})
    configs = expand(grid, overrides, seeds)
    groups = group_configs(configs)
    run_dir = results.make_run_dir(Path(out) if out else
                                   Path(root) / f"{grid.name}-{datetime.now():%Y%m%d-%H%M%S}")
    resolved = list(configs)
    for _, indices, group in groups:
        for i, c in zip(indices, group):
            resolved[i] = c
    varied = varied_fields(grid, overrides)
    meta = {"grid": grid.name, "description": grid.description, "task": grid.task, "varied": varied,
            "overrides": {k: str(v) for k, v in (overrides or {}).items()},
            "command": sys.argv if progress else None, "started": datetime.now().isoformat(timespec="seconds"),
            "device": results.device_description(), "versions": results.versions(),
            "graphs": [{"static": vars(s), "agents": idx} for s, idx, _ in groups],
            "agents": [c.to_dict() for c in resolved]}
    results.write_json(run_dir / "config.json", meta)
    print(f"{grid.name}: {len(configs)} agents in {len(groups)} graph(s) on {meta['device']} -> {run_dir}",
          file=sys.stderr)
    if grid.task == "ou_study":
        rows = ou_study.run(resolved, run_dir)
        figures.draw(run_dir)
        return SweepResult(run_dir, resolved, rows, {}, 0)
    traces_before = TRACE_COUNT["chunk"]
    compiled = []
    for g, (static, _, group) in enumerate(groups):
        print(f"compiling graph {g + 1}/{len(groups)} ({len(group)} agents) ...", file=sys.stderr)
        compiled.append(compile_group(static, group))
    compile_count = TRACE_COUNT["chunk"] - traces_before
    runs = []
    with tqdm(total=sum(s.num_chunks for s, _, _ in groups), unit="chunk", disable=not progress,
              file=sys.stderr, dynamic_ncols=True) as bar:
        for (static, indices, group), (train, chunk, compile_s) in zip(groups, compiled):
            curves, params, train_s = train_group(train, chunk, static, group, bar)
            runs.append(GroupRun(static, indices, curves, params, compile_s, train_s))

    curves = _pad_stack(runs, len(configs))
    rows = []
    for g, r in enumerate(runs):
        for j, i in enumerate(r.indices):
            results.save_params(run_dir, i, jax.tree.map(lambda x: x[j], r.params))
    graph_of = {i: g for g, r in enumerate(runs) for i in r.indices}
    for i, c in enumerate(resolved):
        r = runs[graph_of[i]]
        rows.append({"agent": i, "graph": graph_of[i], **{k: getattr(c, k) for k in varied},
                     **agent_summary(curves, i), "compile_s": round(r.compile_s, 3),
                     "wall_time_s": round(r.train_s, 3)})
    results.write_npz(run_dir / "curves.npz", curves)
    results.write_csv(run_dir / "summary.csv", rows)
    meta["finished"] = datetime.now().isoformat(timespec="seconds")
    meta["compile_count"] = compile_count
    meta["graphs"] = [{"static": vars(r.static), "agents": r.indices, "compile_s": r.compile_s,
                       "train_s": r.train_s} for r in runs]
    results.write_json(run_dir / "config.json", meta)
    if grid.task == "bitflip_protocol":
        protocol.report(run_dir, resolved, rows, meta)
    else:
        figures.draw(run_dir)
        print_summary(rows, [k for k in varied if k != "seed"])
    print(f"training graph compiled {compile_count} time(s) for {len(configs)} agents; results in {run_dir}")
    return SweepResult(run_dir, resolved, rows, curves, compile_count)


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


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        raise ConfigError(message)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m sles_jax.sweep", formatter_class=argparse.RawDescriptionHelpFormatter,
                description="Run a named grid of agents as one compiled, vmapped graph per static config.",
                epilog="config keys for --set (kind: static fixes the graph, dynamic is vmapped data):\n"
                + describe_fields())
    p.add_argument("--grid", help="grid to run (see --list)")
    p.add_argument("--list", action="store_true", help="list the grids with one-line descriptions")
    p.add_argument("--seeds", type=str, default=None, help="seeds per grid point (default: the grid's)")
    p.add_argument("--out", default=None, help="output directory (default: runs/<grid>-<timestamp>/)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field; repeatable")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.list:
            for name in sweeps.names():
                print(f"{name:<20} {sweeps.get(name).description}")
            return 0
        if not args.grid:
            raise ConfigError("--grid is required (see --list for the grids)")
        grid = sweeps.get(args.grid)
        seeds = None
        if args.seeds is not None:
            try:
                seeds = int(args.seeds)
            except ValueError:
                raise ConfigError(f"invalid --seeds {args.seeds!r}: must be an integer >= 1") from None
        overrides = dict(parse_set(item) for item in args.set)
        run_sweep(grid, out=args.out, seeds=seeds, overrides=overrides, progress=not args.no_progress)
        return 0
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
