"""The OU / OUA parameter study (thesis 3.4.1, figs 3.2 and 3.3, table 3.2).

Only the exploration noise is recorded: each agent runs the exploration
method it would use in training (``algorithms/exploration.py``) on a zero
action for ``steps_per_episode`` steps, so the values are the noise clipped
to the action range [-1, 1].  Per (process, theta, sigma) setting: a
histogram over [-1, 1] in bins of 0.001 averaged over the seeds (the thesis:
50 runs), the value over time of the first run, and per run the share of
values near zero (|x| <= 0.1), near the bounds (|x| >= 0.9) and the mean |x|
in each twentieth of the run (what the claims of ``claims.py`` test).

Beside every OUA setting the study records two other readings of eq. 3.2
(noise-study options, never training methods), with the same seeds:

* ``oua_feedback`` -- the annealed, clipped value is fed back as the process's
  state: ``a_t = clip(f(t) (a_{t-1} + theta (mu - a_{t-1}) + sigma eps_t))``;
  the thesis blames the late rise of fig. 3.3 on "an OU process uses the previous
  outputted value", which is this reading.
* ``oua_overrun`` -- ``f(t) = 1 - t / T`` left unclamped with ``T`` half the run, so
  f turns negative and |f| grows again (an annealing horizon shorter than the run).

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
import numpy as np

from algorithms import exploration
from sles_jax.engine import results
from sles_jax.engine.config import ConfigError, stack_hparams
from sles_jax.thesis.plots import subplots

BINS = np.linspace(-1.0, 1.0, 2001)  # 2000 bins of 0.001
WINDOWS = 20  # mean |x| per twentieth of the run
NEAR_ZERO, NEAR_BOUNDS = 0.1, 0.9
READINGS = {"oua": "eq. 3.2 as printed (training)", "oua_feedback": "annealed value fed back",
            "oua_overrun": "f(t) past its horizon"}


def _key(hp, t):
    return jax.random.fold_in(jax.random.PRNGKey(hp.seed), t)


def noise_series(hp, steps: int) -> jax.Array:
    """``[agents, steps]`` exploration outputs on a zero action, each agent from its own seed."""

    def one(hp):
        def step(x, t):
            a, x = exploration.CONTINUOUS_NOISE.act(x, _key(hp, t), jnp.zeros(1), None, hp, t)
            return x, a[0]

        return jax.lax.scan(step, exploration.CONTINUOUS_NOISE.init(1), jnp.arange(steps))[1]

    return jax.jit(jax.vmap(one))(hp)


def reading_series(hp, steps: int, reading: str) -> jax.Array:
    """``[agents, steps]`` of an OUA reading other than the training method's (see the module docstring)."""

    def one(hp):
        def feedback(a, t):
            a = jnp.clip(exploration.annealing(hp, t) * exploration.ou_step(a, _key(hp, t), hp.ou_theta, hp.ou_mu,
                                                                             hp.ou_sigma), -1.0, 1.0)
            return a, a

        def overrun(x, t):
            x = exploration.ou_step(x, _key(hp, t), hp.ou_theta, hp.ou_mu, hp.ou_sigma)
            return x, jnp.clip((1.0 - 2.0 * t / hp.explore_steps) * x, -1.0, 1.0)

        fn = {"oua_feedback": feedback, "oua_overrun": overrun}[reading]
        return jax.lax.scan(fn, jnp.float32(0.0), jnp.arange(steps))[1]

    return jax.jit(jax.vmap(one))(hp)


def measured_class(at_bounds: float) -> str:
    return "abrupt control" if at_bounds >= 0.05 else "entire control range" if at_bounds >= 0.01 else "fine control"


def thesis_class(theta: float, sigma: float) -> str:
    """Table 3.2's rule; 'theta ~ sigma' within 0.05."""
    if abs(theta - sigma) <= 0.05:
        return "entire control range"
    return "fine control" if theta > sigma else "abrupt control"


def run(configs, run_dir: Path) -> list[dict]:
    """Simulate every agent's noise (and the OUA readings), write ``ou.npz``, ``summary.csv``; return the summary."""
    steps = configs[0].steps_per_episode
    hp = jax.device_put(stack_hparams(configs))
    values = {"train": np.asarray(noise_series(hp, steps))}
    settings: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        settings.setdefault((c.exploration, c.ou_theta, c.ou_sigma), []).append(i)
        if c.exploration == "oua":
            for reading in list(READINGS)[1:]:
                settings.setdefault((reading, c.ou_theta, c.ou_sigma), []).append(i)
    for reading in READINGS:
        if reading != "oua" and any(k[0] == reading for k in settings):
            values[reading] = np.asarray(reading_series(hp, steps, reading))
    rows, arrays = [], {k: [] for k in ("hist", "series", "near_zero_runs", "at_bounds_runs", "window_abs")}
    for (process, theta, sigma), idx in settings.items():
        v = values["train" if process in ("ou", "oua") else process][idx]
        a = np.abs(v)
        arrays["hist"].append(np.mean([np.histogram(row, BINS)[0] for row in v], axis=0))
        arrays["series"].append(v[0])
        arrays["near_zero_runs"].append(np.mean(a <= NEAR_ZERO, axis=1))
        arrays["at_bounds_runs"].append(np.mean(a >= NEAR_BOUNDS, axis=1))
        arrays["window_abs"].append(a[:, : steps - steps % WINDOWS].reshape(len(idx), WINDOWS, -1).mean(axis=2))
        at_bounds = float(np.mean(a >= 0.999))
        quarters = a.reshape(len(idx), 4, -1).mean(axis=(0, 2))
        rows.append({"exploration": process, "ou_theta": theta, "ou_sigma": sigma, "runs": len(idx),
                     "std": float(v.std()), "near_zero": float(np.mean(a <= NEAR_ZERO)), "at_bounds": at_bounds,
                     "mean_abs_by_quarter": " ".join(f"{q:.3f}" for q in quarters),
                     "measured": measured_class(at_bounds) if process == "ou" else "",
                     "table_3_2": thesis_class(theta, sigma) if process == "ou" else ""})
    results.write_npz(run_dir / "ou.npz", {
        **{k: np.asarray(v) for k, v in arrays.items()}, "bins": BINS,
        "exploration": np.array([r["exploration"] for r in rows]),
        "theta": np.array([r["ou_theta"] for r in rows]), "sigma": np.array([r["ou_sigma"] for r in rows])})
    results.write_csv(run_dir / "summary.csv", rows)
    print_table(rows)
    return rows


