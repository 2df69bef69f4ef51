"""Issue 19's mechanisms: CPU devices per core, the unrolled Threefry, agent placement, ``when``, the profile's
attribution of ops to the training step's scopes."""
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algorithms.learner import when
from sles_jax.engine import codegen
from tests.one_line import assert_one_line_error

ROOT = Path(__file__).resolve().parents[1]

DRAWS = """
import sys, jax, numpy as np
if sys.argv[1] == "engine":
    import sles_jax; sles_jax.configure()  # a device per core, Threefry unrolled
key = jax.random.PRNGKey(7)
f = jax.jit(lambda k: (jax.random.uniform(k, (5,)), jax.random.split(k, 3), jax.random.normal(jax.random.fold_in(k, 2))))
print(np.asarray(jax.random.key_data(f(key)[1])).tolist(), np.asarray(f(key)[0]).tolist(), float(f(key)[2]))
print("while" in f.lower(key).compile().as_text(), jax.device_count())
"""


def draws(mode: str, **env) -> list[str]:
    out = subprocess.run([sys.executable, "-c", DRAWS, mode], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "XLA_FLAGS": "", **env})
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()


@pytest.mark.slow
def test_the_engine_unrolls_threefry_with_bit_identical_draws_and_makes_a_device_per_core():
    plain, engine = draws("plain"), draws("engine", SLES_CPU_DEVICES="3")
    assert plain[0] == engine[0]  # the same bits from the same keys
    assert plain[1] == "True 1"  # JAX's own CPU lowering: a while loop per hash, one CPU device
    assert engine[1] == "False 3"  # unrolled; SLES_CPU_DEVICES devices
    assert draws("engine")[1] == f"False {len(os.sched_getaffinity(0))}"  # default: one per core


@pytest.mark.parametrize("bad", ["0", pytest.param("two", marks=pytest.mark.full), pytest.param("-1", marks=pytest.mark.full)])
def test_a_bad_cpu_device_count_is_one_line(bad):
    out = subprocess.run([sys.executable, "-m", "sles_jax.sweep", "--grid", "batch_sizes"], capture_output=True,
                         text=True, timeout=120, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "SLES_CPU_DEVICES": bad, "XLA_FLAGS": ""})
    assert out.returncode == 2
    assert_one_line_error(out.stderr, f"invalid SLES_CPU_DEVICES {bad!r}: must be a whole number >= 1")


def test_placement_uses_as_many_devices_as_shorten_the_slowest_chunk():
    from sles_jax.engine.placement import Placement

    two = jax.devices()[:2]
    if len(two) < 2:
        pytest.skip("needs two CPU devices (the engine makes one per core)")
    # sum over graphs of ceil(agents / devices), ties to fewer devices
    assert Placement(two, graphs=[1]).count == 1  # one agent: no padded copy
    assert Placement(two, graphs=[1, 1]).count == 1  # 2 chunks-worth either way
    assert Placement(two, graphs=[3]).count == 2  # 2 < 3
    assert Placement(two, graphs=[64, 1]).count == 2  # 33 < 65
    assert Placement(two).count == 2


def test_cpu_devices_share_host_memory_in_the_memory_plan():
    from sles_jax.engine import memory

    class Estimate:
        total = 3 * 2**30

        def describe(self):
            return "3 GiB"

    cpu = jax.devices("cpu")[0]
    os.environ["SLES_MEMORY_LIMIT_GIB"] = "2"
    try:
        with pytest.raises(memory.ConfigError, match="needs 3.00 GiB per device"):  # not 1.5 GiB on each of two
            memory.plan([Estimate()], [cpu, cpu], agents=4, slots=10)
    finally:
        del os.environ["SLES_MEMORY_LIMIT_GIB"]


