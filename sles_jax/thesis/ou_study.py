"""The OU / OUA parameter study (thesis 3.4.1, figs 3.2 and 3.3, table 3.2).

Only the exploration noise is recorded: each agent runs the exploration
method it would use in training (``algorithms/exploration.py``) on a zero
action for ``steps_per_episode`` steps, so the values are the noise clipped
to the action range [-1, 1].  Per (method, theta, sigma) setting: a histogram
over [-1, 1] in bins of 0.001 averaged over the seeds (the thesis: 50 runs),
and the value over time of the first run.

Table 3.2's conclusion is re-derived from the measured spread of the OU
settings: the share of values at the clip boundaries (|x| >= 0.999) decides
the class -- >= 5 %: abrupt control, 1-5 %: entire control range, < 1 %:
fine control -- and is printed beside the thesis's rule (theta > sigma fine,
theta < sigma abrupt, theta ~ sigma entire range).
"""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from algorithms import exploration  # noqa: E402
from sles_jax.engine import results  # noqa: E402
from sles_jax.engine.config import stack_hparams  # noqa: E402

BINS = np.linspace(-1.0, 1.0, 2001)  # 2000 bins of 0.001


def noise_series(hp, steps: int) -> jax.Array:
    """``[agents, steps]`` exploration outputs on a zero action, each agent from its own seed."""

    def one(hp):
        def step(x, t):
            key = jax.random.fold_in(jax.random.PRNGKey(hp.seed), t)
            a, x = exploration.CONTINUOUS_NOISE.act(x, key, jnp.zeros(1), None, hp, t)
            return x, a[0]

        return jax.lax.scan(step, exploration.CONTINUOUS_NOISE.init(1), jnp.arange(steps))[1]

    return jax.jit(jax.vmap(one))(hp)


def measured_class(at_bounds: float) -> str:
    return "abrupt control" if at_bounds >= 0.05 else "entire control range" if at_bounds >= 0.01 else "fine control"


def thesis_class(theta: float, sigma: float) -> str:
    """Table 3.2's rule; 'theta ~ sigma' within 0.05."""
    if abs(theta - sigma) <= 0.05:
        return "entire control range"
    return "fine control" if theta > sigma else "abrupt control"


def run(configs, run_dir: Path) -> list[dict]:
    """Simulate every agent's noise, write ``ou.npz``, ``summary.csv`` and the figures; return the summary."""
    steps = configs[0].steps_per_episode
    values = np.asarray(noise_series(jax.device_put(stack_hparams(configs)), steps))
    settings: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        settings.setdefault((c.exploration, c.ou_theta, c.ou_sigma), []).append(i)
    rows, hists, series = [], [], []
    for (method, theta, sigma), idx in settings.items():
        v = values[idx]
        hists.append(np.mean([np.histogram(row, BINS)[0] for row in v], axis=0))
        series.append(v[0])
        at_bounds = float(np.mean(np.abs(v) >= 0.999))
        quarters = np.abs(v).reshape(len(idx), 4, -1).mean(axis=(0, 2))
        rows.append({"exploration": method, "ou_theta": theta, "ou_sigma": sigma, "runs": len(idx),
                     "std": float(v.std()), "near_zero": float(np.mean(np.abs(v) <= 0.1)), "at_bounds": at_bounds,
                     "mean_abs_by_quarter": " ".join(f"{q:.3f}" for q in quarters),
                     "measured": measured_class(at_bounds) if method == "ou" else "",
                     "table_3_2": thesis_class(theta, sigma) if method == "ou" else ""})
    results.write_npz(run_dir / "ou.npz", {
        "hist": np.asarray(hists), "bins": BINS, "series": np.asarray(series),
        "exploration": np.array([r["exploration"] for r in rows]),
        "theta": np.array([r["ou_theta"] for r in rows]), "sigma": np.array([r["ou_sigma"] for r in rows])})
    results.write_csv(run_dir / "summary.csv", rows)
    print_table(rows)
    return rows


def print_table(rows: list[dict]) -> None:
    print(f"{'method':<6} {'theta':>5} {'sigma':>5} {'std':>6} {'|x|<=0.1':>9} {'at +-1':>7}  measured / table 3.2")
    for r in rows:
        verdict = (f"{r['measured']} / {r['table_3_2']}" if r["exploration"] == "ou"
                   else f"mean |x| by quarter of the horizon: {r['mean_abs_by_quarter']}")
        print(f"{r['exploration']:<6} {r['ou_theta']:>5} {r['ou_sigma']:>5} {r['std']:>6.3f} "
              f"{r['near_zero']:>9.1%} {r['at_bounds']:>7.1%}  {verdict}")
    ou = [r for r in rows if r["exploration"] == "ou"]
    agree = sum(r["measured"] == r["table_3_2"] for r in ou)
    print(f"table 3.2 reproduced for {agree}/{len(ou)} OU settings: theta > sigma fine control, "
          "theta < sigma abrupt control, theta ~ sigma entire control range")


def draw(run_dir: Path, meta: dict) -> list[Path]:
    """Figs 3.2 (OU) and 3.3 (OUA): counted values and value over time, one row per setting."""
    with np.load(run_dir / "ou.npz") as f:
        d = {k: f[k] for k in f.files}
    out = []
    for method, fig_name in (("ou", "fig_3_2_ou.png"), ("oua", "fig_3_3_oua.png")):
        rows = np.flatnonzero(d["exploration"] == method)
        if not len(rows):
            continue
        fig, axes = plt.subplots(len(rows), 2, figsize=(9, 2.4 * len(rows)), squeeze=False)
        centers = 0.5 * (d["bins"][1:] + d["bins"][:-1])
        for (ax_h, ax_t), r in zip(axes, rows):
            title = f"{method.upper()} theta={d['theta'][r]:g} sigma={d['sigma'][r]:g}"
            ax_h.plot(centers, d["hist"][r], lw=0.6)
            ax_h.set_yscale("log")
            ax_h.set_title(f"{title}: counted values", fontsize=9)
            ax_t.plot(d["series"][r], lw=0.4)
            ax_t.set_ylim(-1.05, 1.05)
            ax_t.set_title(f"{title}: value over time", fontsize=9)
        fig.tight_layout()
        fig.savefig(run_dir / fig_name, dpi=110)
        plt.close(fig)
        out.append(run_dir / fig_name)
    return out
