"""Every named grid, shrunk, trained once: a digest of what it wrote, to check that a refactor changed no result.

    python -m benchmarks.grid_fingerprints --out before.json            # on the old checkout
    python -m benchmarks.grid_fingerprints --compare before.json        # on the new one: which grids differ

Each named grid runs through ``run_sweep`` at a size that keeps its structure (its axes, its graphs, its
learners, memories and rewards) and cuts its budget: one seed, ``EPISODES`` episodes of ``STEPS`` steps,
a greedy test after every episode, a short warm-up.  The bit-flip protocol grids keep ``n <= 3``.  Each
search grid also runs a small PBT search (``run_search``).  Per grid it records SHA-256 digests of the
summary (without timings), of every curve and of every agent's parameters, byte for byte: equal digests
mean bit-identical results.  ``--grids`` picks some.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

import sles_jax.thesis  # noqa: F401  (the protocol and OU-study tasks)
import sweeps
from sles_jax import run_sweep
from sles_jax.engine import results, tasks
from sles_jax.engine.search import Options, run_search

EPISODES, STEPS = 3, 48
SHRINK = {"episodes": EPISODES, "steps_per_episode": STEPS, "eval_every": 1, "eval_episodes": 2,
          "warmup_steps": 16, "chunk_episodes": 1, "n_max": 3}
TIMING = ("compile_s", "wall_time_s")


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def of_run(run_dir: Path) -> dict:
    rows = [{k: v for k, v in r.items() if k not in TIMING} for r in results.read_csv(run_dir / "summary.csv")]
    out = {"summary": hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()[:16]}
    if (run_dir / "curves.npz").is_file():
        with np.load(run_dir / "curves.npz") as f:
            out.update({f"curve/{k}": digest(f[k]) for k in sorted(f.files)})
    for p in sorted((run_dir / "params").glob("*.npz")):
        with np.load(p) as f:
            out[f"params/{p.stem}"] = digest(*(f[k] for k in sorted(f.files)))
    return out


def shrink(name: str) -> dict:
    """The overrides that shrink grid ``name`` (none for a task that trains nothing: the OU study)."""
    grid = sweeps.get(name)
    if tasks.get(grid.task).run:
        return {}
    return {k: v for k, v in SHRINK.items() if k != "n_max" or grid.task == "bitflip_protocol"}


def fingerprint(name: str, tmp: Path) -> dict:
    grid = sweeps.get(name)
    over = shrink(name)
    out = {"sweep": of_run(run_sweep(grid, out=tmp / name, seeds=1, overrides=over, progress=False,
                                     checkpoint_every=None).run_dir)}
    space = sweeps.space(name)
    if space is not None:
        res = run_search(grid, space, Options(method="pbt", agents=4, seed=0, interval=1), overrides=over,
                         out=tmp / f"{name}-search", progress=False)
        out["search"] = of_run(res.run_dir)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--grids", nargs="*", default=None, help="named grids (default: all)")
    p.add_argument("--out", help="write the digests to this JSON file")
    p.add_argument("--compare", help="compare with the digests in this JSON file")
    args = p.parse_args(argv)
    names = args.grids or sweeps.names()
    found = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            found[name] = fingerprint(name, Path(tmp))
            print(f"{name}: {found[name]['sweep']['summary']}", file=sys.stderr, flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(found, indent=1, sort_keys=True) + "\n")
    if not args.compare:
        return 0
    before, differ = json.loads(Path(args.compare).read_text()), 0
    for name in names:
        if name not in before:
            print(f"{name}: not in {args.compare}")
            continue
        for part, digests in found[name].items():
            old = before[name].get(part, {})
            bad = sorted(k for k in set(digests) | set(old) if digests.get(k) != old.get(k))
            differ += bool(bad)
            print(f"{name} {part}: " + ("identical" if not bad else f"DIFFERENT in {', '.join(bad[:6])}"
                                        + (f" and {len(bad) - 6} more" if len(bad) > 6 else "")))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
