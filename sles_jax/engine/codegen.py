"""How the training graph meets the device (issues 19, 31): :func:`configure`, applied by the front doors.

Importing the project changes nothing of JAX.  ``configure()`` does the
changes below, once and only where JAX still allows them; the command lines
(``python -m sles_jax.sweep``, ``search``, ``reproduce``, the benchmarks) and
``run_sweep`` / ``resume_sweep`` / ``run_search`` call it before they start JAX,
and a program of one's own opts in by calling it first (``from sles_jax import
configure``).  A program that has already used JAX keeps its devices and its
lowering of random draws (``configure`` then changes neither), and one that
set ``jax_num_cpu_devices`` or an ``XLA_FLAGS`` device count keeps that.

``use_cpu_cores()``: XLA runs one CPU device's program on about one core, so
a sweep on a 2-core machine left half of it idle.  The engine asks JAX for one
CPU device per core the process may use (``SLES_CPU_DEVICES=N`` overrides;
an ``XLA_FLAGS`` device count is left alone) and shards the agent axis over
them like over GPUs (``engine/placement.py``).

``unroll_threefry()``: JAX lowers the Threefry-2x32 hash behind every ``jax.random`` draw to a
five-trip ``while`` loop on the CPU (its other backends get the unrolled
rounds).  A training step draws a dozen times per agent, so at small agent
counts those tiny loops -- each trip a few dispatched kernels -- are a sizable
share of the step (``benchmarks/breakdown.py``).  ``unroll_threefry()`` gives
the CPU the unrolled lowering: the same 20 rounds on the same integers, so
every draw is bit-identical and only the kernel count changes.  It uses a JAX
internal and does nothing where that internal has moved.

``gpu_determinism()``: on a GPU, XLA's scatters (the replay memory's writes, the
sum tree's priority updates) and some reductions use atomics, so the same
command gave different returns run to run (issue 31: 8 of 8 PPROP agents; issue
44 found PPROP's repeated-slot writes order-dependent, fixed since, and that the
flag's price, 18-30 %, is mostly its autotuning turned off).  By
default the engine asks XLA for deterministic GPU ops
(``--xla_gpu_deterministic_ops=true`` in ``XLA_FLAGS``, before the backend
starts); ``configure(deterministic=False)`` (``--fast-nondeterministic``) does
not, and an ``XLA_FLAGS`` that names the flag itself is left alone.  The CPU is
deterministic either way.  ``mode()`` says what a run got (``config.json``).

``use_compile_cache()`` (issue 44): the command lines keep XLA's compiled programs between runs in JAX's
persistent compilation cache, so the same sweep run again on the same machine skips XLA's compilation (its
tracing remains): in ``$SLES_COMPILE_CACHE``, else JAX's own ``JAX_COMPILATION_CACHE_DIR``, else
``$XDG_CACHE_HOME/sles-jax/xla`` (``~/.cache/sles-jax/xla``).  ``--no-compile-cache`` or
``SLES_COMPILE_CACHE=off`` turns it off; a program of one's own and the benchmarks (which time compilation)
get it only by asking (``configure(compile_cache=True)``).
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax

from sles_jax.engine.config import ConfigError


def usable_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def compile_all(lowered: list) -> list:
    """The lowered programs compiled, in order, side by side on a thread per program up to :func:`usable_cores`
    (an XLA compilation releases the GIL)."""
    with ThreadPoolExecutor(max_workers=max(1, min(len(lowered), usable_cores()))) as pool:
        return list(pool.map(lambda program: program.compile(), lowered))


def cpu_devices() -> int:
    """CPU devices to ask for: ``SLES_CPU_DEVICES`` if set, else the cores this process may run on."""
    text = os.environ.get("SLES_CPU_DEVICES", "")
    if not text:
        return usable_cores()
    if not text.isdigit() or int(text) < 1:
        raise ConfigError(f"invalid SLES_CPU_DEVICES {text!r}: must be a whole number >= 1")
    return int(text)


def use_cpu_cores() -> bool:
    """One CPU device per core (``cpu_devices``); False where JAX's backend already started, or the program
    (``jax_num_cpu_devices``) or ``XLA_FLAGS`` set the device count itself.  A bad ``SLES_CPU_DEVICES`` is
    ``ConfigError`` (one line and exit 2 on a command line)."""
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return False
    count = cpu_devices()
    current = jax.config.jax_num_cpu_devices
    if current == count:
        return True
    if current != -1:  # the program set its own count
        return False
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError:  # the backend is up: too late to change its device count
        return False
    return True


DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"
_CHOICE: dict = {}  # the last explicit choice of determinism, kept by later calls that make none


def gpu_determinism(deterministic: bool) -> bool:
    """Ask XLA for deterministic GPU ops (``deterministic``) before the backend starts; returns whether the
    flag is in force.  An ``XLA_FLAGS`` that sets the flag itself wins."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_gpu_deterministic_ops" not in flags and deterministic:
        os.environ["XLA_FLAGS"] = f"{flags} {DETERMINISTIC_FLAG}".strip()
    return DETERMINISTIC_FLAG in os.environ.get("XLA_FLAGS", "").split()


