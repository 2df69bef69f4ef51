"""``python -m sles_jax.reproduce``: the plan, bad input, and the report end to end on a tiny run."""
import dataclasses
import json
from pathlib import Path

import pytest

import sweeps
from sles_jax.engine import results
from sles_jax.thesis import claims, reproduce, timing
from sles_jax.reproduce import main
from sles_jax.thesis.reproduce import Stage, per_batch_graphs
from one_line import assert_one_line_error

TINY = {"hidden": (16, 16), "warmup_steps": 8}


def tiny_stages():
    """Every stage the report reads, at a few seconds of training each."""
    def only(grid, keep):
        return dataclasses.replace(grid, axes={**grid.axes, "method": [m for m in grid.axes["method"] if keep(m)]})

    bitflip = per_batch_graphs(only(sweeps.get("bitflip_shaped"), lambda m: m["algorithm"] == "ddqn"
                                    and m["hindsight"] in ("none", "her")), (16,))
    pendulum = per_batch_graphs(only(sweeps.get("pendulum_shaped"), lambda m: m["algorithm"] == "ddpg"), (16,))
    base = {**TINY, "env": "bitflip", "n": 3, "n_max": 3, "steps_per_episode": 20, "eval_every": 1,
            "reward": "nonshaped"}
    return [
        Stage("ou_params", "tiny OU study", sweeps.get("ou_params"), {"steps_per_episode": 400}, 5),
        Stage("timing", "tiny timing", timing_cases=tuple(timing.cases("bitflip", base, ("dqn",), ("expr", "pprop"),
                                                                       (16, 32))), timing_repeats=2,
              timing_sessions=2),
        Stage("bitflip_shaped", "tiny protocol", bitflip, {**TINY, "n_max": 3, "episodes": 2, "steps_per_episode": 20},
              5),
        Stage("pendulum_shaped", "tiny pendulum", pendulum, {**TINY, "episodes": 2, "steps_per_episode": 30,
                                                             "eval_every": 1, "eval_episodes": 2}, 2),
        Stage("rover", "tiny rover", sweeps.get("rover_quick"), {**TINY, "episodes": 2, "steps_per_episode": 20,
                                                                 "eval_every": 1, "eval_episodes": 1,
                                                                 "warmup_steps": 10, "chunk_episodes": 1,
                                                                 "batch_size": 16}, 1),
    ]


def test_quick_scale_compares_methods_on_five_seeds_or_attempts():
    for stage in reproduce.stages("quick"):
        if stage.grid is not None:
            assert (stage.seeds or stage.grid.seeds) >= 5, stage.name


@pytest.mark.full
def test_dry_run_prints_every_stage_with_agents_memory_and_projected_time(capsys):
    assert main(["--scale", "quick", "--dry-run"]) == 0
    out = capsys.readouterr().out
    for stage in reproduce.stages("quick"):
        assert f"] {stage.name}: " in out
    assert "1,200 agents" in out and "largest graph" in out and "projected in all" in out
    # the thesis's protocol (its memory estimates are what make its dry run slow): 15 methods x 4 batch sizes x
    # n = 1..32 x 5 attempts
    thesis = {s.name: s for s in reproduce.stages("thesis")}
    assert sum(a for a, _ in reproduce.plan(thesis["bitflip_nonshaped"], with_memory=False).graphs) == 9600


@pytest.mark.parametrize("argv, needle", [
    (["--scale", "huge"], "invalid --scale 'huge': allowed are quick, thesis"),
    (["--dry-run"], "the following arguments are required: --scale"),
    (["--scale", "quick", "--from", "/nonexistent"], "is not a run directory"),
])
def test_bad_input_is_one_line_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert_one_line_error(err, needle)


def test_from_refuses_a_run_no_stage_needs(tmp_path, capsys):
    run = tmp_path / "other"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"grid": "batch_sizes", "agents": [{"env": "bitflip"}],
                                                 "graphs": [{"static": {}, "agents": [0]}]}))
    assert main(["--scale", "quick", "--from", str(run), "--dry-run"]) == 2
    assert "is a 'batch_sizes' run: no stage needs it" in capsys.readouterr().err


