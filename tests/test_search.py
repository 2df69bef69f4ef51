"""Searches in one graph: PBT and successive-halving exchanges, one compilation, lineage, bad spaces."""
import csv
import dataclasses
import json
import shlex

import jax
import numpy as np
import pytest

from sles_jax import Choice, Grid, LogUniform, Space, Uniform
from sles_jax import search as front
from sles_jax import sweep as sweep_cli
from sles_jax.engine import exchange, results
from sles_jax.engine.config import Config, ConfigError, HParams, hparams, resolve_group, stack_hparams
from sles_jax.engine.grid import expand
from sles_jax.engine.search import Options, run_search
from sles_jax.engine.space import encode
from sles_jax.engine.train import make_train
from sles_jax.thesis import lineage as lineage_figure

TINY = {"env": "bitflip", "n": 4, "episodes": 6, "steps_per_episode": 10, "warmup_steps": 4, "hidden": (8, 8),
        "batch_size": 8, "eval_every": 1}
SPACE = Space({"lr": LogUniform(1e-4, 1e-2), "gamma": Uniform(0.9, 0.99), "batch_size": Choice((4, 8))})


def drawn(n, space=SPACE):
    """A space's coder around the tiny base config and ``n`` points drawn from it (no graph)."""
    coder, extremes = encode(space, Config(**TINY))
    return coder, extremes, np.asarray(coder.sample(jax.random.PRNGKey(0), n))


def initialised(n):
    """``n`` freshly initialised agents of a tiny bit-flip graph at ``drawn(n)``'s points."""
    coder, extremes, point = drawn(n)
    configs = [Config(**TINY).replace(seed=i, **coder.values(point[i])) for i in range(n)]
    static, resolved = resolve_group(configs + [configs[0].replace(**{k: v}) for k, v in extremes])
    hp = stack_hparams(resolved[:n])
    carry = make_train(static).init(hp, jax.vmap(jax.random.PRNGKey)(np.arange(n, dtype=np.uint32)))
    return coder, hp, point, carry.agents


def pbt(coder, score, point, seed=1, resample=0.0):
    """PBT's exchange as the search chunk runs it: compiled (op by op it is slower than compiling it)."""
    return jax.jit(lambda k, s, p: exchange.pbt(k, s, p, coder, 0.25, resample, (0.8, 1.2)))(
        jax.random.PRNGKey(seed), score, point)


def halving(coder, score, point, fresh, seed=2):
    return jax.jit(lambda k, s, p: exchange.halving(k, s, p, coder, 2, fresh))(jax.random.PRNGKey(seed), score, point)


def leaves(tree, i):
    return [np.asarray(x)[i] for x in jax.tree.leaves(tree)]


@pytest.mark.slow
def test_a_pbt_step_copies_exactly_the_intended_states_and_perturbs_only_the_searched_fields():
    coder, hp, point, agents = initialised(4)
    agents = agents._replace(diverged_at=np.array([-1, 7, -1, -1], np.int32))  # agent 1 had diverged
    score = np.array([3.0, 0.0, 2.0, 1.0], np.float32)  # quantile 1/4 of 4: agent 1 copies agent 0
    ex = pbt(coder, score, point)
    np.testing.assert_array_equal(ex.source, [0, 0, 2, 3])
    assert not np.asarray(ex.fresh).any()
    new = np.asarray(ex.point)
    np.testing.assert_array_equal(new[[0, 2, 3]], point[[0, 2, 3]])  # the others keep their hyperparameters
    lr, gamma, batch = new[1]
    assert any(np.isclose(lr, np.clip(point[0, 0] * f, 1e-4, 1e-2), rtol=1e-6) for f in (0.8, 1.2))
    assert any(np.isclose(gamma, np.clip(point[0, 1] * f, 0.9, 0.99), rtol=1e-6) for f in (0.8, 1.2))
    assert batch in {np.clip(point[0, 2] - 1, 0, 1), np.clip(point[0, 2] + 1, 0, 1)}  # a neighbouring choice

    after = exchange.apply(ex, exchange.Inherited.of(agents))
    for i, src in enumerate([0, 0, 2, 3]):  # learner (params, target, Adam) and exploration state, bit for bit
        for a, b in zip(leaves((after.learner, after.explore), i), leaves((agents.learner, agents.explore), src)):
            np.testing.assert_array_equal(a, b)
    assert not all(np.array_equal(a, b) for a, b in zip(leaves(agents.learner, 0), leaves(agents.learner, 1)))
    np.testing.assert_array_equal(after.diverged_at, [-1, -1, -1, -1])  # copying a healthy agent heals

    hp2 = coder.write(jax.tree.map(np.asarray, hp), ex.point)
    for name in hp._fields:  # only the searched per-agent arrays change, and only in the recipient's row
        before, now = np.asarray(getattr(hp, name)), np.asarray(getattr(hp2, name))
        np.testing.assert_array_equal(now[[0, 2, 3]], before[[0, 2, 3]])
        if name not in ("lr", "gamma", "batch_size"):
            np.testing.assert_array_equal(now, before)
    assert hp2.lr[1] == np.float32(lr) and hp2.batch_size[1] == (4, 8)[int(batch)]


