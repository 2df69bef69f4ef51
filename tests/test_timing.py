"""The timing stage's sessions (``thesis/timing.py``): the first builds the programs, the later ones load them."""
import subprocess
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np

from sles_jax.engine import results
from sles_jax.thesis import timing

BASE = {"env": "bitflip", "n": 3, "steps_per_episode": 20, "reward": "nonshaped", "hidden": (8, 8),
        "warmup_steps": 40}


def tiny_cases():
    return timing.cases("bitflip", BASE, ("dqn",), ("expr", "pprop"), (8,))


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
    lines = [line for line in capfd.readouterr().err.splitlines() if line.startswith("timing session")]
    assert len(lines) == 3 and "traced" in lines[0] and "compiled" in lines[0] and "saved" in lines[0]
    assert all("loaded" in line and "traced" not in line and "compiled" not in line for line in lines[1:])
    assert sorted({(r["graph"], r["session"], r["repeat"]) for r in rows}) == sorted(
        (timing._graph_name(c), s, r) for c in tiny_cases() for s in range(3) for r in range(2))
    assert all(float(r["seconds_per_episode"]) > 0 for r in rows)
    assert len(set(seen)) == 1 and seen[0].parent == cache / "sles-timing"  # a rerun finds them
    assert not seen[0].exists()  # the finished run removed them


def test_loaded_programs_train_as_the_built_ones(tmp_path):
    # cases no other test compiles: an executable this process loaded from JAX's cache (the suite's) would not
    # serialize its code on the CPU, which is why a session runs without that cache
    cases = timing.cases("bitflip", {**BASE, "hidden": (8, 4)}, ("ddpg",), ("her",), (4,))
    built = timing.build(cases, 2, {}, progress=False)
    state = [jax.device_get((p.carry, p.hp)) for p in built]  # the chunks donate their carry
    assert timing.save(tmp_path, built)
    loaded = timing.load(tmp_path, cases)
    assert [p.case for p in loaded] == cases and [p.warmup_chunks for p in loaded] == [
        p.warmup_chunks for p in built]
    for b, p, (carry, hp) in zip(built, loaded, state):  # the same first chunk from the same initial state
        want, got = (jax.device_get(program(jax.device_put(carry), jax.device_put(hp))) for program in (b.during,
                                                                                                        p.during))
        for x, y in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
            np.testing.assert_array_equal(x, y)
    assert timing.load(tmp_path, tiny_cases()) is None  # saved for other cases: not theirs


def test_the_programs_folder_is_named_by_the_runs_config(tmp_path):
    for name, repeats in (("a", 2), ("b", 2), ("c", 3)):
        (tmp_path / name).mkdir()
        results.write_json(tmp_path / name / "config.json", {"cases": [], "repeats": repeats})
    folder = {n: timing.programs_folder(tmp_path / "cache", tmp_path / n) for n in "abc"}
    assert folder["a"] == folder["b"] != folder["c"]