def report_of(out, stages):
    """The report of ``stages`` in ``out``: REPORT.md's path (the bootstrap at 1 000 draws: the report's 4 000
    only narrow the noise of its se)."""
    from sles_jax.thesis import stats

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stats, "N_BOOT", 1000)
        return reproduce.reproduce("quick", out, only=stages, progress=False)


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    """The report of :func:`tiny_stages`: ``(its folder, REPORT.md)``."""
    out = tmp_path_factory.mktemp("report") / "rep"
    return out, report_of(out, tiny_stages())


def check_report_end_to_end(out, path, stages, figures):
    """The report of ``stages`` names every claim, shows ``figures``, decides something (the OU study decides at
    any size), and a rerun trains nothing and writes the same report."""
    text = path.read_text()
    assert f"**{len(claims.CLAIMS)} claims: " in text
    for c in claims.CLAIMS:
        assert f". {c.id.replace('_', '-')}: " in text
    for fig in figures:
        assert (out / "figures" / fig).is_file() and f"(figures/{fig})" in text
    rows = results.read_csv(out / "claims.csv")
    assert {r["claim"] for r in rows} == {c.id for c in claims.CLAIMS}
    assert any(r["verdict"] != "undecided" for r in rows)
    before = {p: p.stat().st_mtime for p in (out / "runs").rglob("summary.csv")}
    assert before
    again = report_of(out, stages)
    assert {p: p.stat().st_mtime for p in (out / "runs").rglob("summary.csv")} == before
    timed = ("wall time", " min |", "* `python -m sles_jax.reproduce")  # the lines that hold times: one per invocation
    strip = lambda t: [line for line in t.splitlines() if not any(w in line for w in timed)]  # noqa: E731
    assert strip(again.read_text()) == strip(text)


@pytest.mark.slow
def test_report_end_to_end_at_its_smallest(tmp_path):
    """The default tier's case: the OU study and the bit-flip protocol only (every other stage's claims read
    'not run'), the whole report around them, and its rerun."""
    stages = [s for s in tiny_stages() if s.name in ("ou_params", "bitflip_shaped")]
    out = tmp_path / "rep"
    check_report_end_to_end(out, report_of(out, stages), stages,
                            ("fig_3_2_ou.png", "fig_3_3_oua.png", "fig_3_6_success_shaped.png"))


@pytest.mark.full
def test_report_end_to_end_on_a_tiny_run_and_a_rerun_reuses_it(tiny_report):
    out, path = tiny_report
    check_report_end_to_end(out, path, tiny_stages(),
                            ("fig_3_2_ou.png", "fig_3_3_oua.png", "fig_3_5_training_time.png",
                             "fig_3_6_success_shaped.png", "fig_3_8_pendulum_shaped.png", "fig_4_17_rover.png",
                             "fig_4_18_trajectory.png", "fig_4_19_reward_map.png"))
    # --from puts a finished run in a stage's place
    assert reproduce.read_from([out / "runs" / "rover"]) == {"rover": out / "runs" / "rover"}
    # the timing stage ran 2 sessions (processes) of 2 rounds each, and its claims read the sessions as units
    rows = results.read_csv(out / "runs" / "timing" / "timing.csv")
    assert sorted({(int(r["session"]), int(r["repeat"])) for r in rows}) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert any("2 timing sessions (processes)" in r["units"] for r in results.read_csv(out / "claims.csv"))


