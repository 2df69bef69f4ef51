"""The report's across-task summary (``sles_jax/thesis/across.py``): the per-run scores it hands rliable, read back
from hand-built run directories (``thesis_world``), rliable's IQM against SciPy's 25 %-trimmed mean of the same
scores, and the report's line where rliable is missing."""
import numpy as np
import pytest
import scipy.stats

import thesis_world
from sles_jax.thesis import across
from sles_jax.thesis.measures import RunData


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("world")
    return {name: RunData(name, d) for name, d in thesis_world.build(root, "thesis").items()}


def test_scores_are_each_tasks_per_run_values(runs):
    """DDPG's pendulum columns are its per-seed shares of upright test steps (0.7 shaped, 0.1 non-shaped, +-0.02
    in the hand-built world); its bit-flip columns the share of its agents of each attempt that solved."""
    x, tasks = across.scores(runs, {"algorithm": "ddpg"})
    assert tasks == [name for name, _ in across.TASKS] and x.shape == (thesis_world.SEEDS, 4)  # the fewest runs: the pendulum's seeds
    np.testing.assert_allclose(x[:, 2], 0.7, atol=0.02)
    np.testing.assert_allclose(x[:, 3], 0.1, atol=0.02)
    run = runs["bitflip_shaped"]
    ddpg = [i for i, a in enumerate(run.agents) if a["algorithm"] == "ddpg"]
    seeds = sorted({run.agents[i]["seed"] for i in ddpg})
    by_hand = [np.mean([run.summary[i]["solved_episode"] != "" for i in ddpg if run.agents[i]["seed"] == s])
               for s in seeds]
    np.testing.assert_allclose(x[:, 0], by_hand[:len(x)])


def test_table_gives_rliables_iqm_of_those_scores_with_an_interval_around_it(runs):
    """The wiring: each row's IQM is the 25 %-trimmed mean of that group's scores, all runs and tasks pooled (SciPy's
    trim_mean, which rliable's aggregate_iqm calls: this checks which scores reach it, in which columns, and how
    the row prints them), its mean theirs, each inside its interval; the same runs give the same table, and
    NumPy's global generator, which rliable's bootstrap draws from, is left as it was."""
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    rows = across.table(runs)
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    assert rows == across.table(runs)
    by_group = {r.split(" | ")[0].strip("| "): r for r in rows[2:]}
    assert set(by_group) == {name for name, _ in across.GROUPS}
    for name, where in across.GROUPS:
        x, _ = across.scores(runs, where)
        iqm, mean = by_group[name].split(" | ")[3:5]
        for cell, expected in ((iqm, scipy.stats.trim_mean(x.ravel(), 0.25)), (mean.rstrip(" |"), x.mean())):
            value, low, high = map(float, cell.replace("[", "").replace("]", "").replace(",", "").split())
            assert value == pytest.approx(expected, abs=5e-4)
            assert low <= value <= high and low < high


def test_without_rliable_the_report_says_how_to_install_it(runs, hide_module):
    hide_module("rliable")
    assert across.table(runs) == ["Not computed: rliable is not installed (`pip install \".[report]\"`)."]