def test_when_equals_a_select_and_skips_the_update_no_agent_takes():
    calls = []

    def update(x):
        jax.debug.callback(lambda: calls.append(1))
        return {"a": x["a"] * 2.0 + x["b"], "n": x["n"] + 1}

    def agent(pred, a, b, n):
        return when(pred, update, {"a": a, "n": n}, {"a": a, "b": b, "n": n})

    a, b, n = jnp.arange(4.0), jnp.float32(10.0), jnp.arange(4)
    f = jax.jit(jax.vmap(agent, in_axes=(0, 0, None, 0)))
    pred = jnp.array([True, False, True, False])
    out = f(pred, a, b, n)
    np.testing.assert_array_equal(out["a"], np.where(pred, np.arange(4.0) * 2 + 10, np.arange(4.0)))
    np.testing.assert_array_equal(out["n"], np.where(pred, np.arange(4) + 1, np.arange(4)))
    jax.effects_barrier()
    ran = len(calls)
    assert ran == 1  # one batched update for the agents that take it
    out = f(jnp.zeros(4, bool), a, b, n)
    jax.effects_barrier()
    assert len(calls) == ran  # no agent takes it: not computed
    np.testing.assert_array_equal(out["a"], np.arange(4.0))
    # unbatched predicate and the unvmapped function: a plain cond
    out = jax.vmap(agent, in_axes=(None, 0, None, 0))(jnp.bool_(True), a, b, n)
    np.testing.assert_array_equal(out["a"], np.arange(4.0) * 2 + 10)
    assert float(agent(jnp.bool_(False), 1.0, 2.0, 3)["a"]) == 1.0


def test_the_profile_attributes_ops_to_the_scopes_they_came_from():
    from benchmarks.breakdown import op_scopes, parse_hlo

    def f(x, w):
        def body(x, _):
            with jax.named_scope("learner_update"):
                y = jnp.tanh(x @ w)
            with jax.named_scope("env"):
                z = jnp.sin(y) * 0.5
            return z, None
        return jax.lax.scan(body, x, None, length=3)[0]

    x = jnp.ones((8, 8))
    text = jax.jit(f).lower(x, x).compile().as_text()
    scopes, table = op_scopes(text), parse_hlo(text)
    assert {scopes[name] for name, row in table.items() if row[0] == "fusion"} >= {"learner_update", "env"}
    loops = [name for name, row in table.items() if row[0] == "while"]
    assert loops and not set(loops) & set(scopes)  # control flow: its body's ops are the events


STATE = """
import json, sys, importlib, pkgutil, jax
if sys.argv[1] == "project":  # every module of the four packages, the command lines' included
    import algorithms, envs_mjx, sles_jax, sweeps
    for package in (algorithms, envs_mjx, sles_jax, sweeps):
        for m in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            importlib.import_module(m.name)
config = {k: repr(v) for k, v in sorted(jax.config.values.items())}
f = jax.jit(lambda k: jax.random.bits(k, (3,)))
import matplotlib
print(json.dumps({"config": config, "lowering": f.lower(jax.random.PRNGKey(0)).as_text(), "devices": jax.device_count(),
                  "backend": matplotlib.get_backend()}))
"""


def jax_state(mode: str) -> dict:
    import json

    out = subprocess.run([sys.executable, "-c", STATE, mode], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "XLA_FLAGS": "", "MPLBACKEND": "svg"})
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


@pytest.mark.slow
def test_importing_the_project_changes_nothing_of_jax():
    """Every module of sles_jax, algorithms, envs_mjx and sweeps imported: JAX's configuration, its CPU device
    count and its lowering of a random draw are those of a program that imported none of them, and
    matplotlib keeps the backend the program chose (the figures draw on figures of their own)."""
    plain, project = jax_state("plain"), jax_state("project")
    changed = {k for k in plain["config"] if plain["config"][k] != project["config"].get(k)}
    assert not changed, changed
    assert project["devices"] == plain["devices"] == 1
    assert project["lowering"] == plain["lowering"]
    assert project["backend"] == plain["backend"] == "svg"


