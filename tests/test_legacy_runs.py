"""Run directories written before the registry refactor (main at 34a52dc) still load, serve and export."""
import shutil
from pathlib import Path

import numpy as np
import pytest

from sles_jax import load_policy
from sles_jax.robot.export import exported, numpy_act
from sles_jax.thesis import figures

V0 = Path(__file__).parent / "data" / "run_dirs_v0"


@pytest.mark.parametrize("run, agents, obs_key", [("bits", 3, "bits_obs"), ("pend", 2, "pend_obs")])
def test_old_run_directory_loads_and_acts_as_it_did(run, agents, obs_key):
    expected = np.load(V0 / "expected_actions.npz")
    for i in range(agents):
        policy = load_policy(V0 / run, i)
        np.testing.assert_allclose(policy(expected[obs_key]), expected[f"{run}/{i}"], atol=1e-6)
        e = exported(V0 / run, i)  # the export reads the acting network through the learner's declaration
        np.testing.assert_allclose(numpy_act(e, expected[obs_key].astype(np.float32)).reshape(expected[f"{run}/{i}"].shape),
                                   expected[f"{run}/{i}"], atol=1e-4)


def test_old_run_directory_figures_redraw(tmp_path):
    run = shutil.copytree(V0 / "pend", tmp_path / "pend")
    assert [p.name for p in figures.draw(run)] == ["eval_return.png"]