def print_table(rows: list[dict]) -> None:
    print(f"{'process':<12} {'theta':>5} {'sigma':>5} {'std':>6} {'|x|<=0.1':>9} {'at +-1':>7}  "
          "measured / table 3.2")
    for r in rows:
        verdict = (f"{r['measured']} / {r['table_3_2']}" if r["exploration"] == "ou"
                   else f"mean |x| by quarter of the horizon: {r['mean_abs_by_quarter']}")
        print(f"{r['exploration']:<12} {r['ou_theta']:>5} {r['ou_sigma']:>5} {r['std']:>6.3f} "
              f"{r['near_zero']:>9.1%} {r['at_bounds']:>7.1%}  {verdict}")
    ou = [r for r in rows if r["exploration"] == "ou"]
    agree = sum(r["measured"] == r["table_3_2"] for r in ou)
    print(f"table 3.2 reproduced for {agree}/{len(ou)} OU settings: theta > sigma fine control, "
          "theta < sigma abrupt control, theta ~ sigma entire control range")


def draw(run_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Fig. 3.2 (OU) and fig. 3.3 (OUA): counted values and value over time, one row per setting;
    fig. 3.3 adds the mean |noise| over time of the three OUA readings, +- one std over runs."""
    path = run_dir / "ou.npz"
    if not path.is_file():
        raise ConfigError(f"{str(run_dir)!r} has no ou.npz (the OU study did not finish)")
    with np.load(path) as f:
        d = {k: f[k] for k in f.files}
    steps = len(d["series"][0])
    out_dir = Path(out_dir or run_dir)
    centers = 0.5 * (d["bins"][1:] + d["bins"][:-1])
    out = []
    for method, fig_name, number in (("ou", "fig_3_2_ou.png", "3.2"), ("oua", "fig_3_3_oua.png", "3.3")):
        rows = np.flatnonzero(d["exploration"] == method)
        if not len(rows):
            continue
        cols = 3 if method == "oua" else 2
        fig, axes = subplots(len(rows), cols, figsize=(4.2 * cols, 2.7 * len(rows)), squeeze=False,
                                 layout="constrained")
        for ax_row, r in zip(axes, rows):
            setting = f"theta={d['theta'][r]:g}, sigma={d['sigma'][r]:g}"
            ax_h, ax_t = ax_row[0], ax_row[1]
            ax_h.plot(centers, d["hist"][r], lw=0.6)
            ax_h.set_yscale("log")
            ax_h.set_title(f"{method.upper()} {setting}: counted values", fontsize=9)
            ax_h.set_xlabel("noise value (action units)")
            ax_h.set_ylabel(f"count per 0.001 bin\n(mean of {len(d['near_zero_runs'][r])} runs)", fontsize=8)
            ax_t.plot(d["series"][r], lw=0.4)
            ax_t.set_ylim(-1.05, 1.05)
            ax_t.set_title(f"{method.upper()} {setting}: value over time (run 1)", fontsize=9)
            ax_t.set_xlabel("step")
            ax_t.set_ylabel("noise value (action units)", fontsize=8)
            if cols == 3:
                ax_r = ax_row[2]
                x = (np.arange(d["window_abs"].shape[-1]) + 0.5) * steps / d["window_abs"].shape[-1]
                for reading, label in READINGS.items():
                    [k] = np.flatnonzero((d["exploration"] == reading) & (d["theta"] == d["theta"][r])
                                         & (d["sigma"] == d["sigma"][r]))
                    w = d["window_abs"][k]
                    mean, std = w.mean(axis=0), w.std(axis=0)
                    ax_r.plot(x, mean, label=label)
                    ax_r.fill_between(x, mean - std, mean + std, alpha=0.2)
                ax_r.set_title(f"OUA {setting}: mean |noise| over time", fontsize=9)
                ax_r.set_xlabel("step")
                ax_r.set_ylabel("mean |noise| (band: +- 1 std over runs)", fontsize=8)
                ax_r.legend(fontsize=7)
        fig.suptitle(f"fig {number}: {method.upper()} noise alone on a zero action, clipped to [-1, 1], "
                     f"{steps:,} steps, {len(d['near_zero_runs'][rows[0]])} runs per setting", fontsize=10)
        fig.savefig(out_dir / fig_name, dpi=110)
        out.append(out_dir / fig_name)
    return out
