"""The timing stage's sessions (``thesis/timing.py``): the first builds the programs, the later ones load them."""
import subprocess
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from sles_jax.engine import results
from sles_jax.engine.config import group_configs
from sles_jax.engine.train import make_train
from sles_jax.thesis import timing

BASE = {"env": "bitflip", "n": 3, "steps_per_episode": 20, "reward": "nonshaped", "hidden": (8, 8),
        "warmup_steps": 40}


def tiny_cases():
    return timing.cases("bitflip", BASE, ("dqn",), ("expr", "pprop"), (8,))


@pytest.mark.slow
def test_the_later_sessions_load_the_first_ones_programs_and_the_run_removes_them(tmp_path, monkeypatch, capfd):
    seen = []

    def session(command, env):  # each session in this process, as its own would run it
        args = command[command.index("sles_jax.thesis.timing") + 1:]
        programs = Path(args[args.index("--programs") + 1])
        seen.append(programs)
        timing.time_session(Path(args[0]), int(args[2]), int(args[4]), progress=False, programs=programs)
        return SimpleNamespace(returncode=0)

    monkeypatch.setattr(subprocess, "run", session)
    cache = Path(jax.config.jax_compilation_cache_dir)  # the suite's own (conftest)
    rows = timing.run(tmp_path / "t", tiny_cases(), repeats=2, progress=False, sessions=3)
    err = capfd.readouterr().err.splitlines()
    assert err[0].startswith("timing session 0: traced in")  # each phase as it ends
    assert any(line.startswith("timing session 1: loaded 2 in") for line in err)
    lines = [line for line in err if line.startswith("timing session") and " graphs " in line]  # and a summary
    assert len(lines) == 3 and "traced" in lines[0] and "compiled" in lines[0] and "saved" in lines[0]
    assert all("loaded" in line and "traced" not in line and "compiled" not in line for line in lines[1:])
    assert sorted({(r["graph"], r["session"], r["repeat"]) for r in rows}) == sorted(
        (timing._graph_name(c), s, r) for c in tiny_cases() for s in range(3) for r in range(2))
    assert all(float(r["seconds_per_episode"]) > 0 for r in rows)
    assert len(set(seen)) == 1 and seen[0].parent == cache / "sles-timing"  # a rerun finds them
    assert not seen[0].exists()  # the finished run removed them


@pytest.mark.full  # a further case of the loading the sessions' test above runs by default
@pytest.mark.slow
def test_loaded_programs_train_as_the_built_ones_and_a_cut_session_leaves_what_it_compiled(tmp_path):
    # cases no other test compiles: an executable this process loaded from JAX's cache (the suite's) would not
    # serialize its code on the CPU, which is why a session runs without that cache
    cases = timing.cases("bitflip", {**BASE, "hidden": (8, 4)}, ("dqn",), ("expr", "her"), (4,))
    built = timing.build(dict(enumerate(cases)), 2, {}, progress=False, folder=tmp_path)  # each saved as compiled
    state = {i: jax.device_get((p.carry, p.hp)) for i, p in built.items()}  # the chunks donate their carry
    loaded = timing.load(tmp_path, cases)
    assert sorted(loaded) == [0, 1] and [p.case for p in loaded.values()] == cases
    for i, (carry, hp) in state.items():  # the same first chunk from the same initial state
        want, got = (jax.device_get(program(jax.device_put(carry), jax.device_put(hp))) for program in (
            built[i].chunk, loaded[i].chunk))
        for x, y in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
            np.testing.assert_array_equal(x, y)
    (tmp_path / "case-1.pkl").unlink()  # a session cut before case 1 was compiled: the next builds case 1 only
    assert sorted(timing.load(tmp_path, cases)) == [0]
    assert timing.load(tmp_path, tiny_cases()) == {}  # saved for other cases: not theirs


def test_the_programs_folder_is_named_by_the_runs_config(tmp_path):
    for name, repeats in (("a", 2), ("b", 2), ("c", 3)):
        (tmp_path / name).mkdir()
        results.write_json(tmp_path / name / "config.json", {"cases": [], "repeats": repeats})
    folder = {n: timing.programs_folder(tmp_path / "cache", tmp_path / n) for n in "abc"}
    assert folder["a"] == folder["b"] != folder["c"]


@pytest.mark.slow
def test_on_an_accelerator_a_case_compiles_only_the_program_after_the_warm_up_and_learns_through_it(monkeypatch):
    monkeypatch.setenv("SLES_BRANCH_FREE", "1")  # the accelerator's programs, on the CPU
    [case] = timing.cases("bitflip", {**BASE, "hidden": (4, 8)}, ("dqn",), ("pprop",), (8,))  # samples an empty tree
    [(static, _, _)] = group_configs([timing._config(case, 1)])
    train = make_train(static)
    assert train.after_warmup is not None and timing.timed_program(train) is train.after_warmup
    compiles, compile = [], jax.stages.Lowered.compile
    monkeypatch.setattr(jax.stages.Lowered, "compile", lambda self, *a, **k: compiles.append(1) or compile(self, *a, **k))
    program = timing.build({0: case}, 1, {}, progress=False)[0]
    assert len(compiles) == 1  # not the warm-up's program beside it
    carry = program.carry
    for _ in range(timing.warmup_chunks(case) + 1):  # from the first step on, the memory filling
        carry, m = program.chunk(carry, program.hp)
    m = jax.device_get(m)
    assert not m["diverged"].any() and np.isfinite(m["loss"]).all() and (m["loss"] > 0).all()
