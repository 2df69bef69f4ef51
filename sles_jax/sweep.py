"""The sweep CLI: ``python -m sles_jax.sweep --grid NAME`` (``--list [presets]``, ``--help``, ``--resume RUN_DIR``).

The front door where the engine (``sles_jax.engine``) and the thesis's
analyses (``sles_jax.thesis``, which register the figures and protocol
reports of each grid's task) meet.  ``run_sweep`` here is the engine's with
those hooks loaded; ``from sles_jax import run_sweep`` gives this one.
"""
from __future__ import annotations

import argparse
import sys

import sles_jax.thesis  # noqa: F401  (registers the thesis's task hooks: figures, protocol, OU study)
import sweeps
from sles_jax.engine import cli, codegen, distributed, presets
from sles_jax.engine.config import ConfigError, describe_components, describe_fields, parse_set
from sles_jax.engine.interrupt import Interrupted
from sles_jax.engine.sweep import CHECKPOINT_EVERY_S, SweepResult, resume_sweep, run_sweep

__all__ = ["SweepResult", "build_parser", "main", "resume_sweep", "run_sweep"]


def build_parser() -> argparse.ArgumentParser:
    p = cli.Parser(prog="python -m sles_jax.sweep", formatter_class=argparse.RawDescriptionHelpFormatter,
                   description="Run a named grid of agents as one compiled executable: a vmapped graph per static "
                   "config, all fused into one.",
                   epilog="config keys for --set (kind: static fixes the graph, dynamic is vmapped data):\n"
                   + describe_fields())
    p.add_argument("--grid", help="grid to run (see --list)")
    p.add_argument("--list", nargs="?", const="grids", choices=("grids", "presets"),
                   help="list the grids and the registered components, or (--list presets) the tuned settings a run "
                        "takes for its env and learner")
    p.add_argument("--seeds", type=str, default=None, help="seeds per grid point (default: the grid's)")
    p.add_argument("--out", default=None, type=cli.out_dir,
                   help="output directory (default: runs/<grid>-<timestamp>/)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field; repeatable")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted sweep from its checkpoint")
    p.add_argument("--slice", metavar="I/N",
                   help="run only the I-th (from 0) of N balanced ranges of the grid's agents, e.g. a job array's "
                        "task; python -m sles_jax.merge joins the N run directories into one")
    p.add_argument("--init-from", metavar="RUN_DIR",
                   help="start every agent's networks from those a finished run trained (agent i from its agent i, "
                        "from its agent of the same seed, or all from its one agent): fine-tuning, e.g. a policy of "
                        "the kinematic rover in MJX")
    p.add_argument("--checkpoint-every", default=CHECKPOINT_EVERY_S, metavar="SECONDS",
                   type=cli.checked(float, lambda v: True, "a number of seconds (0: after every chunk; "
                                    "negative: only when interrupted)"),
                   help=f"seconds between checkpoints (default {CHECKPOINT_EVERY_S:g}; 0: every chunk; "
                   "-1: only when interrupted, as Ctrl-C and SIGTERM always save one)")
    p.add_argument("--tensorboard", action="store_true",
                   help="also write the live progress as TensorBoard event files in RUN_DIR/tensorboard/")
    p.add_argument("--wandb", metavar="PROJECT", type=cli.checked(str, lambda v: v.strip() != "", "a W&B project"),
                   help="also log the live progress to W&B project PROJECT, a run per agent (per grid point past "
                        "64 agents), offline in RUN_DIR/wandb/ without network or API key (pip install "
                        "'sles-jax[wandb]')")
    distributed.add_arguments(p)
    fusing = p.add_mutually_exclusive_group()
    fusing.add_argument("--fuse", dest="fuse", action="store_true", default=None,
                        help="run the grid's graphs as one executable (the CPU's default)")
    fusing.add_argument("--no-fuse", dest="fuse", action="store_false",
                        help="compile and run the grid's graphs one after another (a GPU's default)")
    cli.add_device_choices(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def slice_arg(text: str) -> tuple[int, int]:
    """``'I/N'`` -> ``(I, N)`` with ``0 <= I < N``."""
    index, _, count = text.partition("/")
    if not (index.strip().isdigit() and count.strip().isdigit()) or not 0 <= int(index) < int(count):
        raise ConfigError(f"invalid --slice {text!r}: must be I/N with 0 <= I < N, e.g. 0/4")
    return int(index), int(count)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    if not args.resume:  # a resumed run keeps the determinism it started with (resume_sweep)
        codegen.configure(deterministic=not args.fast_nondeterministic)
    if not args.no_compile_cache:
        codegen.use_compile_cache()
    distributed.from_arguments(args)
    every = None if args.checkpoint_every < 0 else args.checkpoint_every
    if args.resume:
        if (args.grid or args.set or args.seeds or args.out or args.fast_nondeterministic or args.fuse is not None
                or args.slice or args.init_from):
            raise ConfigError("--resume takes no --grid, --set, --seeds, --out, --slice, --init-from, --fuse or "
                              "--fast-nondeterministic: the run directory has them")
        with distributed.partners_lost():
            resume_sweep(args.resume, progress=not args.no_progress, checkpoint_every=every,
                         tensorboard=args.tensorboard, wandb=args.wandb)
        return 0
    if args.list == "presets":
        print(presets.describe())
        return 0
    if args.list:
        for name in sweeps.names():
            print(f"{name:<20} {sweeps.get(name).description}")
        print(f"\nregistered components (--help lists their fields):\n{describe_components()}")
        return 0
    if not args.grid:
        raise ConfigError("--grid is required (see --list for the grids)")
    grid = sweeps.get(args.grid)
    seeds = None
    if args.seeds is not None:
        try:
            seeds = int(args.seeds)
        except ValueError:
            raise ConfigError(f"invalid --seeds {args.seeds!r}: must be an integer >= 1") from None
    overrides = dict(parse_set(item) for item in args.set)
    with distributed.partners_lost():
        run_sweep(grid, out=args.out, seeds=seeds, overrides=overrides, progress=not args.no_progress,
                  checkpoint_every=every, tensorboard=args.tensorboard, wandb=args.wandb, fuse=args.fuse,
                  slice_=slice_arg(args.slice) if args.slice is not None else None, init_from=args.init_from)
    return 0


def main(argv=None) -> int:
    try:
        return cli.run(lambda: _main(argv))
    except Interrupted as e:
        print(str(e), file=sys.stderr)
        return 130
    except KeyboardInterrupt:  # outside the training loop (expanding the grid, writing results)
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
