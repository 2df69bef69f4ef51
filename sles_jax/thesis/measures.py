"""Measurements over finished run directories, as resamplable samples (``stats.Sample``) for the claims.

An *arm* is a run, a metric and a selector ``where = {config field: value or
tuple of values}`` over the run's agents (OU study: over its processes;
timing: over its timed graphs).  The metrics:

* bit-flip protocol runs (3.4.2): ``success_rate`` and ``max_n`` of the
  sequential protocol (``stats.protocol_statistic``), averaged over the
  selected (method, batch size) cells; units are the attempts of every n.
* curve runs (pendulum 3.4.3, rover 4.4): ``test_return`` -- the mean greedy
  test return of the last ``LAST_TESTS`` tests (or of the tests up to
  ``episode``), and ``test_reached`` -- the share of those test episodes that
  reach the goal (pendulum within 1 degree of upright, rover charging);
  per seed, averaged over the selected agents of that seed; units are seeds.
* OU study (3.4.1): ``near_zero``, ``near_bounds`` (shares of |x| <= 0.1,
  >= 0.9), ``abs_change`` (mean |x| of the last quarter of the run minus the
  first), per run; ``late_rise`` -- the largest rise of the mean-over-runs |x|
  curve above its running minimum, relative to its first value.
* bit-flip protocol runs, apart from the protocol: ``solved_share`` -- per attempt
  (seed), the share of the selected agents (cells x n) that solved; ``solve_episode``
  -- per attempt, the mean over the selected agents that solved of the first test
  episode that solved (an attempt that solved none is no unit); units are seeds.
* curve runs with the env's test statistics: ``test_upright`` -- per seed, the share of test steps within 1
  degree of upright (pendulum; eq. 3.7's return rescaled, whatever the reward trained on), and ``test_spin``
  -- per seed, the share of test episodes in which the rover spun in place (:func:`spun`).
* curve runs: ``test_reached_best`` -- per seed, the largest share of test episodes
  that reached the goal in any one round of tests (what it once managed), averaged
  over the selected agents of the seed.
* OU study: ``end_level`` -- per run, mean |x| of the last window over the first's.
* timing runs (fig. 3.5): ``log_seconds`` -- the log of seconds per training
  episode of the selected graphs, averaged over graphs and over the rounds of a
  session (a process of its own, ``timing.py``), per session: the sessions are
  the units, so what differs between processes is in the interval (a run of one
  session falls back to its rounds as units); a difference of two arms is the
  log of their time ratio; unpaired.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from envs_mjx.pendulum import MAX_SPEED
from sles_jax.engine import results
from sles_jax.engine.config import ConfigError
from sles_jax.thesis import stats
from sles_jax.thesis.protocol import METHOD_KEYS

LAST_TESTS = 3


class Unmeasurable(Exception):
    """The run cannot decide this test (e.g. too short a horizon); the verdict is undecided, with the reason."""


@dataclass(frozen=True)
class Arm:
    run: str
    metric: str
    where: dict = field(default_factory=dict)
    episode: int | None = None  # curve metrics: the tests up to this episode instead of the last ones
    early: bool = False  # a run ending before ``episode`` may confirm the test (it held by then), never refute it
    minus: "Arm | None" = None  # a paired difference of two arms as one arm (an interaction)

    def label(self) -> str:
        parts = [f"{k}={'/'.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in self.where.items()]
        text = f"{self.metric}[{', '.join(parts) or 'all'}]" + (f" @ episode {self.episode}" if self.episode else "")
        return f"{text} - {self.minus.label()}" if self.minus else text


def matches(record: dict, where: dict) -> bool:
    return all(record.get(k) in (v if isinstance(v, tuple) else (v,)) for k, v in where.items())


class RunData:
    """One finished run directory, read lazily."""

    def __init__(self, name: str, run_dir: str | Path):
        self.name, self.dir = name, Path(run_dir)
        self.meta = results.read_config(self.dir)
        if not (self.dir / "summary.csv").is_file():
            raise ConfigError(f"{str(self.dir)!r} is incomplete (no summary.csv): resume it first")
        self.task = self.meta.get("task", "train")
        self.agents = self.meta["agents"]

    @cached_property
    def summary(self) -> list[dict]:
        return results.read_csv(self.dir / "summary.csv")

    @cached_property
    def curves(self) -> dict:
        with np.load(self.dir / "curves.npz") as f:
            return {k: f[k] for k in f.files}

    @cached_property
    def ou(self) -> dict:
        with np.load(self.dir / "ou.npz") as f:
            return {k: f[k] for k in f.files}

    @cached_property
    def timing(self) -> list[dict]:
        return results.read_csv(self.dir / "timing.csv")

    def select(self, where: dict) -> list[int]:
        chosen = [i for i, a in enumerate(self.agents) if matches(a, where)]
        if not chosen:
            raise Unmeasurable(f"no agent of run {self.name} matches {where}")
        return chosen


def sample(runs: dict[str, RunData], arm: Arm) -> stats.Sample:
    """The arm's measurement as a resamplable sample."""
    if arm.run not in runs:
        raise Unmeasurable(f"run {arm.run!r} is not available")
    run = runs[arm.run]
    s = METRICS[arm.metric](run, arm)
    if arm.minus is not None:
        other = sample(runs, arm.minus)
        if not stats.same_units(s, other):
            raise Unmeasurable(f"{arm.label()}: the two arms of the difference are not over the same units")
        s = stats.combine(s, other, np.subtract)
    return s


