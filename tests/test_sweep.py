"""The sweep runner end to end on tiny grids: one compilation, determinism, outputs, policies, learning."""
import csv
import json

import jax
import numpy as np
import pytest

from envs_mjx import bitflip
from sles_jax import Grid, load_policy, run_sweep

TINY = {"n": 4, "episodes": 3, "steps_per_episode": 20, "warmup_steps": 8, "hidden": (16, 16), "batch_size": 16}
METRICS = ("final_return", "best_return", "final_solved", "solved_episode", "train_return", "loss")


def sweep(tmp_path, name="g", base=None, axes=None, seeds=2, **kw):
    grid = Grid(name=name, description="test", base={**TINY, **(base or {})}, axes=axes or {}, seeds=seeds)
    return run_sweep(grid, out=tmp_path / name, progress=False, **kw)


def test_dynamic_fields_share_one_compilation(tmp_path):
    """The engine's one-compile promise, in the quick loop: at tiny shapes (2 episodes of 10 steps)."""
    axes = {"batch_size": [8, 16], "algorithm": ["dqn", "ddqn"], "lr": [1e-3, 3e-4], "n": [3, 5],
            "reward": ["shaped", "nonshaped"], "gamma": [0.9, 0.98]}
    res = sweep(tmp_path, axes=axes, seeds=1, base={"episodes": 2, "steps_per_episode": 10})
    assert res.compile_count == 1
    assert len(res.summary) == 2 * 2 * 2 * 2 * 2 * 2
    with open(res.run_dir / "summary.csv") as f:
        header = next(csv.reader(f))
    assert header[:9] == ["agent", "graph", "batch_size", "algorithm", "lr", "n", "reward", "gamma", "seed"]


@pytest.mark.full  # the quick loop's tests/test_fuse.py checks fused == separate bitwise on the same graphs' kind
@pytest.mark.slow
def test_static_groups_fuse_into_one_executable_and_equal_separate_graphs(tmp_path):
    """DDQN with 2 episodes beside DDPG with 3: two graphs, one compilation, and every agent's curves and
    parameters bit-for-bit those of the two graphs compiled and run one after the other (``fuse=False``)."""
    axes = {"method": [{"algorithm": "ddqn", "episodes": 2}, {"algorithm": "ddpg", "episodes": 3}]}
    fused = sweep(tmp_path, "fused", axes=axes, seeds=1)
    apart = sweep(tmp_path, "apart", axes=axes, seeds=1, fuse=False)
    meta = json.loads((fused.run_dir / "config.json").read_text())
    assert len(meta["graphs"]) == 2 and meta["batches"] == [[0, 1]]
    assert fused.compile_count == 1 and apart.compile_count == 2
    for k in fused.curves:
        np.testing.assert_array_equal(fused.curves[k], apart.curves[k], err_msg=k)
    for i in range(2):
        a, b = (np.load(r.run_dir / "params" / f"agent_{i:05d}.npz") for r in (fused, apart))
        assert all(np.array_equal(a[k], b[k]) for k in a.files)
    # curves of shorter runs are padded: the 2-episode agent has a NaN third episode
    short = [r["agent"] for r, c in zip(fused.summary, fused.configs) if c.episodes == 2]
    assert len(short) == 1 and np.isnan(fused.curves["train_return"][short, 2]).all()


@pytest.mark.slow
def test_same_seed_same_result_different_seed_different(tmp_path):
    a = sweep(tmp_path, "a", axes={"batch_size": [8, 16]})
    b = sweep(tmp_path, "b", axes={"batch_size": [8, 16]})
    c = sweep(tmp_path, "c", axes={"batch_size": [8, 16]}, overrides={"seed": 100})
    for k in a.curves:
        np.testing.assert_array_equal(a.curves[k], b.curves[k])
    assert [[r[m] for m in METRICS] for r in a.summary] == [[r[m] for m in METRICS] for r in b.summary]
    assert not np.array_equal(a.curves["loss"], c.curves["loss"])
    # seeds 0 and 1 of one grid point differ too
    assert not np.array_equal(a.curves["loss"][0], a.curves["loss"][1])


