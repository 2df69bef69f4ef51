"""The thesis's learners and memories across its four tasks, as rliable aggregates scores over tasks (Agarwal et
al. 2021, "Deep reinforcement learning at the edge of the statistical precipice"): the interquartile mean (IQM)
and the mean of per-run scores, each with rliable's stratified-bootstrap 95 % interval (runs resampled within
each task).

The score of a run (a seed or attempt), all in [0, 1] so tasks weigh alike: on bit-flip (3.4.2, both rewards)
the share of the arm's (method, batch size, n) agents of that attempt that solved (``solved_share``), on the
pendulum (3.4.3, both rewards) the share of its last tests' steps held upright (``test_upright``).  These
summaries are descriptive: no claim reads them (the claims' intervals are ``stats.interval``, whose coverage
``tests/test_claims.py`` checks; a percentile bootstrap over 5 runs per task covers less than it says).

rliable is an optional dependency (``pip install ".[report]"``); without it the report says how to get it.
"""
from __future__ import annotations

import numpy as np

from sles_jax.thesis import measures
from sles_jax.thesis.claims import BF_NS, BF_S, PEND_NS, PEND_S
from sles_jax.thesis.measures import Arm, RunData, Unmeasurable

TASKS = ((BF_S, "solved_share"), (BF_NS, "solved_share"), (PEND_S, "test_upright"), (PEND_NS, "test_upright"))
GROUPS = (("DQN", {"algorithm": "dqn"}), ("DDQN", {"algorithm": "ddqn"}), ("DDPG", {"algorithm": "ddpg"}),
          ("EXPR", {"replay": "expr", "hindsight": "none"}), ("PPROP", {"replay": "pprop", "hindsight": "none"}),
          ("HER", {"replay": "expr", "hindsight": "her"}), ("HERGD", {"hindsight": "hergd"}))
REPS = 2000  # bootstrap draws (rliable's default is 50 000: seconds per group at 7 groups)
SEED = 0  # the bootstrap's generator: the same runs give the same intervals


def scores(runs: dict[str, RunData], where: dict) -> tuple[np.ndarray, list[str]]:
    """``[runs, tasks]``: per run the group's score on each task it was measured on, and the tasks' names; every
    task keeps its first ``k`` runs, ``k`` the fewest any task has (rliable's matrix has one run count: at the
    quick scale the pendulum's 5 seeds, so bit-flip keeps 5 of its attempts)."""
    columns, names = [], []
    for run, metric in TASKS:
        try:
            s = measures.sample(runs, Arm(run, metric, where))
        except Unmeasurable:
            continue
        columns.append(s.stat(np.arange(s.k)[:, None]))  # a mean sample's per-unit values: each unit drawn alone
        names.append(run)
    k = min((len(c) for c in columns), default=0)
    return np.stack([c[:k] for c in columns], axis=1) if columns else np.zeros((0, 0)), names


def _seeded(compute):
    """``compute()`` with NumPy's global generator seeded by :data:`SEED`, then restored: rliable 1.2's stratified
    bootstrap draws its indices from ``np.random.choice`` whatever ``random_state`` it is given."""
    saved = np.random.get_state()
    np.random.seed(SEED)
    try:
        return compute()
    finally:
        np.random.set_state(saved)


def table(runs: dict[str, RunData]) -> list[str]:
    """The report's section: one row per learner and per memory."""
    try:
        from rliable import library as rly, metrics
    except ImportError:
        return ["Not computed: rliable is not installed (`pip install \".[report]\"`)."]
    rows = ["| group | tasks | runs per task | IQM [95 %] | mean [95 %] |", "|---|---|---:|---|---|"]
    for name, where in GROUPS:
        x, tasks = scores(runs, where)
        if x.shape[0] < 2:
            continue
        point, interval = _seeded(lambda: rly.get_interval_estimates(
            {name: x}, lambda s: np.array([metrics.aggregate_iqm(s), metrics.aggregate_mean(s)]), reps=REPS))
        cells = [f"{point[name][i]:.3f} [{interval[name][0, i]:.3f}, {interval[name][1, i]:.3f}]" for i in (0, 1)]
        rows.append(f"| {name} | {', '.join(tasks)} | {x.shape[0]} | {cells[0]} | {cells[1]} |")
    return rows if len(rows) > 2 else ["Not computed: no learner or memory has two runs on any task here."]