MODE = """
import json, os, sys
import sles_jax
choice = {"default": None, "fast": False, "deterministic": True}[sys.argv[1]]
done = sles_jax.configure(choice)
print(json.dumps({"flags": os.environ.get("XLA_FLAGS", ""), "done": done}))
"""


@pytest.mark.parametrize("choice, flags, expected", [
    ("default", "", True), ("deterministic", "", True), ("fast", "", False),
    ("default", "--xla_gpu_deterministic_ops=false", False),  # the user's own flag wins
])
def test_the_engine_asks_for_deterministic_gpu_ops_unless_opted_out(choice, flags, expected):
    import json

    out = subprocess.run([sys.executable, "-c", MODE, choice], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "XLA_FLAGS": flags})
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    assert ("--xla_gpu_deterministic_ops=true" in got["flags"].split()) == expected
    assert got["done"]["gpu_deterministic_ops"] == expected


@pytest.mark.slow
@pytest.mark.full  # the choice itself: test_the_engine_asks_for_deterministic_gpu_ops_unless_opted_out
@pytest.mark.parametrize("fast", [False, True])
def test_config_json_records_the_determinism_and_a_resume_keeps_it(tmp_path, fast):
    import json

    from tests.test_robust import SMALL, cli

    run = tmp_path / "run"
    args = [*SMALL, "--set", "episodes=4", "--out", str(run), "--checkpoint-every", "-1"]
    # the parent's XLA_FLAGS (with the suite's optimisation level) but none of configure()'s determinism flags
    done = cli(*args, *(["--fast-nondeterministic"] if fast else []),
               env={"XLA_FLAGS": "--xla_backend_optimization_level=2"})
    assert done.returncode == 0, done.stderr
    meta = json.loads((run / "config.json").read_text())
    # the CPU is deterministic whatever the GPU flag
    assert meta["determinism"] == {"gpu_deterministic_ops": not fast, "deterministic": True}
    assert meta["fuse"] is True  # the CPU's default
    again = cli("--resume", str(run), "--fast-nondeterministic")
    assert again.returncode == 2 and "--resume takes no" in again.stderr


def test_configure_leaves_a_program_that_already_uses_jax_as_it_is():
    script = """
import json, jax, sles_jax
f = jax.jit(lambda k: jax.random.bits(k, (3,)))
before = f.lower(jax.random.PRNGKey(0)).as_text()
done = sles_jax.configure()
after = jax.jit(lambda k: jax.random.bits(k, (3,))).lower(jax.random.PRNGKey(0)).as_text()
print(json.dumps({"done": done, "same": before == after, "devices": jax.device_count()}))
"""
    import json

    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "XLA_FLAGS": ""})
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    assert got["same"] and got["devices"] == 1
    assert not got["done"]["cpu_devices"] and not got["done"]["unrolled_threefry"]


@pytest.mark.parametrize("env, expected", [
    ({}, Path("/home/u/.cache/sles-jax/xla")), ({"XDG_CACHE_HOME": "/xdg"}, Path("/xdg/sles-jax/xla")),
    ({"JAX_COMPILATION_CACHE_DIR": "/jax"}, Path("/jax")),
    ({"SLES_COMPILE_CACHE": "/mine", "JAX_COMPILATION_CACHE_DIR": "/jax"}, Path("/mine")),
    ({"SLES_COMPILE_CACHE": "off"}, None), ({"SLES_COMPILE_CACHE": "0"}, None), ({"SLES_COMPILE_CACHE": "No"}, None),
])
def test_the_compile_cache_folder_follows_the_environment(monkeypatch, env, expected):
    for name in ("SLES_COMPILE_CACHE", "JAX_COMPILATION_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", "/home/u")
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    assert codegen.compile_cache_dir() == expected


