"""Figures that stand alone (axis labels, titles) and ``figures`` refusing what is not a finished, matching run."""
import shutil
from pathlib import Path

import matplotlib.figure
import numpy as np
import pytest

from sles_jax import Grid, run_sweep
from sles_jax.thesis import figures, protocol, rover_figures, timing
from sles_jax.thesis.figures import main
from one_line import assert_one_line_error

DATA = Path(__file__).parent / "data" / "run_dirs_v0"


@pytest.fixture
def saved_figures(monkeypatch):
    """Every matplotlib figure saved while the test runs."""
    saved = []
    original = matplotlib.figure.Figure.savefig

    def record(self, *args, **kwargs):
        saved.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    return saved


def assert_labelled(figs):
    assert figs
    for fig in figs:
        title = fig._suptitle.get_text() if fig._suptitle else ""
        for ax in fig.axes:
            if ax.get_label() == "<colorbar>":
                assert ax.get_ylabel() or ax.get_xlabel()
                continue
            assert ax.get_xlabel() and ax.get_ylabel(), (ax.get_title(), title)
            assert ax.get_title() or title


@pytest.fixture(scope="module")
def ou_run(tmp_path_factory):
    import sweeps

    return run_sweep(sweeps.get("ou_params"), out=tmp_path_factory.mktemp("ou") / "ou", seeds=3, progress=False,
                     overrides={"steps_per_episode": 400}).run_dir


@pytest.mark.slow
def test_ou_figures_are_labelled_and_show_the_oua_readings(ou_run, tmp_path, saved_figures):
    paths = figures.draw(ou_run, tmp_path)
    assert sorted(p.name for p in paths) == ["fig_3_2_ou.png", "fig_3_3_oua.png"]
    assert_labelled(saved_figures)
    legends = [t.get_text() for ax in saved_figures[1].axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert {"eq. 3.2 as printed (training)", "annealed value fed back", "f(t) past its horizon"} <= set(legends)


def test_curve_figures_name_environment_seeds_and_band(tmp_path, saved_figures):
    run = tmp_path / "bits"
    shutil.copytree(DATA / "bits", run)
    figures.draw(run, tmp_path)
    assert_labelled(saved_figures)
    title = saved_figures[0]._suptitle.get_text()
    assert "bit-flip, n = 5, shaped reward" in title and "1 seed(s)" in title and "band: 95 % t interval of the mean over seeds" in title
    assert "flips" in saved_figures[0].axes[0].get_ylabel()


def test_protocol_rover_and_timing_figures_are_labelled(tmp_path, saved_figures):
    rows = [{"method": m, "batch_size": b, "success_rate": 0.5, "success_low": 0.3, "success_high": 0.7,
             "train_time_s": 1.0, "episodes_per_attempt": 3.0} for m in ("DQN, EXPR", "DDPG, HER") for b in (16, 128)]
    meta = {"agents": [{"reward": "shaped", "n_max": 4, "episodes": 6, "steps_per_episode": 200, "seed": s}
                       for s in range(5)]}
    protocol.draw(tmp_path, rows, meta)
    rover_figures.draw_reward_maps(tmp_path / "map.png")
    timed = [{"env": "bitflip", "reward": "nonshaped", "family": f, "memory": m, "batch_size": b,
              "seconds_per_episode": 0.01} for f in ("dqn", "ddpg") for m in timing.MEMORIES for b in (16, 128)]
    timing.draw_fig_3_5(tmp_path / "t.png", timed, rows, "fig 3.5")
    assert_labelled(saved_figures)


def test_ideal_reward_map_is_the_thesis_table_4_19c():
    """Fig. 4.19(c): 100 at the station, -1 next to it, one less per cell away (the Chebyshev distance)."""
    m = rover_figures.ideal_reward_map()[::-1]  # top row first, as the thesis prints it
    assert (m == 100).sum() == 1
    np.testing.assert_array_equal(m[0], [-8, -7, -6, -5, -4, -3, -2, -1, -1, -1])
    np.testing.assert_array_equal(m[-1], [-8] * 10)
    np.testing.assert_array_equal(m[:, 0], [-8] * 10)


def one_line_error(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert_one_line_error(err, needle)


def test_figures_on_an_interrupted_run_says_so_in_one_line(tmp_path, capsys):
    run = tmp_path / "bits"
    shutil.copytree(DATA / "bits", run)
    (run / "summary.csv").unlink()  # what a killed sweep leaves: config.json, partial/, no results yet
    (run / "curves.npz").unlink()
    one_line_error(capsys, [str(run)], "is incomplete (no summary.csv)")
    one_line_error(capsys, ["--best", str(run)], "is incomplete (no summary.csv)")


def test_figures_best_on_an_ou_study_says_so_in_one_line(ou_run, capsys):
    one_line_error(capsys, ["--best", str(ou_run)], "is a ou_study run: table 3.3 needs bit-flip or pendulum")


@pytest.mark.full  # the plain run's case above stays
def test_figures_on_an_interrupted_protocol_run_says_so_in_one_line(tmp_path, capsys):
    grid = Grid(name="proto", description="", base={"env": "bitflip", "episodes": 2, "steps_per_episode": 8,
                                                    "hidden": (8, 8), "warmup_steps": 4, "n_max": 2,
                                                    "batch_size": 8}, seeds=1,
                task="bitflip_protocol")
    run = run_sweep(grid, out=tmp_path / "proto", progress=False, checkpoint_every=None).run_dir
    capsys.readouterr()
    (run / "protocol.csv").unlink()
    one_line_error(capsys, [str(run)], "has no protocol.csv")
    (run / "summary.csv").unlink()
    one_line_error(capsys, [str(run)], "is incomplete")
