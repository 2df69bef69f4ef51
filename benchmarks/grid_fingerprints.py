"""Every named grid, shrunk, trained once: a digest of what it wrote, to check that a refactor changed no result.

    python -m benchmarks.grid_fingerprints --out before.json            # on the old checkout
    python -m benchmarks.grid_fingerprints --compare before.json        # on the new one: which grids differ

Each named grid runs through ``run_sweep`` at a size that keeps its structure (its axes, its graphs, its
learners, memories and rewards) and cuts its budget: one seed, ``EPISODES`` episodes of ``STEPS`` steps,
a greedy test after every episode, a short warm-up.  The bit-flip protocol grids keep ``n <= 3``.  Each
search grid also runs a small PBT search (``run_search``).  Per grid it records SHA-256 digests of the
summary (without timings), of every curve and of every agent's parameters, byte for byte: equal digests
mean bit-identical results.  ``--grids`` picks some.

The named grids are all off-policy, so :data:`LOOPS` adds a grid per loop the engine chooses (``loop:NAME``,
run with the rest): on-policy rollouts that divide the episode, cross it, span two; one actor and several;
TD3's delay, SAC, n-step, several gradient steps per step, prioritized replay, parameter noise, store-time HER.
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
from sles_jax.engine.grid import Grid
from sles_jax.engine.search import Options, run_search

EPISODES, STEPS = 3, 48
SHRINK = {"episodes": EPISODES, "steps_per_episode": STEPS, "eval_every": 1, "eval_episodes": 2,
          "warmup_steps": 16, "chunk_episodes": 1, "n_max": 3}
TIMING = ("compile_s", "wall_time_s")
LOOPS = {  # the engine's loops, each at the shrunk size (rollouts of 16 divide its 48 steps, 32 cross, 96 span two)
    "ppo": Grid("loop:ppo", "PPO's rollouts", {"env": "bitflip", "n": 4, "algorithm": "ppo", "reward": "shaped"},
                {"rollout_steps": [16, 32, 96], "actors": [1, 4]}, seeds=1),
    "a2c": Grid("loop:a2c", "A2C on the pendulum", {"env": "pendulum", "algorithm": "a2c", "reward": "shaped",
                                                    "actors": 2, "norm_obs": True}, {"rollout_steps": [5, 8]},
                seeds=1),
    "td3": Grid("loop:td3", "TD3's delay, several gradient steps",
                {"env": "pendulum", "algorithm": "td3", "reward": "shaped", "batch_size": 64},
                {"policy_delay": [1, 2], "updates_per_step": [1, 2]}, seeds=1),
    "sac": Grid("loop:sac", "SAC with n-step returns",
                {"env": "pendulum", "algorithm": "sac", "reward": "shaped", "batch_size": 64},
                {"n_step": [1, 3]}, seeds=1),
    "off": Grid("loop:off", "DDQN's memories and exploration", {"env": "bitflip", "n": 4, "algorithm": "ddqn"},
                {"variant": [{"replay": "pprop"}, {"exploration": "param"}, {"hindsight": "her", "her_store_k": 2},
                             {"actors": 3, "train_every": 2}]}, seeds=1),
}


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


def grid_of(name: str) -> Grid:
    """A named grid, or ``loop:NAME`` of :data:`LOOPS`."""
    return LOOPS[name.removeprefix("loop:")] if name.startswith("loop:") else sweeps.get(name)


def shrink(name: str) -> dict:
    """The overrides that shrink grid ``name`` (none for a task that trains nothing: the OU study)."""
    grid = grid_of(name)
    if tasks.get(grid.task).run:
        return {}
    return {k: v for k, v in SHRINK.items() if k != "n_max" or grid.task == "bitflip_protocol"}


def fingerprint(name: str, tmp: Path) -> dict:
    grid = grid_of(name)
    over = shrink(name)
    out = {"sweep": of_run(run_sweep(grid, out=tmp / name.replace(":", "-"), seeds=1, overrides=over,
                                     progress=False, checkpoint_every=None).run_dir)}
    space = None if name.startswith("loop:") else sweeps.space(name)
    if space is not None:
        res = run_search(grid, space, Options(method="pbt", agents=4, seed=0, interval=1), overrides=over,
                         out=tmp / f"{name}-search", progress=False)
        out["search"] = of_run(res.run_dir)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--grids", nargs="*", default=None, help="named grids or loop:NAME (default: all of both)")
    p.add_argument("--out", help="write the digests to this JSON file")
    p.add_argument("--compare", help="compare with the digests in this JSON file")
    args = p.parse_args(argv)
    names = args.grids or sweeps.names() + [f"loop:{k}" for k in LOOPS]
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