@pytest.mark.full
@pytest.mark.slow
def test_batch_size_as_data_matches_a_graph_compiled_for_it(tmp_path):
    """An agent with B = 8 inside a max_batch = 32 graph trains as it would in a graph built for 8."""
    mixed = sweep(tmp_path, "mixed", axes={"batch_size": [8, 32]}, seeds=1)
    alone = sweep(tmp_path, "alone", axes={"batch_size": [8]}, seeds=1)
    assert mixed.configs[0].max_batch == 32 and alone.configs[0].max_batch == 8
    np.testing.assert_allclose(mixed.curves["train_return"][0], alone.curves["train_return"][0], rtol=1e-5)
    np.testing.assert_allclose(mixed.curves["loss"][0], alone.curves["loss"][0], rtol=1e-3)
    p_mixed = np.load(mixed.run_dir / "params" / "agent_00000.npz")
    p_alone = np.load(alone.run_dir / "params" / "agent_00000.npz")
    for k in p_alone.files:
        np.testing.assert_allclose(p_mixed[k], p_alone[k], rtol=1e-4, atol=1e-5)


@pytest.mark.slow
def test_run_directory_contents_and_saved_policies(tmp_path):
    res = sweep(tmp_path, axes={"batch_size": [8, 16]}, base={"eval_every": 1})
    meta = json.loads((res.run_dir / "config.json").read_text())
    assert meta["grid"] == "g" and meta["compile_count"] == 1 and len(meta["agents"]) == 4
    assert meta["device"].startswith("cpu") and meta["versions"]["jax"]
    assert meta["agents"][0]["max_batch"] == 16 and meta["agents"][0]["explore_steps"] == 60
    curves = np.load(res.run_dir / "curves.npz")
    assert curves["eval_return"].shape == (4, 3, 1) and curves["train_return"].shape == (4, 3)
    assert len(list((res.run_dir / "params").glob("agent_*.npz"))) == 4
    for i, cfg in enumerate(res.configs):
        policy = load_policy(res.run_dir, i)
        params = bitflip.default_params(cfg.n, cfg.target_seed, cfg.n_max)
        state, obs = bitflip.reset(params, jax.random.PRNGKey(0))
        first = -1
        for t in range(cfg.steps_per_episode):
            state, obs, _ = bitflip.step(params, state, int(policy(np.asarray(obs))), None)
            if first < 0 and bool(bitflip.success(params, obs, params.target)):
                first = t + 1
        # the policy rebuilt from disk retraces the in-graph final evaluation
        assert first == curves["eval_steps_to_success"][i, -1, 0]


@pytest.mark.slow
def test_ddqn_learns_shaped_bitflip_n8(tmp_path):
    """Learning check: DDQN + EXPR + EG, shaped reward, n = 8, 12 episodes of 200 flips, 3 seeds.

    Control: the same agents with lr = 0 (in the same graph) never solve it.
    """
    grid = Grid(name="learn", description="", base={"n": 8, "episodes": 12, "batch_size": 64},
                axes={"lr": [1e-3, 0.0]}, seeds=3)
    res = run_sweep(grid, out=tmp_path / "learn", progress=False)
    learned = [r for r in res.summary if r["lr"] > 0]
    frozen = [r for r in res.summary if r["lr"] == 0]
    assert all(r["solved_episode"] != "" for r in learned), learned
    assert np.mean([r["final_solved"] for r in learned]) >= 2 / 3
    assert all(r["solved_episode"] == "" for r in frozen)