def sweep_with_cache(tmp_path, name, *flags, cache="cache"):
    """A tiny sweep in a fresh process whose only compilation cache is the command line's own."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE"))}
    env |= {"SLES_COMPILE_CACHE": str(tmp_path / cache) if cache != "off" else "off", "PYTHONPATH": str(ROOT),
            "XDG_CACHE_HOME": str(tmp_path / "xdg")}  # the default folder, where nothing is named
    return subprocess.run([sys.executable, "-m", "sles_jax.sweep", "--grid", "batch_sizes", "--seeds", "1", "--set",
                           "batch_size=8", "--set", "n=3", "--set", "episodes=2", "--set", "steps_per_episode=10",
                           "--set", "warmup_steps=4", "--set", "hidden=8,8", "--no-progress", "--out",
                           str(tmp_path / name), *flags], capture_output=True, text=True, timeout=300, env=env)


@pytest.mark.full  # two sweeps in fresh processes; the folder's choice: the test above
def test_a_second_identical_run_compiles_nothing_new(tmp_path):
    """The command line keeps its compiled programs: the first run fills the cache, the same run again adds no
    entry (everything it compiled came from the cache); an unusable folder is one line, before any run."""
    entries = lambda: sorted(p.name for p in (tmp_path / "cache").iterdir())  # noqa: E731
    assert sweep_with_cache(tmp_path, "first").returncode == 0
    first = entries()
    assert first
    done = sweep_with_cache(tmp_path, "again")
    assert done.returncode == 0 and entries() == first, done.stderr
    (tmp_path / "file").write_text("")
    bad = sweep_with_cache(tmp_path, "bad", cache="file/xla")
    assert bad.returncode == 2 and not (tmp_path / "bad").exists()
    assert_one_line_error(bad.stderr, "invalid SLES_COMPILE_CACHE")


@pytest.mark.full
def test_the_compile_cache_turned_off_writes_nothing(tmp_path):
    assert sweep_with_cache(tmp_path, "flag", "--no-compile-cache").returncode == 0
    assert not (tmp_path / "cache").exists()
    assert sweep_with_cache(tmp_path, "env", cache="off").returncode == 0
    assert not (tmp_path / "xdg" / "sles-jax").exists() and not (tmp_path / "cache").exists()


@pytest.mark.parametrize("flags, isa", [("fpu sse2 avx avx2 avx512f avx512bw", "AVX-512"),
                                        ("fpu sse2 avx avx2", "AVX2"), ("fpu sse2", "")])
def test_the_cpu_description_names_its_vector_extension(tmp_path, monkeypatch, flags, isa):
    """Two hosts a hypervisor names alike ('AMD EPYC'), one AVX-512 and one AVX2, gave the same run other
    per-seed values and speeds: every result's device line says which it ran on."""
    from sles_jax.engine import results

    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(f"processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: {flags}\n")
    monkeypatch.setattr(results, "Path", lambda p: cpuinfo if p == "/proc/cpuinfo" else Path(p))
    assert results.vector_isa() == isa
    line = results.device_description()
    assert line.startswith(f"cpu: AMD EPYC ({os.cpu_count()} cores")
    assert (f"cores, {isa}" in line) if isa else ("AVX" not in line)


def test_compile_all_returns_each_program_compiled_in_the_order_given():
    """Programs compiled side by side come back in their order, each computing its own function (a thread pool
    that returned them as they finished would swap these two)."""
    x = np.arange(6, dtype=np.float32)
    programs = [jax.jit(lambda v: v * 2.0), jax.jit(lambda v: jnp.cumsum(v) - 1.0), jax.jit(lambda v: v[::-1])]
    done = codegen.compile_all([p.lower(x) for p in programs])
    assert len(done) == 3
    np.testing.assert_array_equal(done[0](x), x * 2.0)
    np.testing.assert_array_equal(done[1](x), np.cumsum(x) - 1.0)
    np.testing.assert_array_equal(done[2](x), x[::-1])
