"""Job-array slices back into one run directory (issue 28): ``python -m sles_jax.merge RUN_DIR... --out DIR``.

``--slice I/N`` runs the I-th of N balanced ranges of a grid's agents
(``engine/sweep.py: slice_of``) into a run directory of its own, whose
``config.json`` records the slice.  :func:`merge` checks that the directories
are the N finished slices of one grid -- same grid, overrides and agent count,
every index once -- and writes what the unsliced run writes: ``summary.csv``
(agents and graphs numbered as there), ``curves.npz`` (padded as there),
``params/agent_NNNNN.npz`` and ``config.json`` (every agent, the graphs the
whole grid splits into, ``merged_from``).  Timings (``compile_s``,
``wall_time_s``) are each slice's own; ``progress.csv`` stays in the slices.
Each slice compiles its graphs as the whole grid does (``engine/sweep.py:
sliced``) and agents are independent, so an agent's numbers do not depend on
the slice it ran in -- but for the last bits of floating point where a slice
puts fewer agents on a device (XLA's CPU kernels round per batch shape; seen:
parameters within 6e-8, the same returns; ``tests/test_distributed.py``).
"""
from __future__ import annotations

import shutil
from datetime import datetime
from pathlib import Path

from sles_jax.engine import results, tasks
from sles_jax.engine.config import ConfigError, group_configs
from sles_jax.engine.sweep import pad_stack

SAME = ("grid", "task", "overrides", "varied", "init_from")  # what the slices of one grid share


def merge(run_dirs: list, out) -> Path:
    """One run directory at ``out`` from the finished slices ``run_dirs`` (any order)."""
    slices = sorted((_slice(Path(d)) for d in run_dirs), key=lambda s: s[1]["slice"]["index"])
    first = slices[0][1]
    count, total = first["slice"]["count"], first["slice"]["of"]
    for d, meta in slices:
        for key in SAME:
            if meta.get(key) != first.get(key):
                raise ConfigError(f"{d} is a slice of another sweep: its {key} differs from {slices[0][0]}'s")
        if (meta["slice"]["count"], meta["slice"]["of"]) != (count, total):
            raise ConfigError(f"{d} is one of {meta['slice']['count']} slices of {meta['slice']['of']} agents, "
                              f"{slices[0][0]} one of {count} of {total}")
    indices = [m["slice"]["index"] for _, m in slices]
    if indices != list(range(count)):
        missing = sorted(set(range(count)) - set(indices))
        repeated = sorted({i for i in indices if indices.count(i) > 1})
        raise ConfigError(f"the slices of {count} must each come once: "
                          + (f"missing {', '.join(map(str, missing))}" if missing else "")
                          + ("; " if missing and repeated else "")
                          + (f"repeated {', '.join(map(str, repeated))}" if repeated else ""))
    out = results.make_run_dir(Path(out))
    agents = [a for _, m in slices for a in m["agents"]]
    configs = results.agent_configs({"agents": agents})
    groups = group_configs(configs)
    graph_of = {i: g for g, (_, idx, _) in enumerate(groups) for i in idx}
    rows, curves = [], []
    for d, meta in slices:
        where = meta["slice"]["agents"]
        for r in results.read_csv(d / "summary.csv"):
            i = where[int(r["agent"])]
            rows.append({**r, "agent": i, "graph": graph_of[i]})
        curves.append((where, results.read_npz(d / "curves.npz")))
        for j, i in enumerate(where):
            shutil.copyfile(results.params_path(d, j), results.params_path(out, i))
    meta = {k: v for k, v in first.items() if k not in ("slice", "batches", "compile_count", "started", "finished")}
    meta.update({"agents": agents, "graphs": [{"static": vars(s), "agents": idx} for s, idx, _ in groups],
                 "merged_from": [str(d) for d, _ in slices],
                 "started": min(m["started"] for _, m in slices), "finished": datetime.now().isoformat(timespec="seconds"),
                 "compile_count": sum(m.get("compile_count", 0) for _, m in slices)})
    results.write_npz(out / "curves.npz", pad_stack(curves, total))
    results.write_json(out / "config.json", meta)
    results.write_csv(out / "summary.csv", rows)  # last, as a sweep writes it: the run is complete
    report = tasks.get(meta["task"]).report
    if report:
        report(out, configs, rows, meta)
    return out


def _slice(run_dir: Path) -> tuple[Path, dict]:
    meta = results.read_config(run_dir)
    if "slice" not in meta:
        raise ConfigError(f"{run_dir} is not a slice (it ran without --slice)")
    if not (run_dir / "summary.csv").is_file():
        raise ConfigError(f"{run_dir} has not finished: continue it with python -m sles_jax.sweep --resume {run_dir}")
    return run_dir, meta