def _require_protocol(run: RunData, arm: Arm) -> None:
    if run.task != "bitflip_protocol":
        raise Unmeasurable(f"{arm.metric} needs a bit-flip protocol run; {run.name} is a {run.task} run")


def _protocol(run: RunData, arm: Arm) -> stats.Sample:
    _require_protocol(run, arm)
    chosen = run.select(arm.where)
    cells: dict[tuple, dict[int, dict[int, bool]]] = {}
    for i in chosen:
        a = run.agents[i]
        key = tuple(a.get(k) for k in METHOD_KEYS) + (a["batch_size"],)  # runs before a key lack it
        cells.setdefault(key, {}).setdefault(a["n"], {})[a["seed"]] = run.summary[i]["solved_episode"] != ""
    n_values = sorted({n for c in cells.values() for n in c})
    seeds = sorted({s for c in cells.values() for by_seed in c.values() for s in by_seed})
    if n_values != list(range(1, len(n_values) + 1)):
        raise Unmeasurable(f"run {run.name} does not cover n = 1 .. {max(n_values)}")
    try:
        success = np.array([[[c[n][s] for s in seeds] for n in n_values] for c in cells.values()])
    except KeyError:
        raise Unmeasurable(f"run {run.name}: not every cell has every n and attempt") from None
    return stats.protocol_sample(success, arm.metric, ("attempt", tuple(seeds), "n", len(n_values)),
                                 f"{len(seeds)} attempts per n, n = 1..{len(n_values)}, {len(cells)} cell(s)")


def _solved_share(run: RunData, arm: Arm) -> stats.Sample:
    """Per attempt (seed): the share of the selected agents (cells x n) that solved, with no stopping rule --
    how hard each n is, apart from the protocol's sequence."""
    _require_protocol(run, arm)
    by_seed: dict[int, list[bool]] = {}
    for i in run.select(arm.where):
        by_seed.setdefault(run.agents[i]["seed"], []).append(run.summary[i]["solved_episode"] != "")
    seeds = sorted(by_seed)
    return stats.mean_sample([np.mean(by_seed[s]) for s in seeds], ("seed", tuple(seeds)), "attempts",
                             proportion=True)


def _solve_episode(run: RunData, arm: Arm) -> stats.Sample:
    """Per attempt (seed): the mean first solving test episode of the selected agents that solved -- the
    training a solve took (thesis 3.4.2: "requires more training steps").  Unsolved agents are left out rather
    than counted at the budget, which would make a less consistent method look slower; an attempt that solved
    none is no unit (two arms then pair over the attempts both have, or not at all)."""
    _require_protocol(run, arm)
    by_seed: dict[int, list[float]] = {}
    for i in run.select(arm.where):
        if run.summary[i]["solved_episode"] != "":
            by_seed.setdefault(run.agents[i]["seed"], []).append(float(run.summary[i]["solved_episode"]))
    if len(by_seed) < 2:
        raise Unmeasurable(f"{arm.label()}: {len(by_seed)} attempt(s) solved, an interval needs 2")
    seeds = sorted(by_seed)
    return stats.mean_sample([np.mean(by_seed[s]) for s in seeds], ("seed", tuple(seeds)), "attempts that solved")


def _best_round(run: RunData, arm: Arm) -> stats.Sample:
    """Per seed: the largest share of a round's test episodes that reached the goal, over every round of tests
    of the run (what an agent once managed, whether or not it kept it), averaged over the seed's agents."""
    if run.task != "train":
        raise Unmeasurable(f"{arm.metric} needs a training run; {run.name} is a {run.task} run")
    chosen = run.select(arm.where)
    valid = run.curves["eval_episode"][chosen[0]] > 0
    best = run.curves["eval_solved"][chosen][:, valid].astype(np.float64).mean(axis=2).max(axis=1)
    by_seed: dict[int, list[float]] = {}
    for i, v in zip(chosen, best):
        by_seed.setdefault(run.agents[i]["seed"], []).append(v)
    seeds = sorted(by_seed)
    return stats.mean_sample([np.mean(by_seed[seed]) for seed in seeds], ("seed", tuple(seeds)), "seeds",
                             proportion=True)