@pytest.mark.full
@pytest.mark.slow
def test_pendulum_grid_one_graph_per_family_and_figures(tmp_path):
    from sles_jax.thesis import figures
    from sweeps.pendulum_shaped import PLAIN as METHODS

    base = {"env": "pendulum", "episodes": 4, "steps_per_episode": 20, "eval_every": 2, "eval_episodes": 3,
            "warmup_steps": 8, "hidden": (16, 16), "max_torque": 2.0}
    res = run_sweep(Grid(name="pend", description="", base=base, axes={"method": METHODS, "batch_size": [8]},
                         seeds=1), out=tmp_path / "pend", progress=False)
    # two graphs (DDPG x {EGC, OU}; DQN, DDQN), each x EXPR/PPROP, compiled as one executable
    assert res.compile_count == 1 and len(res.summary) == 8
    assert len(json.loads((res.run_dir / "config.json").read_text())["graphs"]) == 2
    assert res.curves["eval_return"].shape == (8, 2, 3)
    assert {(c.algorithm, c.exploration, c.replay) for c in res.configs} == {
        (m["algorithm"], m["exploration"], m["replay"]) for m in METHODS}
    png = res.run_dir / "eval_return.png"
    assert png.stat().st_size > 10_000
    png.unlink()
    assert figures.main([str(res.run_dir)]) == 0 and png.is_file()
    ddpg_agent = next(i for i, c in enumerate(res.configs) if c.algorithm == "ddpg")
    torque = load_policy(res.run_dir, ddpg_agent)(np.array([1.0, 0.0, 0.0], np.float32))
    assert torque.shape == (1,) and abs(float(torque[0])) <= 2.0
    dqn_agent = next(i for i, c in enumerate(res.configs) if c.algorithm == "dqn")
    torques = load_policy(res.run_dir, dqn_agent)(np.zeros((5, 3), np.float32))
    assert torques.shape == (5, 1) and set(np.round(torques.ravel() / 0.2, 6)) <= set(range(-10, 11))


def test_seed_band_averages_test_episodes_first_and_respects_bounds():
    from sles_jax.thesis.plots import seed_band

    # 3 seeds x 1 evaluation x 4 test episodes: per-seed success 0, 0, 1 (hand-computed below)
    solved = np.array([[[0, 0, 0, 0]], [[0, 0, 0, 0]], [[1, 1, 1, 1]]], np.float32)
    mean, low, high = seed_band(solved, bounds=(0.0, 1.0))
    s = np.sqrt((2 * (1 / 3) ** 2 + (2 / 3) ** 2) / 2)  # sample std of (0, 0, 1): 0.577
    half = 4.302653 * s / np.sqrt(3)  # t(0.975, 2) = 4.3027 (tables): the report's interval of a 3-seed mean
    np.testing.assert_allclose(mean, [1 / 3])
    np.testing.assert_allclose(low, [0.0])  # 1/3 - 1.43 < 0: clipped to the rate's floor
    np.testing.assert_allclose(high, [1.0])  # 1/3 + 1.43 > 1: clipped to its ceiling
    mean, low, high = seed_band(solved)  # unbounded: the interval itself
    np.testing.assert_allclose([low[0], high[0]], [1 / 3 - half, 1 / 3 + half], rtol=1e-5)
    # seeds that agree have no band, however spread their test episodes are
    _, low, high = seed_band(np.array([[[0.0, 1.0]], [[1.0, 0.0]]]))
    np.testing.assert_allclose(low, high)


@pytest.mark.slow
def test_ou_study_reproduces_table_3_2(tmp_path, capsys):
    import sweeps

    res = run_sweep(sweeps.get("ou_params"), out=tmp_path / "ou", seeds=5, progress=False,
                    overrides={"steps_per_episode": 4000})
    ou = [r for r in res.summary if r["exploration"] == "ou"]
    assert [r["measured"] for r in ou] == [r["table_3_2"] for r in ou]
    assert "table 3.2 reproduced for 3/3 OU settings" in capsys.readouterr().out
    assert (res.run_dir / "fig_3_2_ou.png").is_file() and (res.run_dir / "fig_3_3_oua.png").is_file()
    with np.load(res.run_dir / "ou.npz") as f:  # 3 OU settings, 3 OUA settings x 3 readings of eq. 3.2
        assert f["hist"].shape == (12, 2000) and f["hist"][0].sum() == pytest.approx(4000)
        assert list(f["exploration"]) == ["ou"] * 3 + ["oua", "oua_feedback", "oua_overrun"] * 3
        assert f["window_abs"].shape == (12, 5, 20) and f["near_zero_runs"].shape == (12, 5)


