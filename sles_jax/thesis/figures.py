"""Figures from saved results: ``python -m sles_jax.figures RUN_DIR [RUN_DIR ...]``.

``python -m sles_jax.figures --best RUN_DIR ...`` instead derives table 3.3
(the best algorithm and replay memory per environment class and reward
type) from the run directories given and prints it beside the thesis's.

Redraws a run directory's PNGs from ``curves.npz`` / ``summary.csv`` /
``config.json`` without rerunning anything; the sweep runner calls the same
code when a grid finishes.  Layout as in the thesis (figs 3.8, 3.9, 4.17):
one panel per batch size, one line per method, the mean greedy test return
over seeds with the report's interval of that mean as its band (``plots.BAND``:
the 95 % t interval over seeds of each seed's test mean; the thesis's band is
over its 20 test episodes of one run).  A
directory that is not a finished run, or the wrong kind of run for
``--best``, is refused in one line (exit 2).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import algorithms
from sles_jax.engine import results
from sles_jax.engine.config import ConfigError
from sles_jax.robot.policy import load_policy
from sles_jax.thesis import ou_study, protocol, rover_figures
from sles_jax.thesis.plots import curve_figure, value_label


def require_complete(run_dir: Path) -> dict:
    """The run's config; ConfigError (one line, exit 2) for a directory that is not a finished run."""
    meta = results.read_config(run_dir)
    if not (run_dir / "summary.csv").is_file():
        raise ConfigError(f"{str(run_dir)!r} is incomplete (no summary.csv): the sweep did not finish; continue it "
                          f"with python -m sles_jax.sweep --resume {run_dir}")
    return meta


