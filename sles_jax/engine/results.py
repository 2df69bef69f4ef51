"""Run directories: what a sweep writes and how it is read back.

``RUN_DIR/config.json``  grid, resolved config of every agent, graphs, versions, device
``RUN_DIR/summary.csv``  one row per agent: varied config fields, final metrics, wall time
``RUN_DIR/curves.npz``   evaluation and training curves, leading axis = agent
``RUN_DIR/params/agent_NNNNN.npz``  final network parameters of each agent

Every file is written to a temporary name and renamed, so a crash never
leaves a half-written file under its real name.  With several processes
(``jax.distributed``) only process 0 writes.
"""
from __future__ import annotations

import csv
import io
import json
import os
import platform
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import jax
import numpy as np
from flax import traverse_util

from sles_jax.engine.config import ConfigError, from_record

PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "numpy", "mujoco", "mujoco-mjx")


def atomic_write(path: Path, data: bytes) -> None:
    if jax.process_index() != 0:
        return
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def make_run_dir(path: Path) -> Path:
    """Create a new run directory; refuse one that already exists.  With several processes, process 0
    creates it and tells the others whether it could (they would otherwise find it made)."""
    error = None
    if jax.process_index() == 0:
        try:
            if path.exists():
                raise ConfigError(f"output directory {str(path)!r} already exists: choose a new --out")
            try:
                path.mkdir(parents=True)
                (path / "params").mkdir()
            except OSError as e:
                raise ConfigError(f"cannot create output directory {str(path)!r}: {e.strerror}") from None
        except ConfigError as e:
            error = e
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        if int(multihost_utils.broadcast_one_to_all(np.int32(error is not None))) and error is None:
            error = ConfigError(f"process 0 could not create the output directory {str(path)!r} (its own error "
                                "says why)")
    if error is not None:
        raise error
    return path


def versions() -> dict:
    out = {"python": sys.version.split()[0]}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _cpuinfo(field: str) -> str:
    """The first ``field`` line of ``/proc/cpuinfo`` ('' where there is none)."""
    try:
        return next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                     if line.startswith(field)), "")
    except OSError:
        return ""


def cpu_model() -> str:
    return _cpuinfo("model name") or platform.processor() or platform.machine()


def vector_isa() -> str:
    """The widest x86 vector extension the CPU reports (``/proc/cpuinfo`` flags): 'AVX-512', 'AVX2', or ''.
    Two hosts a hypervisor names alike ('AMD EPYC'), one AVX-512 and one AVX2, gave the same run other
    per-seed values and other speeds (benchmarks/RESULTS.md, presets), so a result says which it ran on."""
    flags = _cpuinfo("flags").split()
    return "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else ""


def device_description() -> str:
    """The accelerator JAX runs on, e.g. 'gpu: NVIDIA H100 80GB HBM3 x1' or 'cpu: <model> (N cores, ISA, N
    devices)'."""
    devices = jax.devices()
    d = devices[0]
    if d.platform == "cpu":
        parts = [f"{os.cpu_count()} cores", vector_isa(), f"{len(devices)} devices" if len(devices) > 1 else ""]
        return f"cpu: {cpu_model()} ({', '.join(p for p in parts if p)})"
    return f"{d.platform}: {d.device_kind} x{len(devices)}"


def write_json(path: Path, obj) -> None:
    atomic_write(path, (json.dumps(obj, indent=2, default=_json_default) + "\n").encode())


def _json_default(x):
    if isinstance(x, (np.integer, np.floating, np.bool_)):
        return x.item()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(type(x))


def write_csv(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, buf.getvalue().encode())


def npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def write_npz(path: Path, arrays: dict) -> None:
    atomic_write(path, npz_bytes(arrays))


def params_path(run_dir: Path, index: int) -> Path:
    return Path(run_dir) / "params" / f"agent_{index:05d}.npz"


def save_params(run_dir: Path, index: int, params) -> None:
    flat = traverse_util.flatten_dict(jax.device_get(params), sep="/")
    write_npz(params_path(run_dir, index), {k: np.asarray(v) for k, v in flat.items()})


def load_params(run_dir: Path, index: int):
    return traverse_util.unflatten_dict(read_npz(params_path(run_dir, index)), sep="/")


def damaged(path: Path, why: str) -> ConfigError:
    """The one-line error for a file of a run directory that cannot be read."""
    run_dir = path.parent.parent if path.parent.name in ("params", "partial") else path.parent
    unfinished = not (run_dir / "summary.csv").is_file() and (run_dir / "config.json").is_file()
    hint = (f"the run has not finished: continue it with python -m sles_jax.sweep --resume {run_dir}"
            if unfinished and why == "missing" else "restore the file or run the grid again")
    return ConfigError(f"{path} is {why}: {hint}")


def read_npz(path: Path) -> dict:
    """Every array of an ``.npz`` file, or a ``ConfigError`` saying it is missing or damaged."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise damaged(path, "missing") from None
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        raise damaged(path, f"damaged ({type(e).__name__}: {e})") from None


def read_config(run_dir: Path) -> dict:
    """``RUN_DIR/config.json``, checked to hold the agents and graphs every reader relies on."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise ConfigError(f"{str(run_dir)!r} is not a run directory (no config.json)")
    try:
        meta = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise damaged(path, f"not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise damaged(path, "not a JSON object")
    agents, graphs = meta.get("agents"), meta.get("graphs")
    if not isinstance(agents, list) or not agents or not all(isinstance(a, dict) for a in agents):
        raise damaged(path, "without its list of agents")
    if not isinstance(graphs, list) or not all(
            isinstance(g, dict) and isinstance(g.get("static"), dict) and isinstance(g.get("agents"), list)
            for g in graphs):
        raise damaged(path, "without its list of graphs")
    if not isinstance(meta.get("grid"), str):
        raise damaged(path, "without its grid name")
    return meta


def agent_configs(meta: dict) -> list:
    """The resolved ``Config`` of every agent recorded in a run's ``config.json``."""
    try:
        return [from_record(a) for a in meta["agents"]]
    except ConfigError as e:
        raise ConfigError(f"config.json: {e}") from None


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