def _tests(run: RunData, arm: Arm, chosen: list[int], value: str) -> np.ndarray:
    """Per agent: the metric over its selected tests (the last ones, or those up to ``arm.episode``)."""
    episodes = run.curves["eval_episode"][chosen[0]]
    valid = episodes > 0
    if arm.episode is not None:
        if episodes[valid].max() < arm.episode and not arm.early:
            raise Unmeasurable(f"needs tests up to episode {arm.episode}; run {run.name} ends at "
                               f"episode {episodes[valid].max()}")
        keep = valid & (episodes <= arm.episode)
        keep &= np.cumsum(keep[::-1])[::-1] <= LAST_TESTS  # the last LAST_TESTS tests up to that episode
    else:
        keep = valid & (np.cumsum(valid[::-1])[::-1] <= LAST_TESTS)
    curve = DERIVED[value][1](run) if value in DERIVED else run.curves[value]
    y = curve[chosen][:, keep].astype(np.float64)
    return y.mean(axis=(1, 2))


def _per_seed(run: RunData, arm: Arm, value: str, proportion: bool = False) -> stats.Sample:
    """Per seed: the mean over the seed's selected agents of curves.npz's ``value`` (or of the derived test
    curve :data:`DERIVED` names) over each agent's selected tests."""
    if run.task != "train":
        raise Unmeasurable(f"{arm.metric} needs a training run; {run.name} is a {run.task} run")
    chosen = run.select(arm.where)
    needs = DERIVED[value][0] if value in DERIVED else (value,)
    if missing := [k for k in needs if k not in run.curves]:
        raise Unmeasurable(f"{arm.metric} needs {', '.join(missing)} in {run.name}'s curves.npz, which its tests "
                           "did not record: delete the stage's run directory and rerun it (a finished stage is "
                           "reused)")
    per_agent = _tests(run, arm, chosen, value)
    by_seed: dict[int, list[float]] = {}
    for i, v in zip(chosen, per_agent):
        by_seed.setdefault(run.agents[i]["seed"], []).append(v)
    seeds = sorted(by_seed)
    what = "seeds" + (f", {len(chosen) // len(seeds)} agents each" if len(chosen) > len(seeds) else "")
    out = stats.mean_sample([np.mean(by_seed[seed]) for seed in seeds], ("seed", tuple(seeds)), what,
                            proportion=proportion)
    end = int(run.curves["eval_episode"][chosen[0]].max())
    if arm.episode is not None and end < arm.episode:
        short = f"the run ends at episode {end}, before the thesis's {arm.episode}"
        out = dataclasses.replace(out, count=f"{out.count}; {short}", short_of=short)
    return out


# A test episode spins in place: it nets at least SPIN_TURNS full turns of heading, one way, while staying on
# average within SPIN_RADIUS of where it started.  For scale (the kinematic real rover, slip 0.8): spinning at full
# wheel speed it turns about 1.43 rad/s with its centre on a circle of about 0.08 m, so 2 turns in a 50 s test is
# under a fifth of that rate, and 0.3 m (a tenth of the arena's side, 1.5 of its lengths) leaves a wide margin;
# driving across the arena takes it metres away.
SPIN_TURNS, SPIN_RADIUS = 2.0, 0.3


def spun(curves: dict) -> np.ndarray:
    """Per test episode of a rover run: whether the rover spun in place (thesis 4.4, "only learns to spin around
    its own axis"): its net turn (``eval_turn``, the mean signed heading change a step, times ``eval_steps``) at
    least :data:`SPIN_TURNS` full turns either way, its mean distance from its start (``eval_away``) within
    :data:`SPIN_RADIUS`."""
    net = np.abs(curves["eval_turn"] * curves["eval_steps"])
    return (net >= SPIN_TURNS * 2 * np.pi) & (curves["eval_away"] <= SPIN_RADIUS)


DERIVED = {  # a test curve computed from recorded ones: name -> (the curves it reads, how)
    "eval_spun": (("eval_turn", "eval_away", "eval_steps"), lambda run: spun(run.curves)),
}


def _ou_rows(run: RunData, arm: Arm) -> np.ndarray:
    if run.task != "ou_study":
        raise Unmeasurable(f"{arm.metric} needs the OU study; {run.name} is a {run.task} run")
    d = run.ou
    records = [{"process": str(p), "theta": float(t), "sigma": float(s)}
               for p, t, s in zip(d["exploration"], d["theta"], d["sigma"])]
    rows = [k for k, r in enumerate(records) if matches(r, arm.where)]
    if len(rows) != 1:
        raise Unmeasurable(f"OU study {run.name}: {arm.where} selects {len(rows)} settings, not one")
    return rows[0]