def draw(run_dir: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """(Re)draw every figure of a finished run directory into ``out_dir`` (default: itself); returns the files."""
    run_dir = Path(run_dir)
    out_dir = Path(out_dir or run_dir)
    meta = require_complete(run_dir)
    if meta.get("task", "train") == "ou_study":
        return ou_study.draw(run_dir, out_dir)
    if meta.get("task") == "bitflip_protocol":
        return protocol.draw(run_dir, meta=meta, out_dir=out_dir)
    if meta.get("task", "train") != "train":
        raise ConfigError(f"{str(run_dir)!r} is a {meta['task']} run: it has no figures of its own")
    if not (run_dir / "curves.npz").is_file():
        raise ConfigError(f"{str(run_dir)!r} has no curves.npz (the sweep did not finish)")
    with np.load(run_dir / "curves.npz") as f:
        curves = {k: f[k] for k in f.files}
    out = [curve_figure(meta, curves, "eval_return", value_label(meta, "eval_return"), out_dir / "eval_return.png")]
    if meta["agents"][0]["env"] == "bitflip":
        curves["eval_solved"] = curves["eval_solved"].astype(np.float32)
        out.append(curve_figure(meta, curves, "eval_solved", value_label(meta, "eval_solved"),
                                out_dir / "eval_solved.png", bounds=(0.0, 1.0)))
    if meta["agents"][0]["env"] == "rover":
        out += rover_figures_of(run_dir, meta, out_dir)
    return out


def rover_figures_of(run_dir: Path, meta: dict, out_dir: Path | None = None) -> list[Path]:
    """Figs 4.18 and 4.19: the best agent of each rover kind driving greedily, and the reward maps."""
    rows = results.read_csv(run_dir / "summary.csv")
    runs = []
    for kind in dict.fromkeys(a["rover_agent"] for a in meta["agents"]):
        members = [i for i, a in enumerate(meta["agents"]) if a["rover_agent"] == kind]
        best = max(members, key=lambda i: float(rows[i]["final_return"]))
        agent = meta["agents"][best]
        runs.append((f"{kind} rover (agent {best}, seed {agent['seed']})", load_policy(run_dir, best), kind,
                     agent["rover_backend"], agent["steps_per_episode"]))
    out_dir = Path(out_dir or run_dir)
    return [rover_figures.draw_trajectories(out_dir / "fig_4_18_trajectory.png", runs),
            rover_figures.draw_reward_maps(out_dir / "fig_4_19_reward_map.png")]


THESIS_TABLE_3_3 = {  # (action space, state space, reward) -> best (algorithm, replay), thesis table 3.3
    ("continuous", "continuous", "nonshaped"): "DDPG, EXPR", ("discrete", "continuous", "nonshaped"): "DDQN, EXPR",
    ("continuous", "discrete", "nonshaped"): "DDPG, HERGD(PPROP)",
    ("discrete", "discrete", "nonshaped"): "DDQN, HERGD(PPROP)",
    ("continuous", "continuous", "shaped"): "DDPG, EXPR", ("discrete", "continuous", "shaped"): "DDQN, EXPR",
    ("continuous", "discrete", "shaped"): "DDPG, EXPR", ("discrete", "discrete", "shaped"): "DDQN, PPROP",
}
STATE_SPACE = {"bitflip": "discrete", "pendulum": "continuous"}


def method_scores(run_dir: Path) -> dict:
    """``{(action space, state space, reward): {"ALGO, MEMORY": score}}`` from one run directory.

    Bit-flip protocol runs score a method by its success rate averaged over batch
    sizes, ties broken by the mean largest n solved; curve runs by the mean greedy
    test return of the last five tests over all batch sizes and seeds (the best
    exploration method counts).  Scores are tuples, compared in order.
    """
    meta = require_complete(run_dir)
    if meta.get("task", "train") not in ("train", "bitflip_protocol") or meta["agents"][0]["env"] not in STATE_SPACE:
        kind = meta.get("task", "train") if meta.get("task", "train") != "train" else meta["agents"][0]["env"]
        raise ConfigError(f"{str(run_dir)!r} is a {kind} run: table 3.3 needs bit-flip or pendulum training runs")
    scores: dict = {}
    if meta.get("task") == "bitflip_protocol":
        by_method: dict = {}
        for r in results.read_csv(run_dir / "protocol.csv"):
            by_method.setdefault(r["method"], []).append((float(r["success_rate"]), float(r["max_n_solved"])))
        for method, values in by_method.items():
            agent = next(a for a in meta["agents"] if protocol.method_name(a) == method)
            scores[method] = (agent, tuple(np.mean(values, axis=0).tolist()))
    else:
        with np.load(run_dir / "curves.npz") as f:
            returns = f["eval_return"]
        grouped: dict = {}
        for i, agent in enumerate(meta["agents"]):
            tested = returns[i][np.isfinite(returns[i]).all(-1)]
            grouped.setdefault(protocol.method_name(agent), {}).setdefault(agent["exploration"], []).append(
                np.mean(tested[-5:]))
        for method, by_exploration in grouped.items():
            agent = next(a for a in meta["agents"] if protocol.method_name(a) == method)
            scores[method] = (agent, (max(float(np.mean(v)) for v in by_exploration.values()),))
    out: dict = {}
    for method, (agent, score) in scores.items():
        action = "discrete" if algorithms.get(algorithms.family_of(agent["algorithm"])).DISCRETE else "continuous"
        out.setdefault((action, STATE_SPACE[agent["env"]], agent["reward"]), {})[method] = score
    return out


def best_table(run_dirs) -> list[dict]:
    """Table 3.3 from saved results: per class, the best-scoring method beside the thesis's choice."""
    merged: dict = {}
    for run_dir in run_dirs:
        for cls, methods in method_scores(Path(run_dir)).items():
            merged.setdefault(cls, {}).update(methods)
    rows = []
    for cls, thesis in THESIS_TABLE_3_3.items():
        methods = merged.get(cls)
        best = max(methods, key=methods.get) if methods else None
        rows.append({"action": cls[0], "state": cls[1], "reward": cls[2], "ours": best or "(no run)",
                     "score": methods[best] if best else None, "thesis": thesis,
                     "agree": best is not None and best == thesis})
    return rows


def print_best(rows: list[dict]) -> None:
    print(f"{'action':<11} {'state':<11} {'reward':<10} {'measured best':<22} {'score':>9}  thesis table 3.3")
    for r in rows:
        score = "" if r["score"] is None else f"{r['score'][0]:.3g}"
        mark = "=" if r["agree"] else " "
        print(f"{r['action']:<11} {r['state']:<11} {r['reward']:<10} {r['ours']:<22} {score:>9} {mark} {r['thesis']}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sles_jax.figures", description=__doc__.split("\n")[0])
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    p.add_argument("--best", action="store_true", help="print table 3.3 derived from these runs instead")
    args = p.parse_args(argv)
    try:
        if args.best:
            print_best(best_table(args.run_dirs))
            return 0
        for run_dir in args.run_dirs:
            for path in draw(run_dir):
                print(path)
        return 0
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