def test_pbt_ranks_a_nan_score_lowest_and_draws_sources_from_the_top_quantile():
    coder, _, point = drawn(8)
    score = np.array([5, 6, np.nan, 7, 1, 2, 8, 3], np.float32)
    for seed in range(5):
        ex = pbt(coder, score, point, seed)
        source = np.asarray(ex.source)
        assert set(np.flatnonzero(source != np.arange(8))) == {2, 4}  # NaN and the lowest score
        assert set(source[[2, 4]]) <= {3, 6}  # the two best


@pytest.mark.parametrize("fresh", [True, False])
def test_a_halving_rung_replaces_all_but_the_best_half(fresh):
    coder, _, point = drawn(8)
    score = np.array([0, 7, 1, 6, 2, 5, 3, 4], np.float32)  # the best half: agents 1, 3, 5, 7
    ex = halving(coder, score, point, fresh)
    source, new = np.asarray(ex.source), np.asarray(ex.point)
    dropped, kept = [0, 2, 4, 6], [1, 3, 5, 7]
    np.testing.assert_array_equal(new[kept], point[kept])
    if fresh:
        np.testing.assert_array_equal(source, np.arange(8))
        np.testing.assert_array_equal(np.flatnonzero(ex.fresh), dropped)
        assert not np.isin(new[dropped], point).all()  # new draws
    else:
        assert not np.asarray(ex.fresh).any() and set(source[dropped]) <= set(kept)
        np.testing.assert_array_equal(new[dropped], point[source[dropped]])  # exact copies, nothing perturbed


def test_tied_scores_replace_nobody():
    """Early in a hard task every test may read the same: no evidence, so no copies and no fresh starts."""
    coder, _, point = drawn(8)
    tied = np.zeros(8, np.float32)
    for ex in (pbt(coder, tied, point, 0, resample=0.25), halving(coder, tied, point, True, 0),
               halving(coder, tied, point, False, 0)):
        np.testing.assert_array_equal(ex.source, np.arange(8))
        assert not np.asarray(ex.fresh).any()
        np.testing.assert_array_equal(ex.point, point)


def test_writing_points_into_hparams_agrees_with_the_config_code():
    """The graph's tables (a choice of algorithm sets DDQN's ``double``) give what ``hparams`` gives."""
    space = Space({"algorithm": Choice(("dqn", "ddqn")), "lr": LogUniform(1e-4, 1e-2), "batch_size": Uniform(4, 8),
                   "reward": Choice(("shaped", "nonshaped"))})
    coder, _, point = drawn(6, space)
    base = Config(**TINY)
    expect = stack_hparams([base.replace(seed=i, **coder.values(p)) for i, p in enumerate(point)])
    got = coder.write(jax.tree.map(np.asarray, stack_hparams([base.replace(seed=i) for i in range(6)])), point)
    for name in expect._fields:
        np.testing.assert_array_equal(np.asarray(getattr(got, name)), getattr(expect, name), err_msg=name)
    assert {c.algorithm for c in [base.replace(**coder.values(p)) for p in point]} == {"dqn", "ddqn"}


def tiny_grid(**base):
    return Grid(name="tiny_search", description="test", base={**TINY, **base})