def _ou_share(key: str):
    def metric(run: RunData, arm: Arm) -> stats.Sample:
        v = run.ou[key][_ou_rows(run, arm)]
        return stats.mean_sample(v, ("run", len(v)), "runs")
    return metric


def _ou_abs_change(run: RunData, arm: Arm) -> stats.Sample:
    w = run.ou["window_abs"][_ou_rows(run, arm)]
    quarter = max(1, w.shape[1] // 4)
    return stats.mean_sample(w[:, -quarter:].mean(axis=1) - w[:, :quarter].mean(axis=1), ("run", len(w)), "runs")


def _ou_late_rise(run: RunData, arm: Arm) -> stats.Sample:
    w = run.ou["window_abs"][_ou_rows(run, arm)]

    def rise(runs):
        curve = runs.mean(axis=-2)  # [B, windows]: mean over the resampled runs
        return (curve - np.minimum.accumulate(curve, axis=-1)).max(axis=-1) / curve[:, 0]

    return stats.resampled(w, rise, ("run", len(w)), f"{len(w)} runs")


def _ou_end_level(run: RunData, arm: Arm) -> stats.Sample:
    """Per run: mean |x| of the last window over that of the first -- how much noise is left at the end."""
    w = run.ou["window_abs"][_ou_rows(run, arm)]
    return stats.mean_sample(w[:, -1] / w[:, 0], ("run", len(w)), "runs")


def _log_seconds(run: RunData, arm: Arm) -> stats.Sample:
    if run.task != "timing":
        raise Unmeasurable(f"{arm.metric} needs a timing run; {run.name} is a {run.task} run")
    rows = [r for r in run.timing if matches({**r, "batch_size": int(r["batch_size"])}, arm.where)]
    if not rows:
        raise Unmeasurable(f"no timed graph of {run.name} matches {arm.where}")
    return timing_sample(rows)


def timing_sample(rows: list[dict]) -> stats.Sample:
    """The mean log seconds per episode of the rows' graphs as a sample over timing sessions (module
    docstring): per session, the mean over graphs of each graph's mean over the session's rounds."""
    cells: dict[tuple, list[float]] = {}  # (session, graph) -> log seconds of its rounds
    for r in rows:
        cells.setdefault((int(r.get("session") or 0), r["graph"]), []).append(np.log(float(r["seconds_per_episode"])))
    sessions, graphs = sorted({s for s, _ in cells}), sorted({g for _, g in cells})
    if len(sessions) == 1:  # one process: its rounds are the units (the session effect is not in the interval)
        repeats = min(len(v) for v in cells.values())
        values = np.mean([cells[sessions[0], g][:repeats] for g in graphs], axis=0)
        return stats.mean_sample(values, ("repeats of", tuple(graphs)), f"timed repeats x {len(graphs)} graph(s), "
                                                                         "one session")
    values = [np.mean([np.mean(cells[s, g]) for g in graphs if (s, g) in cells]) for s in sessions]
    return stats.mean_sample(values, ("sessions of", tuple(graphs)),
                             f"timing sessions (processes) x {len(graphs)} graph(s)")


def value_range(run: RunData, metric: str) -> float:
    """The span a measure can take, for margins stated as a share of it ("quite same" within 5 %): shares and
    success rates 1; a pendulum test return ``steps x`` the span of one step's reward (shaped, eq. 3.6: the
    largest cost ``pi^2 + 0.1 * 8^2 + 0.001 * max_torque^2``; non-shaped, eq. 3.7: from -1 to +1)."""
    if metric in ("success_rate", "test_reached", "test_reached_best", "solved_share", "test_upright", "test_spin"):
        return 1.0
    agent = run.agents[0]
    if metric == "test_return" and agent.get("env") == "pendulum":
        per_step = (np.pi ** 2 + 0.1 * MAX_SPEED ** 2 + 0.001 * float(agent["max_torque"]) ** 2
                    if agent["reward"] == "shaped" else 2.0)
        return float(agent["steps_per_episode"] * per_step)
    raise Unmeasurable(f"no range is defined for {metric} on run {run.name}")


METRICS = {
    "success_rate": _protocol, "max_n": _protocol,
    "test_return": lambda run, arm: _per_seed(run, arm, "eval_return"),
    "test_reached": lambda run, arm: _per_seed(run, arm, "eval_solved", proportion=True),
    "test_upright": lambda run, arm: _per_seed(run, arm, "eval_upright", proportion=True),
    "test_spin": lambda run, arm: _per_seed(run, arm, "eval_spun", proportion=True),
    "near_zero": _ou_share("near_zero_runs"), "near_bounds": _ou_share("at_bounds_runs"),
    "abs_change": _ou_abs_change, "late_rise": _ou_late_rise, "end_level": _ou_end_level,
    "solved_share": _solved_share, "solve_episode": _solve_episode, "test_reached_best": _best_round,
    "log_seconds": _log_seconds,
}