@pytest.mark.full
def test_second_stage_decides_on_fresh_seeds(tiny_report, monkeypatch):
    """``--decide`` on the finished tiny report: one claim forced to take 3 fresh attempts runs its stage from
    seed 1000 and is decided on that run alone; every other undecided claim is listed with its limit; a rerun
    resumes the plan, and another budget is refused."""
    from sles_jax.engine.config import ConfigError
    from sles_jax.thesis import decide, stats

    monkeypatch.setattr(stats, "N_BOOT", 1000)
    out = tiny_report[0]

    real = decide.need
    forced = "bf_s_her_worse"
    monkeypatch.setattr(decide, "need", lambda r, z, cap, scale="thesis": decide.Need(r, decide.TAKEN, 3)
                        if r.claim.id == forced else dataclasses.replace(real(r, z, cap, scale), limit=decide.CAP))
    path = decide.decide(out, "quick", 600.0, 8, stages=tiny_stages(), progress=False)
    meta = results.read_config(out / "decide" / "runs" / "bitflip_shaped")
    assert sorted({a["seed"] for a in meta["agents"]}) == [1000, 1001, 1002]
    rows = results.read_csv(out / "decide" / "decide.csv")
    [mine] = {r["fresh_final"] for r in rows if r["claim"] == forced}
    assert mine in ("agrees", "disagrees", "undecided")
    assert all(r["fresh_final"] == "" and r["limit"] == "cap" for r in rows if r["claim"] != forced)
    first = {r["claim"] for r in results.read_csv(out / "claims.csv") if r["claim_verdict"] == "undecided"
             and r["kind"] != claims.SANITY and r["claim"] in {c.id for c in claims.CLAIMS}}
    assert {r["claim"] for r in rows} <= first and forced in path.read_text()
    summary = out / "decide" / "runs" / "bitflip_shaped" / "summary.csv"
    before = summary.stat().st_mtime
    decide.decide(out, "quick", 600.0, 8, stages=tiny_stages(), progress=False)
    assert summary.stat().st_mtime == before  # resumed: nothing trained again
    with pytest.raises(ConfigError, match="was planned with --budget-min 10 --max-units 8"):
        decide.decide(out, "quick", 900.0, 8, stages=tiny_stages(), progress=False)


def test_a_second_block_refuses_what_is_not_a_finished_reproduction(tmp_path, capsys):
    from benchmarks import second_block

    assert second_block.main(["--report", str(tmp_path), "--stage", "rover", "--out", str(tmp_path / "o")]) == 2
    assert_one_line_error(capsys.readouterr().err, "is not a reproduction directory (no reproduce.json)")
    (tmp_path / "reproduce.json").write_text('{"scale": "quick"}')
    assert second_block.main(["--report", str(tmp_path), "--stage", "timing", "--out", str(tmp_path / "o")]) == 2
    assert_one_line_error(capsys.readouterr().err, "invalid --stage 'timing': allowed are ou_params, bitflip_shaped")
    assert second_block.main(["--report", str(tmp_path), "--stage", "rover", "--out", str(tmp_path / "o")]) == 2
    assert_one_line_error(capsys.readouterr().err, "has no finished 'rover' run")
    assert not (tmp_path / "o").exists()  # nothing written


@pytest.mark.parametrize("cache", [None, "CACHE"])
def test_timing_sessions_share_their_programs_in_the_invoking_processs_compilation_cache(tmp_path, monkeypatch,
                                                                                          cache):
    """Every timing session is handed one folder for its programs (the first saves them, the later ones load
    them): in the invoking process's compilation cache, so that a rerun finds them, or a temporary one where it
    has none; and no session uses JAX's cache itself (SLES_COMPILE_CACHE=off)."""
    import subprocess
    from types import SimpleNamespace

    import jax

    envs = []

    def session(command, env):  # what a session leaves: its rows
        envs.append({**env, "programs": Path(command[command.index("--programs") + 1])})
        results.write_csv(tmp_path / "t" / "timing.csv", [{"graph": "g", "session": len(envs) - 1, "repeat": 0}])
        return SimpleNamespace(returncode=0)

    monkeypatch.setattr(subprocess, "run", session)
    before = jax.config.jax_compilation_cache_dir
    folder = None if cache is None else str(tmp_path / cache)
    jax.config.update("jax_compilation_cache_dir", folder)
    try:
        case = timing.cases("bitflip", {"env": "bitflip", "n": 3, "steps_per_episode": 20, "reward": "nonshaped"},
                            ("dqn",), ("expr",), (16,))
        timing.run(tmp_path / "t", case, repeats=1, progress=False, sessions=2)
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    assert [e["SLES_COMPILE_CACHE"] for e in envs] == ["off"] * 2
    assert envs[0]["programs"] == envs[1]["programs"]
    assert (envs[0]["programs"].parent == tmp_path / cache / "sles-timing") if cache else (
        tmp_path not in envs[0]["programs"].parents)
