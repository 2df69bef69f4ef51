import atexit
import os
import shutil
import tempfile

# Tests run on the CPU (CI has no GPU); keep XLA from grabbing every core's threads for tiny graphs.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The suite's graphs are small: LLVM's full optimisation (level 3, the default) costs more compile time than it
# saves. Level 2 compiles about as fast as level 0 (tests/test_fuse.py + test_sweep.py: 101 s against 96 s) and
# runs about as fast as level 3 (SAC's learning check: 6.1 s against 22.3 s at level 0), so compile-bound and
# run-bound tests both gain. (Level 1 crashed LLVM's instruction selection on PPO's graph on the AMD EPYC:
# "Cannot select: X86ISD::SUBV_BROADCAST_LOAD".) XLA's graph passes are unchanged; code generation may round
# differently in the last bits, so stored references are compared with tolerances. Subprocesses inherit it.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=2").strip()
# Two workers (and the subprocesses they start) share the two cores: XLA's intra-op thread pool in each would
# only oversubscribe them.
if "xla_cpu_multi_thread_eigen" not in os.environ["XLA_FLAGS"]:
    os.environ["XLA_FLAGS"] += " --xla_cpu_multi_thread_eigen=false"
# Many tests (and the sweeps they start as subprocesses, which inherit the environment) compile the same
# small graphs: one XLA compilation cache for the session compiles each once.  Fresh per session.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="sles-jax-test-xla-")
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    atexit.register(shutil.rmtree, os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

from sles_jax.engine import codegen  # noqa: E402

# The suite opts in as a program of one's own would (importing the project changes nothing of JAX): a CPU device
# per core and the unrolled Threefry, before any test starts JAX, so every test sees the devices a sweep uses.
codegen.configure()

# Property tests check behaviour, not speed: no per-example deadline (the suite shares its 2 cores, and a
# loaded machine made a 200 ms default fail the wire-format fuzz).
settings.register_profile("suite", deadline=None)
settings.load_profile("suite")


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects
def pytest_collection_modifyitems(items):
    """Tests on the session's trained agents are slow (the fixture trains them: about 45 s on 2 cores), and so
    is every test of the full tier (``full`` is a part of ``slow``: the quick loop ``-m "not slow"`` skips it).

    The suite runs on two pytest-xdist workers (pyproject's addopts); tests that share one of our module- or
    session-scoped fixtures (trained agents, a reference run) go to one worker, so it is built once.
    """
    for item in items:
        if "trained" in getattr(item, "fixturenames", ()) or item.get_closest_marker("full"):
            item.add_marker(pytest.mark.slow)
        info = getattr(item, "_fixtureinfo", None)
        shared = sorted({d.func.__module__ for defs in (info.name2fixturedefs.values() if info else ())
                         for d in defs if d.scope in ("module", "session")
                         and d.func.__module__.split(".")[-1].startswith(("test_", "conftest"))})
        if shared:
            item.add_marker(pytest.mark.xdist_group("+".join(shared)))
    # The longest work first, so no worker starts a long serial chain while the other runs out of work: the
    # groups of a shared fixture (each one worker's), then the other slow tests, then the quick ones
    # (pytest-xdist hands out work in this order; the sort is stable, so a module's group stays together).
    items.sort(key=lambda item: 0 if item.get_closest_marker("xdist_group") else
               1 if item.get_closest_marker("slow") else 2)


BIPOLAR = {"input_scale": 2.0, "input_shift": -1.0}  # bits as -1/+1: export must fold this map into layer 1


class Trained:
    """Small trained agents of every learner/environment pairing: ``trained[name] -> (run_dir, agent index)``.

    Each environment's sweep trains when one of its agents is first asked for (the default tier asks for the
    bit-flip agents only; the pendulum's are the full tier's)."""

    SWEEPS = {
        "pend": ({"env": "pendulum", "max_torque": 2.0, "episodes": 4, "steps_per_episode": 50, "eval_every": 4,
                  "warmup_steps": 32, "hidden": (32, 32)},
                 {"ddpg_pendulum": {"algorithm": "ddpg"}, "dqn_pendulum": {"algorithm": "dqn"},
                  "ppo_pendulum": {"algorithm": "ppo", "norm_obs": True, "rollout_steps": 25, "actors": 4}}),  # clips
        "bits": ({"env": "bitflip", "n": 6, "n_max": 8, "episodes": 4, "steps_per_episode": 50, "warmup_steps": 32,
                  "hidden": (32, 32)},
                 {"ddqn_bitflip": {"algorithm": "ddqn"}, "ddpg_bitflip": {"algorithm": "ddpg", **BIPOLAR},
                  "her_bitflip": {"algorithm": "ddqn", "hindsight": "her"},
                  "her_bitflip_bipolar": {"algorithm": "ddqn", "hindsight": "her", **BIPOLAR}}),
    }

    def __init__(self, root):
        self.root, self.runs = root, {}

    def __getitem__(self, name):
        from sles_jax import Grid, run_sweep

        sweep = next(s for s, (_, agents) in self.SWEEPS.items() if name in agents)
        base, agents = self.SWEEPS[sweep]
        if sweep not in self.runs:
            grid = Grid(name=sweep, description="", base=base, axes={"method": list(agents.values())}, seeds=1)
            self.runs[sweep] = run_sweep(grid, out=self.root / sweep, progress=False, checkpoint_every=None).run_dir
        return self.runs[sweep], list(agents).index(name)


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    return Trained(tmp_path_factory.mktemp("trained"))


@pytest.fixture
def hide_module(monkeypatch):
    """``hide_module("name")``: from then on in the test, importing ``name`` (or a submodule) raises ImportError,
    as where that optional package is not installed."""
    import builtins

    real = builtins.__import__

    def hide(prefix: str):
        def blocked(name, *args, **kw):
            if name.startswith(prefix):
                raise ImportError(name)
            return real(name, *args, **kw)

        monkeypatch.setattr(builtins, "__import__", blocked)

    return hide
