"""Figures from saved results: ``python -m sles_jax.figures RUN_DIR [RUN_DIR ...]``.

Redraws a run directory's PNGs from ``curves.npz`` / ``summary.csv`` /
``config.json`` without rerunning anything; the sweep runner calls the same
code when a grid finishes.  Layout as in the thesis (figs 3.8, 3.9, 4.17):
one panel per batch size, one line per method, the mean greedy test return
with a band of +- one standard deviation (pooled over seeds and test
episodes; the thesis's band is over its 20 test episodes of one run).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sles_jax import results  # noqa: E402
from sles_jax.config import ConfigError  # noqa: E402


def _label(agent: dict, keys: list[str]) -> str:
    return ", ".join(str(agent[k]).upper() if isinstance(agent[k], str) else f"{k}={agent[k]}" for k in keys)


def panels_and_lines(meta: dict) -> tuple[str | None, list[str]]:
    """Which varied field makes the panels (batch size, as in the thesis) and which make the lines."""
    varied = [k for k in meta["varied"] if k != "seed"]
    panel = "batch_size" if "batch_size" in varied else None
    return panel, [k for k in varied if k != panel]


def curve_figure(meta: dict, curves: dict, value: str, ylabel: str, path: Path) -> Path:
    """Mean +- std of ``curves[value]`` over seeds and test episodes, per panel and line."""
    agents = meta["agents"]
    panel_key, line_keys = panels_and_lines(meta)
    panel_values = sorted({a[panel_key] for a in agents}) if panel_key else [None]
    fig, axes = plt.subplots(1, len(panel_values), figsize=(4.2 * len(panel_values), 3.8), squeeze=False,
                             sharey=True, layout="constrained")
    for ax, pv in zip(axes[0], panel_values):
        members = [i for i, a in enumerate(agents) if panel_key is None or a[panel_key] == pv]
        lines: dict[str, list[int]] = {}
        for i in members:
            lines.setdefault(_label(agents[i], line_keys), []).append(i)
        for label, idx in lines.items():
            x = curves["eval_episode"][idx[0]]
            keep = x > 0
            y = curves[value][idx][:, keep].astype(np.float64)  # agents x evals x test episodes
            y = y.transpose(1, 0, 2).reshape(keep.sum(), -1)
            mean, std = np.nanmean(y, axis=1), np.nanstd(y, axis=1)
            ax.plot(x[keep], mean, label=label or meta["grid"])
            ax.fill_between(x[keep], mean - std, mean + std, alpha=0.2)
        ax.set_title(f"{panel_key} = {pv}" if panel_key else meta["grid"])
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(4, len(labels)), fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def draw(run_dir: str | Path) -> list[Path]:
    """(Re)draw every figure of a run directory; returns the files written."""
    run_dir = Path(run_dir)
    meta = results.read_config(run_dir)
    if meta.get("task", "train") == "ou_study":
        from sles_jax import ou_study

        return ou_study.draw(run_dir, meta)
    if not (run_dir / "curves.npz").is_file():
        raise ConfigError(f"{str(run_dir)!r} has no curves.npz (the sweep did not finish)")
    with np.load(run_dir / "curves.npz") as f:
        curves = {k: f[k] for k in f.files}
    out = [curve_figure(meta, curves, "eval_return", "greedy test return", run_dir / "eval_return.png")]
    if meta["agents"][0]["env"] == "bitflip":
        curves["eval_solved"] = curves["eval_solved"].astype(np.float32)
        out.append(curve_figure(meta, curves, "eval_solved", "solved within n flips", run_dir / "eval_solved.png"))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sles_jax.figures", description=__doc__.split("\n")[0])
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    args = p.parse_args(argv)
    try:
        for run_dir in args.run_dirs:
            for path in draw(run_dir):
                print(path)
        return 0
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