def configure(deterministic: bool | None = None, compile_cache: bool = False) -> dict:
    """One CPU device per core (``use_cpu_cores``), the unrolled Threefry lowering (``unroll_threefry``),
    deterministic GPU ops unless ``deterministic`` is False (``gpu_determinism``) and, with ``compile_cache``, the
    persistent compilation cache (:func:`use_compile_cache`); returns which took effect.  ``deterministic=None``
    keeps an earlier call's choice (default: deterministic).  Safe to call again."""
    if deterministic is not None:
        _CHOICE["deterministic"] = deterministic
    return {"cpu_devices": use_cpu_cores(), "unrolled_threefry": unroll_threefry(),
            "gpu_deterministic_ops": gpu_determinism(_CHOICE.get("deterministic", True)),
            "compile_cache": use_compile_cache() if compile_cache else jax.config.jax_compilation_cache_dir}


CACHE_ENV = "SLES_COMPILE_CACHE"  # a folder for the compiled programs, or off / 0 / no / false for none
CACHE_OFF = ("off", "0", "no", "false")


def compile_cache_dir() -> Path | None:
    """Where the command lines keep compiled programs (the module's docstring); None where it is turned off."""
    own = os.environ.get(CACHE_ENV, "").strip()
    if own.lower() in CACHE_OFF:
        return None
    if own:
        return Path(own).expanduser()
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "sles-jax" / "xla"


def use_compile_cache() -> str | None:
    """JAX's persistent compilation cache at :func:`compile_cache_dir` (a folder a program set already stays);
    returns the folder in use, or None."""
    if jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir
    where = compile_cache_dir()
    if where is None:
        return None
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"invalid {CACHE_ENV} {str(where)!r}: cannot make the folder ({err.strerror}); "
                          f"name a writable folder, or {CACHE_ENV}=off") from None
    jax.config.update("jax_compilation_cache_dir", str(where))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:  # JAX's 1 s floor skips the many small
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # programs a run compiles too
    return str(where)


def mode() -> dict:
    """What the devices guarantee, for ``config.json``: whether the same command gives the same results."""
    on_gpu = any(d.platform == "gpu" for d in jax.devices())
    forced = DETERMINISTIC_FLAG in os.environ.get("XLA_FLAGS", "").split()
    return {"gpu_deterministic_ops": forced, "deterministic": forced or not on_gpu}


def backend_started() -> bool:
    """Whether JAX's backends are up (a program has already used JAX); False where JAX does not say."""
    try:
        from jax._src import xla_bridge
        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):
        return False


def unroll_threefry() -> bool:
    """Register JAX's unrolled Threefry lowering for the CPU, unless a program already uses JAX (its programs
    keep compiling as they did); returns whether it is registered."""
    if _UNROLLED:
        return True
    if backend_started():
        return False
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32
        rule, primitive = threefry2x32._threefry2x32_lowering_rule, threefry2x32.threefry2x32_p
    except (ImportError, AttributeError):
        return False
    mlir.register_lowering(primitive, rule, platform="cpu")
    _UNROLLED.append(rule)
    return True


_UNROLLED: list = []  # the lowering registered, once