def read_lineage(run_dir):
    with open(run_dir / "lineage.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    """A tiny PBT search with lr = 0 (no learner moves), run once for the module, then again with the same
    seed and with another: the reruns must reuse its executable."""
    root = tmp_path_factory.mktemp("search")
    grid, space = tiny_grid(lr=0.0), Space({"eps_end": Uniform(0.05, 0.5)})
    options = Options(method="pbt", agents=8, interval=2, quantile=0.25, resample=0.0, seed=3, retests=1)
    runs = [run_search(grid, space, dataclasses.replace(options, seed=seed), out=root / f"pbt-{i}", progress=False)
            for i, seed in enumerate((3, 3, 4))]
    return grid, runs


@pytest.mark.full  # a whole search: the module's fixture
def test_a_search_compiles_once_and_its_lineage_file_matches_the_copies_made(searched):
    """Each agent's final networks must be exactly those its recorded lineage started with (lr = 0): the
    file's copies are checked against the states themselves."""
    _, (res, _, _) = searched
    assert res.compile_count == 1
    rows = read_lineage(res.run_dir)
    copies = [r for r in rows if r["event"] == "copy"]
    assert copies and {int(r["episode"]) for r in copies} <= {2, 4}  # exchanges after episodes 2 and 4 only
    assert all(sum(int(r["episode"]) == e for r in copies) <= 2 for e in (2, 4))  # at most 1/4 of 8 each
    score = res.curves["score"]
    value = {}
    for r in rows:  # in order: the bottom quantile copies the top quantile, then perturbs the source's value
        if r["event"] == "copy":
            c = int(r["episode"]) // 2 - 1
            assert float(r["score"]) == score[int(r["agent"]), c] <= np.sort(score[:, c])[1]
            assert float(r["source_score"]) == score[int(r["source"]), c] >= np.sort(score[:, c])[-2]
            assert float(r["source_score"]) > float(r["score"])
            src, new = value[int(r["source"])], float(r["eps_end"])
            assert any(np.isclose(new, np.clip(src * f, 0.05, 0.5), rtol=1e-5) for f in (0.8, 1.2))
        value[int(r["agent"])] = float(r["eps_end"])
    assert value == pytest.approx({i: c.eps_end for i, c in enumerate(res.configs)})

    seeds = np.array([c.seed for c in res.configs], np.uint32)
    assert list(seeds) == list(range(3 * 8, 4 * 8))  # agent i's seed: base seed + search seed x agents + i
    static, resolved = resolve_group([c.replace(lr=0.0) for c in res.configs])
    start = make_train(static).init(stack_hparams(resolved), jax.vmap(jax.random.PRNGKey)(seeds)).agents.learner
    lineage = res.curves["lineage"][:, -1]
    assert len(set(lineage)) < 8  # some lineages took over
    for i in range(8):
        saved = results.load_params(res.run_dir, i)
        root = jax.tree.map(lambda x: np.asarray(x)[lineage[i]], start.params)
        for a, b in zip(jax.tree.leaves(saved), jax.tree.leaves(root)):
            np.testing.assert_array_equal(a, b, err_msg=f"agent {i}'s networks are not its lineage's first")
    meta = json.loads((res.run_dir / "config.json").read_text())
    assert meta["compile_count"] == 1 and meta["search"]["exchange_episodes"] == [2, 4]
    assert lineage_figure.draw(res.run_dir).stat().st_size > 0  # the figure of this lineage draws


@pytest.mark.slow
@pytest.mark.full  # two searches; the sweep's own switch (tests/test_off_policy.py) is in the default tier
def test_a_search_switches_to_the_accelerators_program_after_the_warm_up(monkeypatch, tmp_path):
    """``SLES_BRANCH_FREE=1`` on the CPU: a search of a graph with a warm-up compiles its chunk a second time
    over ``Train.after_warmup`` and runs it once the warm-up is over; the scores and curves match the CPU's
    program (a branch per step) within float32 rounding (a random search: no exchange for rounding to flip)."""
    grid = Grid(name="t", description="", base={**TINY, "warmup_steps": 25})  # chunks of 2 episodes: 2 warm
    options = Options(method="random", agents=4, interval=2, seed=1, retests=1)
    runs = {}
    for flag in ("0", "1"):
        monkeypatch.setenv("SLES_BRANCH_FREE", flag)
        runs[flag] = run_search(grid, Space({"lr": LogUniform(1e-4, 1e-2)}), options, out=tmp_path / flag,
                                progress=False)
        assert runs[flag].compile_count == 1 + int(flag)
    for k in ("score", "loss", "train_return", "eval_return"):
        np.testing.assert_allclose(runs["1"].curves[k], runs["0"].curves[k], rtol=1e-5, atol=1e-6, err_msg=k)


@pytest.mark.full
def test_same_seed_same_search_another_seed_another_and_no_recompilation(searched):
    _, (a, b, c) = searched
    assert (a.compile_count, b.compile_count, c.compile_count) == (1, 0, 0)  # seeds are data: one executable
    np.testing.assert_array_equal(a.curves["score"], b.curves["score"])
    assert read_lineage(a.run_dir) == read_lineage(b.run_dir) != read_lineage(c.run_dir)
    assert [r["eps_end"] for r in a.summary] != [r["eps_end"] for r in c.summary]


@pytest.mark.full
def test_the_best_agents_set_line_gives_its_config_in_a_plain_sweep(searched, monkeypatch):
    """The printed line, through the sweep CLI's own parsing, is the best agent's config: the same per-agent
    arrays bit for bit and the same static config (so the same graph)."""
    grid, (res, _, _) = searched
    import sweeps
    monkeypatch.setattr(sweeps, "get", lambda name: grid)
    asked = {}
    monkeypatch.setattr(sweep_cli, "run_sweep", lambda grid, **kw: asked.update(grid=grid, **kw))
    assert sweep_cli.main(shlex.split(res.set_line)[3:] + ["--no-progress"]) == 0
    (plain,) = expand(asked["grid"], asked["overrides"], asked["seeds"])
    best = res.configs[res.best]
    for name, x, y in zip(HParams._fields, hparams(plain), hparams(best)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=name)
    assert resolve_group([plain])[0] == resolve_group([best])[0]


BAD_SPACES = [
    ("lrr=log:1e-4,1e-2", "unknown config key 'lrr'"),
    ("hidden=choice:32,64", "'hidden': it is static"),
    ("episodes=uniform:10,20", "'episodes': it is static"),
    ("lr=uniform:0.1,0.1", "empty search range for lr"),
    ("gamma=uniform:0.99,0.9", "empty search range for gamma"),
    ("batch_size=choice:", "empty search choice for batch_size"),
    ("lr=log:0,1e-2", "log-uniform range for lr: its low bound 0 must be > 0"),
    ("tau=log:-1,0.1", "low bound -1 must be > 0"),
    ("gamma=uniform:0.9,1.5", "invalid gamma 1.5"),
    ("algorithm=choice:ddqn,ddpg", "needs another compiled graph"),
    ("reward=uniform:0,1", "a range needs a numeric field"),
    ("lr=1e-3", "--space expects key=choice"),
]


@pytest.mark.parametrize("spec,message", BAD_SPACES)
def test_bad_search_spaces_exit_2_with_one_line(tmp_path, capsys, spec, message):
    out = tmp_path / "never"
    rc = front.main(["--grid", "search_her_bitflip", "--space", spec, "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error: ") and "\n" not in err and message in err, err
    assert not out.exists()


def test_bad_search_options_exit_2(tmp_path, capsys):
    for argv in (["--method", "grid"], ["--agents", "1"], ["--budget", "7"], ["--interval", "7"],
                 ["--quantile", "0.7"], ["--method", "sha", "--interval", "10", "--set", "episodes=10"]):
        assert front.main(["--grid", "search_her_bitflip", *argv, "--no-progress"]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err, err
    with pytest.raises(ConfigError, match="has axes"):
        run_search(Grid(name="g", description="", base=TINY, axes={"lr": [1e-3, 1e-4]}), SPACE, out=tmp_path / "x")


@pytest.mark.full
def test_a_search_of_the_mjx_rover_runs_its_chunks_on_every_device(tmp_path):
    # the rover's MJX state holds empty arrays, which the search's step returns replicated; its next call takes
    # them sharded over the agents, so the search places the carry between calls as a sweep does
    base = {"env": "rover", "rover_backend": "mjx", "algorithm": "ddpg", "reward": "docking", "rover_agent": "real",
            "episodes": 4, "steps_per_episode": 8, "eval_every": 2, "eval_episodes": 1, "hidden": (8, 8),
            "batch_size": 4, "warmup_steps": 8}
    options = Options(method="pbt", agents=2 * len(jax.devices()), interval=2, seed=1, retests=1)
    res = run_search(Grid(name="r", description="", base=base), Space({"actor_lr": LogUniform(1e-5, 1e-3)}),
                     options, out=tmp_path / "r", progress=False)
    assert np.isfinite(res.curves["score"]).all()
