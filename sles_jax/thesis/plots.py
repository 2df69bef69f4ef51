"""Plot helpers every figure of the thesis's analyses shares: the seed band, titles and labels, text wrapping,
and the curve figure of figs 3.8, 3.9 and 4.17 (one panel per batch size, one line per method)."""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from sles_jax.thesis import stats


def subplots(*grid, figsize, layout="constrained", **kw):
    """``(figure, axes)`` as pyplot's ``subplots`` gives them, on a ``Figure`` of its own: no pyplot, so no
    backend is chosen or changed (a notebook's stays as it is) and nothing needs closing."""
    fig = Figure(figsize=figsize, layout=layout)
    return fig, fig.subplots(*grid, **kw)


def _label(agent: dict, keys: list[str]) -> str:
    return ", ".join(str(agent[k]).upper() if isinstance(agent[k], str) else f"{k}={agent[k]}" for k in keys)


def panels_and_lines(meta: dict) -> tuple[str | None, list[str]]:
    """Which varied field makes the panels (batch size, as in the thesis) and which make the lines."""
    varied = [k for k in meta["varied"] if k != "seed"]
    panel = "batch_size" if "batch_size" in varied else None
    return panel, [k for k in varied if k not in (panel, "max_batch")]


BAND = "95 % t interval of the mean over seeds (the report's interval)"


def seed_band(y: np.ndarray, bounds=(-np.inf, np.inf)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(mean, low, high)`` per evaluation of ``y`` (seeds x evals x test episodes): each seed's test
    episodes averaged first, the band the report's interval of a mean over k seeds (Student's t,
    ``mean +- t(0.975, k - 1) s / sqrt(k)``: ``thesis/stats.py``; none for one seed), clipped to the value's
    ``bounds``."""
    per_seed = np.nanmean(y.astype(np.float64), axis=-1)
    mean = np.nanmean(per_seed, axis=0)
    k = np.sum(np.isfinite(per_seed), axis=0)
    s = np.nanstd(per_seed, axis=0, ddof=1) if per_seed.shape[0] > 1 else np.zeros_like(mean)
    half = stats.t_half_width(s, k)
    return mean, np.maximum(mean - half, bounds[0]), np.minimum(mean + half, bounds[1])


UNITS = {"bitflip": "flips"}  # what an environment's steps are called, where not "steps"
SOLVED = {"bitflip": "share of tests solved within n flips", "pendulum": "share of tests reaching upright",
          "rover": "share of tests that charge"}


def value_label(meta: dict, value: str) -> str:
    """The y-axis label of a curve, with its unit (any environment; the thesis's have their own words)."""
    a = meta["agents"][0]
    if value == "eval_solved":
        return SOLVED.get(a["env"], "share of tests solved")
    return (f"greedy test return\n(sum of {a['reward']} rewards over {a['steps_per_episode']} "
            f"{UNITS.get(a['env'], 'steps')})")


def figure_title(meta: dict) -> str:
    """Environment, reward, n, seeds and budget of a run, and what the band means."""
    agents = meta["agents"]
    a = agents[0]
    what = {"bitflip": lambda: f"bit-flip, n = {'/'.join(map(str, sorted({x['n'] for x in agents})))}",
            "pendulum": lambda: f"pendulum, torque +-{a['max_torque']:g} N m",
            "rover": lambda: f"rover ({a['rover_backend']} backend)"}.get(a["env"], lambda: a["env"])()
    seeds = len({x["seed"] for x in agents})
    actors = f", {a['actors']} actors per agent" if a.get("actors", 1) > 1 else ""
    return (f"{what}, {a['reward']} reward, {seeds} seed(s){actors}, {a['episodes']} episodes x "
            f"{a['steps_per_episode']} {UNITS.get(a['env'], 'steps')}, {a['eval_episodes']} greedy test episode(s) "
            f"after every {a['eval_every']}. Line: mean over seeds of each seed's test mean; band: {BAND}")


def wrap(text: str, width_in: float, fontsize: float = 8) -> str:
    """``text`` broken into lines that fit a figure ``width_in`` inches wide at ``fontsize`` points."""
    return textwrap.fill(text, max(40, int(width_in * 72 / (0.55 * fontsize))))


def curve_figure(meta: dict, curves: dict, value: str, ylabel: str, path: Path, bounds=(-np.inf, np.inf)) -> Path:
    """Mean and :func:`seed_band` of ``curves[value]`` per panel and line (a rate's ``bounds``: 0, 1)."""
    agents = meta["agents"]
    panel_key, line_keys = panels_and_lines(meta)
    panel_values = sorted({a[panel_key] for a in agents}) if panel_key else [None]
    width = max(8.0, 4.6 * len(panel_values) + 1)
    fig, axes = subplots(1, len(panel_values), figsize=(width, 4.6), squeeze=False, sharey=True,
                             layout="constrained")
    for ax, pv in zip(axes[0], panel_values):
        members = [i for i, a in enumerate(agents) if panel_key is None or a[panel_key] == pv]
        lines: dict[str, list[int]] = {}
        for i in members:
            lines.setdefault(_label(agents[i], line_keys), []).append(i)
        for label, idx in lines.items():
            x = curves["eval_episode"][idx[0]]
            keep = x > 0
            mean, low, high = seed_band(curves[value][idx][:, keep], bounds)
            ax.plot(x[keep], mean, label=label or meta["grid"])
            ax.fill_between(x[keep], low, high, alpha=0.2)
        ax.set_title(f"{panel_key} = {pv}" if panel_key else meta["grid"], fontsize=9)
        ax.set_xlabel("training episode")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    fig.suptitle(wrap(figure_title(meta), width), fontsize=8)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(4, len(labels)), fontsize=8)
    fig.savefig(path, dpi=110)
    return path
