"""The same command twice: do the results agree?  Under each way of compiling for the GPU (issues 31, 44).

    python -m benchmarks.determinism [--grid pendulum_shaped] [--set KEY=VALUE ...] [--seeds 2] [--repeats 2]
                                     [--modes deterministic fast autotune-once deterministic-tuned deterministic-triton]
                                     [--throughput ddpg ddqn --agents 4096]

For each replay memory (``--replays``, default PPROP and EXPR) and each mode (``MODES``: XLA flags), runs
``python -m sles_jax.sweep --grid GRID --set replay=R ...`` ``--repeats`` times, each in a fresh process with the
compile cache off (so each run compiles, and autotunes, anew), and prints per (memory, mode) how many agents'
summaries (final and best greedy return, solved episode) differ from the first run's, the largest difference of
any curve, and the training seconds of each run (``config.json``: the graphs' ``train_s``), with the device.

Why the modes: XLA's ``--xla_gpu_deterministic_ops`` (the engine's default) makes scatters deterministic and
also turns GEMM autotuning off (it takes the first configuration: cuBLAS calls where the fast mode fuses Triton
gemms), which is what it costs.  ``autotune-once`` keeps autotuning but persists its choices per fusion
(``--xla_gpu_per_fusion_autotune_cache_dir``, one folder for the mode's runs), so later compilations take the
same kernels; it shows whether the remaining run-to-run differences come from the choice of kernels or from
atomics.  ``deterministic-tuned`` asks for deterministic ops with that folder filled first by an
``autotune-once`` compile (a priming run, not compared), to see whether XLA then keeps the tuned kernels.  On
the CPU every mode is deterministic.  ``deterministic-triton`` asks for deterministic ops without cuBLAS among a gemm
fusion's candidates (``--xla_gpu_cublas_fallback=false``): XLA's deterministic mode takes a fusion's first
configuration, cuBLAS in its backend order, so without it the first is a Triton gemm, fused as in the fast
mode but untuned.  ``--throughput TASK ...`` first times ``benchmarks/throughput.py``'s tasks
at ``--agents`` under each mode (a fresh process each, primed the same way): what each mode costs.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from sles_jax.engine.results import read_csv

ROOT = Path(__file__).resolve().parents[1]
COMPARED = ("final_return", "best_return", "solved_episode", "final_solved")


MODES = {  # name: XLA flags ({tune}: a folder the mode's runs share)
    "deterministic": "--xla_gpu_deterministic_ops=true",
    "fast": "--xla_gpu_deterministic_ops=false",
    "autotune-once": "--xla_gpu_deterministic_ops=false --xla_gpu_per_fusion_autotune_cache_dir={tune}",
    "deterministic-tuned": "--xla_gpu_deterministic_ops=true --xla_gpu_per_fusion_autotune_cache_dir={tune}",
    "deterministic-triton": "--xla_gpu_deterministic_ops=true --xla_gpu_cublas_fallback=false",
}
PRIMED = {"deterministic-tuned": "autotune-once"}  # a mode whose folder another mode's run fills first


def launched(args: list, flags: str) -> str:
    """``python ARGS`` in a fresh process with ``flags`` added to ``XLA_FLAGS`` and the compile cache off; its
    standard output."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p),
           "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {flags}".strip(), "SLES_COMPILE_CACHE": "off"}
    done = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, cwd=ROOT)
    if done.returncode:
        raise SystemExit(f"{' '.join(args)} failed:\n{done.stderr[-3000:]}")
    return done.stdout


def mode_flags(mode: str, tmp: Path, name: str, prime) -> str:
    """``mode``'s flags, its autotuning folder ``tmp/tune-NAME-...``; a primed mode's folder filled first by
    ``prime(flags)`` under the mode that fills it."""
    tune = tmp / f"tune-{name}-{PRIMED.get(mode, mode)}"
    if mode in PRIMED:
        prime(MODES[PRIMED[mode]].format(tune=tune))
    return MODES[mode].format(tune=tune)


def run(out: Path, grid: str, sets: list, seeds: int, flags: str) -> Path:
    launched(["-m", "sles_jax.sweep", "--grid", grid, "--seeds", str(seeds), "--out", str(out), "--no-progress",
              "--checkpoint-every", "-1", *sum((["--set", s] for s in sets), [])], flags)
    return out


def throughput(tasks: list, agents: list, modes: list, tmp: Path) -> None:
    """``benchmarks/throughput.py``'s rows for ``tasks`` at ``agents`` under each mode."""
    cmd = ["benchmarks/throughput.py", "--task", *tasks, "--agents", *map(str, agents)]
    print("| mode | task | agents | agent-steps/s | compile s | device |\n|---|---|---:|---:|---:|---|")
    for mode in modes:
        out = launched(cmd, mode_flags(mode, tmp, "throughput", lambda flags: launched(cmd, flags)))
        for row in (line for line in out.splitlines() if line.startswith("| ") and line[2:].split(" ")[0] in tasks):
            print(f"| {mode} {row}", flush=True)


def compare(first: Path, other: Path) -> tuple[int, float]:
    """Agents whose summary differs from ``first``'s, and the largest difference of any curve."""
    a, b = read_csv(first / "summary.csv"), read_csv(other / "summary.csv")
    differ = sum(any(ra[k] != rb[k] for k in COMPARED) for ra, rb in zip(a, b))
    with np.load(first / "curves.npz") as ca, np.load(other / "curves.npz") as cb:
        largest = max((float(np.nanmax(np.abs(ca[k].astype(np.float64) - cb[k]))) if ca[k].size else 0.0)
                      for k in ca.files)
    return differ, largest


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--grid", default="pendulum_shaped")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--replays", nargs="+", default=["pprop", "expr"])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--modes", nargs="+", choices=sorted(MODES), default=["deterministic", "fast"])
    p.add_argument("--throughput", nargs="+", default=[], metavar="TASK", help="also time these throughput.py tasks")
    p.add_argument("--agents", type=int, nargs="+", default=[4096], help="--throughput's agent counts")
    args = p.parse_args()
    sets = args.set or ["episodes=30"]
    if args.throughput:
        with tempfile.TemporaryDirectory() as tmp:
            throughput(args.throughput, args.agents, args.modes, Path(tmp))
    print(f"{args.grid} --seeds {args.seeds} {' '.join('--set ' + s for s in sets)}; {args.repeats} runs each")
    print("| replay | mode | agents differing from run 1 | largest curve difference | training s per run | device |")
    print("|---|---|---|---:|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for replay in args.replays:
            for mode in args.modes:
                prime = lambda flags: run(Path(tmp) / f"{replay}-{mode}-prime", args.grid,  # noqa: E731
                                          [f"replay={replay}", *sets], args.seeds, flags)
                flags = mode_flags(mode, Path(tmp), replay, prime)
                dirs = [run(Path(tmp) / f"{replay}-{mode}-{r}", args.grid, [f"replay={replay}", *sets], args.seeds,
                            flags) for r in range(args.repeats)]
                found = [compare(dirs[0], d) for d in dirs[1:]]
                agents = len(read_csv(dirs[0] / "summary.csv"))
                train = [sum(g["train_s"] for g in json.loads((d / "config.json").read_text())["graphs"]) for d in dirs]
                meta = json.loads((dirs[0] / "config.json").read_text())
                print(f"| {replay} | {mode} | {', '.join(f'{n}/{agents}' for n, _ in found)} | "
                      f"{max(x for _, x in found):.3g} | {', '.join(f'{t:.1f}' for t in train)} | {meta['device']} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
