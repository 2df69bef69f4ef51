"""Presets (issue 46): a run naming only its env and learner takes the tuned row, records it, and ``preset=none``
gives the raw defaults; the thesis's tasks and every named grid are untouched."""
import csv
import json
from collections import defaultdict
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from scipy import stats

import sweeps
from sles_jax import Grid, run_sweep
from sles_jax.engine import presets
from sles_jax.engine.config import Config, ConfigError
from sles_jax.engine.grid import expand
from one_line import assert_one_line_error

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = sweeps.get("defaults")


def one(**overrides):
    return expand(DEFAULTS, overrides, seeds=1)[0]


def test_naming_env_and_learner_takes_the_tuned_row():
    c = one(env="gymnax:CartPole-v1", algorithm="ddqn")  # sweeps/gymnax_cartpole's choice, by hand
    assert (c.preset, c.episodes, c.capacity, c.lr, c.tau, c.batch_size, c.explore_steps) == \
        ("cartpole_ddqn", 200, 10_000, 1e-4, 0.005, 128, 20_000)
    assert c.steps_per_episode == 500 and c.reward == "env"  # the environment's own default_config()
    ppo = one(env="gymnax:CartPole-v1", algorithm="ppo")
    assert (ppo.preset, ppo.actors, ppo.episodes) == ("cartpole_ppo", 4, 250)
    assert one(env="gymnax:Pendulum-v1", algorithm="ppo").norm_obs is True


def test_the_grid_and_set_win_over_the_preset_and_none_gives_the_raw_defaults():
    assert one(env="gymnax:CartPole-v1", algorithm="ddqn", lr=3e-4).lr == 3e-4
    based = expand(Grid("g", "", base={"env": "gymnax:CartPole-v1", "algorithm": "ddqn", "capacity": 777}), seeds=1)[0]
    assert based.capacity == 777 and based.lr == 1e-4
    raw = one(env="gymnax:CartPole-v1", algorithm="ppo", preset="none")
    own = Config(env="gymnax:CartPole-v1", algorithm="ppo", steps_per_episode=500, reward="env")
    assert raw.preset == "none" and raw.replace(preset="auto") == own
    assert raw.actors == 8  # PPO's own default (algorithms/ppo.py DEFAULTS)


def test_a_run_that_sets_its_episodes_keeps_the_default_schedule():
    c = one(env="gymnax:CartPole-v1", algorithm="ddqn", episodes=4)
    assert (c.episodes, c.chunk_episodes, c.eval_every) == (4, 1, 1) and c.capacity == 10_000


def test_the_thesis_tasks_have_no_preset_and_named_grids_are_unchanged():
    for env in ("bitflip", "pendulum", "rover"):
        for algorithm in ("dqn", "ddqn", "ddpg", "td3", "sac", "ppo"):
            assert presets.of(env, algorithm) is None
    for name in sweeps.names():
        grid = sweeps.get(name)
        auto, none = expand(grid, seeds=1), expand(grid, {"preset": "none"}, seeds=1)
        assert [c.replace(preset="none") for c in auto] == none, name


def test_a_preset_for_another_pair_or_an_unknown_name_is_refused():
    with pytest.raises(ConfigError, match="it is for td3 on gymnax:Pendulum-v1, not ddqn on gymnax:CartPole-v1"):
        one(env="gymnax:CartPole-v1", algorithm="ddqn", preset="pendulum_td3")
    with pytest.raises(ConfigError, match="invalid preset 'nope': allowed are auto, none, cartpole_ddqn"):
        one(env="gymnax:CartPole-v1", preset="nope")


def test_cli_lists_presets_and_refuses_a_wrong_one_in_one_line(capsys):
    from sles_jax.sweep import main

    assert main(["--list", "presets"]) == 0
    out = capsys.readouterr().out
    for p in presets.PRESETS:
        assert f"{p.name} " in out and p.tuned in out and p.result in out
    assert main(["--grid", "defaults", "--set", "env=gymnax:Acrobot-v1", "--set", "preset=cartpole_ppo"]) == 2
    assert_one_line_error(capsys.readouterr().err, "invalid preset 'cartpole_ppo': it is for ppo")


def test_each_rows_result_quotes_what_its_seeds_reached_in_gymnasium():
    """Each row's ``result`` holds the mean of its seeds' held-out returns in ``benchmarks/results/presets/
    presets.csv`` (``python benchmarks/presets.py``) with the 95 % t interval, recomputed here with SciPy's t,
    and PASS exactly where the mean reaches the task's bar: Gymnasium's ``reward_threshold`` (Pendulum-v1 has
    none: -200, the bar the project judges it by)."""
    returns = defaultdict(list)
    with open(ROOT / "benchmarks/results/presets/presets.csv") as f:
        for row in csv.DictReader(f):
            returns[row["preset"]].append((row["judged_in"], float(row["mean_return"])))
    for p in presets.PRESETS:
        [judged_in] = {env for env, _ in returns[p.name]}
        v = np.array([r for _, r in returns[p.name]])
        half = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
        quoted = f"in {judged_in}: {v.mean():.1f} [{v.mean() - half:.1f}, {v.mean() + half:.1f}]"
        assert len(v) == 8 and quoted in p.result, p.name
        bar = gymnasium.spec(judged_in).reward_threshold
        bar = -200.0 if bar is None else bar
        assert ("PASS" if v.mean() >= bar else "FAIL") + f" (bar {bar:g})" in p.result, p.name


@pytest.mark.slow
def test_a_run_records_its_preset_and_the_values_it_set(tmp_path):
    res = run_sweep(DEFAULTS, out=tmp_path / "run", seeds=1, progress=False, checkpoint_every=None,
                    overrides={"env": "gymnax:CartPole-v1", "algorithm": "ddqn", "episodes": 1,
                               "steps_per_episode": 150, "hidden": (8, 8), "lr": 3e-4})
    meta = json.loads((Path(res.run_dir) / "config.json").read_text())
    [agent] = meta["agents"]
    assert agent["preset"] == "cartpole_ddqn" and agent["capacity"] == 10_000 and agent["lr"] == 3e-4
    assert meta["presets"] == {"cartpole_ddqn": {"gamma": 0.99, "eps_end": 0.05, "explore_steps": 20_000,
                                                 "batch_size": 128, "capacity": 10_000, "tau": 0.005,
                                                 "eval_episodes": 10, "keep_best": True}}
    raw = run_sweep(DEFAULTS, out=tmp_path / "raw", seeds=1, progress=False, checkpoint_every=None,
                    overrides={"env": "gymnax:CartPole-v1", "algorithm": "ddqn", "episodes": 1,
                               "steps_per_episode": 150, "hidden": (8, 8), "preset": "none"})
    meta = json.loads((Path(raw.run_dir) / "config.json").read_text())
    assert meta["presets"] == {} and meta["agents"][0]["preset"] == "none"
    assert meta["agents"][0]["capacity"] == Config.capacity