@pytest.mark.full
@pytest.mark.slow
def test_random_search_runs_every_sample_in_one_graph(tmp_path, capsys):
    from sweeps import random_search_ddpg

    res = random_search_ddpg.main(["--configs", "6", "--episodes", "10", "--out", str(tmp_path / "rs")])
    assert res.compile_count == 1 and len(res.summary) == 6
    lrs = [c.actor_lr for c in res.configs]
    assert len(set(lrs)) == 6 and all(1e-5 <= x <= 1e-2 for x in lrs)
    assert "best 5 of 6" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.full  # the stage alone: tests/test_stages.py
@pytest.mark.parametrize("train_every", [1, 3])
def test_train_every_sets_the_number_of_gradient_steps(train_every):
    from sles_jax.engine.config import hparams, resolve_group
    from sles_jax.engine.train import make_train

    static, (cfg,) = resolve_group([bitflip_config(train_every=train_every)])
    train = make_train(static)
    hp = jax.tree.map(lambda x: jax.numpy.asarray(x)[None], hparams(cfg))
    carry, _ = train.chunk(train.init(hp, jax.random.split(jax.random.PRNGKey(0), 1)), hp)
    counts = {int(x[0]) for path, x in jax.tree_util.tree_leaves_with_path(carry.agents.learner.opt)
              if "count" in jax.tree_util.keystr(path)}
    steps = static.episodes * static.steps_per_episode
    expected = len([t for t in range(steps) if t >= static.warmup_steps and (t - static.warmup_steps) % train_every == 0])
    assert counts == {expected}


@pytest.mark.slow
@pytest.mark.full
@pytest.mark.parametrize("algorithm, hindsight", [("ddqn", "her"), ("ddpg", "none")])  # each learner, each input
def test_learning_sees_the_input_map(algorithm, hindsight):
    """With ``input_scale = input_shift = 0`` every network input is 0, so a learner that trains on the
    mapped inputs never moves its first-layer kernel; with the identity map it does.  (Each learner family and
    each input layout -- with and without the goal -- once: the other two pairings added 20 s of compiling.)"""
    from sles_jax.engine.config import hparams, resolve_group
    from sles_jax.engine.train import make_train

    def resolved(scale):
        cfg = bitflip_config(algorithm=algorithm, hindsight=hindsight, input_scale=scale, input_shift=0.0,
                             hidden=(16, 16))
        static, (cfg,) = resolve_group([cfg])
        return static, jax.tree.map(lambda x: jax.numpy.asarray(x)[None], hparams(cfg))

    train = make_train(resolved(0.0)[0])  # the input map is data: one graph serves both maps

    def first_kernel_change(scale):
        static, hp = resolved(scale)
        assert static == resolved(0.0)[0]
        start = train.init(hp, jax.random.split(jax.random.PRNGKey(0), 1))
        kernel = lambda c: [np.asarray(x) for p, x in jax.tree_util.tree_leaves_with_path(c.agents.learner.params)
                            if "Dense_0" in jax.tree_util.keystr(p) and "kernel" in jax.tree_util.keystr(p)]
        before = kernel(start)
        after = kernel(train.chunk(start, hp)[0])
        return max(np.abs(a - b).max() for a, b in zip(after, before))

    assert first_kernel_change(0.0) == 0.0
    assert first_kernel_change(1.0) > 0.0


def bitflip_config(**kw):
    from sles_jax.engine.config import Config

    return Config(**{**TINY, "chunk_episodes": 3, **kw})
