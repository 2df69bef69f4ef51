"""The thesis's bit-flip protocol (3.4.2, SPEC 6), run as one vmapped grid.

Sequentially the protocol is: start at n = 1; an *attempt* trains a fresh
agent for up to 50 episodes of 200 flips and succeeds as soon as the greedy
policy, tested after an episode, reaches the target within n flips; 5
attempts per n; go on to n + 1 while at least one attempt of n succeeded.

Here every (method, batch size, n, attempt) is one agent of the same grid --
n = 1 .. n_max as data, attempts as seeds -- and the stopping rule is applied
to the results afterwards (:func:`sequential_outcome`).  Attempts are
independent, so this gives exactly what the sequential loop would have, plus
the attempts beyond its stopping point, which are dropped.

Reported per method and batch size: success rate (successful / all attempts
the protocol made), the largest n solved, training time per attempt (each
attempt stops at its success; time = episodes it used x the measured seconds
per agent-episode of its graph: agents sharing a graph cannot be timed one by
one), and flips to solve (the greedy test's flips at the solving episode, and
the training flips used until then).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from sles_jax.engine import results
from sles_jax.engine.config import Config, ConfigError, coerce
from sles_jax.thesis import stats
from sles_jax.thesis.plots import subplots, wrap

METHOD_KEYS = ("algorithm", "replay", "hindsight", "exploration", "her_store_k")


def with_n_axis(grid, overrides: dict):
    """The grid with the axis n = 1 .. n_max added (n_max from overrides, the grid's base, or 32)."""
    n_max = coerce("n_max", overrides.get("n_max", grid.base.get("n_max", 32)))
    return dataclasses.replace(grid, axes={**grid.axes, "n": list(range(1, n_max + 1))})


def sequential_outcome(success: dict) -> list[int]:
    """The n's the sequential protocol visits, given ``success[n] = [bool per attempt]`` for n = 1, 2, ...

    It stops after the first n with no successful attempt (that n's attempts count).
    """
    visited = []
    for n in sorted(success):
        visited.append(n)
        if not any(success[n]):
            break
    return visited


def method_name(cfg: dict) -> str:
    """The thesis's label of an agent's (M, RM): 'DDQN, HERGD(PPROP)' ('DDQN, HERGD(PPROP), stored x4' where
    the relabelled copies are stored, ``her_store_k``)."""
    memory = cfg.get("replay", "expr").upper()
    name = {"none": memory, "goal": f"GOAL({memory})", "her": "HER" if memory == "EXPR" else f"HER({memory})",
            "hergd": "HERGD" if memory == "EXPR" else f"HERGD({memory})"}[cfg.get("hindsight", "none")]
    stored = f", stored x{cfg['her_store_k']}" if cfg.get("her_store_k") else ""  # store-time relabelling
    return f"{cfg['algorithm'].upper()}, {name}{stored}"


def report(run_dir: Path, configs: list[Config], summary: list[dict], meta: dict) -> list[dict]:
    """Apply the stopping rule per (method, batch size); write ``protocol.csv`` and the figures."""
    seconds_per_agent_episode = {}
    for g, graph in enumerate(meta["graphs"]):
        s = graph["static"]
        seconds_per_agent_episode[g] = graph["train_s"] / (len(graph["agents"]) * s["episodes"])
    table: dict[tuple, dict[int, list[int]]] = {}
    for i, c in enumerate(configs):
        key = (method_name(dataclasses.asdict(c)), c.batch_size)
        table.setdefault(key, {}).setdefault(c.n, []).append(i)
    rows = []
    for (method, batch), by_n in table.items():
        success = {n: [summary[i]["solved_episode"] != "" for i in agents] for n, agents in by_n.items()}
        visited = sequential_outcome(success)
        attempts = [i for n in visited for i in by_n[n]]
        solved = [i for i in attempts if summary[i]["solved_episode"] != ""]
        episodes_used = [summary[i]["solved_episode"] or configs[i].episodes for i in attempts]
        times = [e * seconds_per_agent_episode[summary[i]["graph"]] for e, i in zip(episodes_used, attempts)]
        low, high = success_interval(success, f"{method}/{batch}")
        rows.append({
            "method": method, "batch_size": batch, "success_rate": len(solved) / len(attempts),
            "success_low": low, "success_high": high,
            "max_n_solved": max([configs[i].n for i in solved], default=0), "attempts": len(attempts),
            "episodes_per_attempt": float(np.mean(episodes_used)),
            "train_time_s": float(np.mean(times)),
            "greedy_flips_to_solve": float(np.mean([summary[i]["flips_to_solve"] for i in solved])) if solved else "",
            "train_flips_to_solve": float(np.mean([summary[i]["solved_episode"] * configs[i].steps_per_episode
                                                   for i in solved])) if solved else "",
            "reached_n_max": visited[-1] == max(by_n) and any(success[visited[-1]]),
        })
    results.write_csv(run_dir / "protocol.csv", rows)
    print_table(rows)
    draw(run_dir, rows, meta)
    return rows


def success_interval(success: dict, name: str) -> tuple[float, float]:
    """95 % interval of the protocol's success rate (``stats.protocol_sample``: outcomes redrawn at every n
    from its smoothed success rate), clipped to [0, 1]; ``""`` where some n lacks an attempt of another."""
    counts = {len(v) for v in success.values()}
    if len(counts) != 1 or sorted(success) != list(range(1, len(success) + 1)):
        return "", ""
    array = np.array([[success[n] for n in sorted(success)]])
    iv = stats.interval(stats.protocol_sample(array, "success_rate", ("attempt",), ""), None, stats.rng_for(name))
    return max(0.0, iv.low), min(1.0, iv.high)


def print_table(rows: list[dict]) -> None:
    width = max([22] + [len(r["method"]) for r in rows])
    print(f"{'method':<{width}} {'batch':>5} {'success':>8} {'max n':>6} {'attempts':>8} {'time/attempt s':>14}")
    for r in rows:
        cap = "+" if r["reached_n_max"] else ""
        print(f"{r['method']:<{width}} {r['batch_size']:>5} {r['success_rate']:>8.2f} "
              f"{str(r['max_n_solved']) + cap:>6} "
              f"{r['attempts']:>8} {r['train_time_s']:>14.3g}")
    if any(r["reached_n_max"] for r in rows):
        print("+: still solving at n_max; raise n_max (--set n_max=...) to see where it stops")


def draw(run_dir: Path, rows: list[dict] | None = None, meta: dict | None = None, out_dir: Path | None = None,
         names: dict | None = None) -> list[Path]:
    """Figs 3.4-3.6 layout: success rate (whiskers: bootstrap 95 % interval over attempts) and training
    time per method, one bar per batch size; into ``out_dir`` (default: the run directory) under
    ``names`` (default ``{"success_rate": "success_rate.png", "train_time_s": "train_time.png"}``)."""
    if rows is None:
        if not (run_dir / "protocol.csv").is_file():
            raise ConfigError(f"{str(run_dir)!r} has no protocol.csv (the protocol run did not finish)")
        rows = results.read_csv(run_dir / "protocol.csv")
    meta = meta or results.read_config(run_dir)
    out_dir = Path(out_dir or run_dir)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    batches = sorted({int(r["batch_size"]) for r in rows})
    first = meta["agents"][0]
    attempts = len({a["seed"] for a in meta["agents"]})
    title = (f"bit-flip, {first['reward']} reward, n = 1..{first['n_max']}, {attempts} attempts per n, "
             f"{first['episodes']} episodes x {first['steps_per_episode']} flips per attempt")
    names = names or {"success_rate": "success_rate.png", "train_time_s": "train_time.png"}
    labels = {"success_rate": "success rate\n(solved attempts / attempts made)",
              "train_time_s": "training time per attempt (s)\n(all methods of a graph pay alike)"}
    out = []
    for key, name in names.items():
        label = labels[key]
        fig, ax = subplots(figsize=(max(6, 1.1 * len(methods)), 3.8), layout="constrained")
        width = 0.8 / len(batches)
        for j, b in enumerate(batches):
            cells = [next(r for r in rows if r["method"] == m and int(r["batch_size"]) == b) for m in methods]
            values = np.array([float(r[key]) for r in cells])
            yerr = None
            if key == "success_rate" and all(r.get("success_low", "") != "" for r in cells):
                yerr = np.abs(np.array([[float(r["success_low"]), float(r["success_high"])] for r in cells]).T
                              - values)
            ax.bar(np.arange(len(methods)) + (j - (len(batches) - 1) / 2) * width, values, width, yerr=yerr,
                   capsize=2, label=f"batch {b}")
        ax.set_xticks(np.arange(len(methods)), methods, rotation=30, ha="right", fontsize=8)
        ax.set_xlabel("method (algorithm, replay memory)")
        ax.set_ylabel(label, fontsize=9)
        ax.set_title(wrap(title + ("; whiskers: bootstrap 95 % over attempts" if key == "success_rate" else ""),
                          max(6, 1.1 * len(methods)), 9), fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(axis="y", alpha=0.3)
        fig.savefig(out_dir / name, dpi=110)
        out.append(out_dir / name)
    return out
