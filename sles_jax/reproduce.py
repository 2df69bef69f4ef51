"""The reproduction CLI: ``python -m sles_jax.reproduce --scale quick|thesis`` (stages, claims, ``REPORT.md``:
:mod:`sles_jax.thesis.reproduce`) and its second stage ``--decide`` (:mod:`sles_jax.thesis.decide`)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sles_jax.engine import cli, codegen
from sles_jax.engine.config import ConfigError
from sles_jax.engine.sweep import CHECKPOINT_EVERY_S
from sles_jax.thesis import decide, reproduce as reproduce_lib

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    class Parser(argparse.ArgumentParser):
        def error(self, message):
            raise ConfigError(message)

    p = Parser(prog="python -m sles_jax.reproduce", description=reproduce_lib.__doc__.split("\n")[0])
    p.add_argument("--scale", required=True,
                   help="quick (about half an hour on 2 CPU cores) or thesis (the full protocol, GPU)")
    p.add_argument("--out", default=None, help="output directory (default: runs/reproduce_<scale>)")
    p.add_argument("--from", dest="from_dirs", nargs="+", default=[], metavar="RUN_DIR",
                   help="finished run directories to use instead of running their stage")
    p.add_argument("--dry-run", action="store_true", help="print the stages, agents, memory and projected times")
    p.add_argument("--checkpoint-every", type=float, default=CHECKPOINT_EVERY_S, metavar="SECONDS",
                   help=f"seconds between checkpoints of a running stage (default {CHECKPOINT_EVERY_S:g})")
    p.add_argument("--stages", nargs="+", default=None, metavar="STAGE",
                   help="run only these stages (e.g. one per GPU lease); the report covers every finished stage")
    cli.add_device_choices(p)
    p.add_argument("--decide", action="store_true",
                   help="the second stage: decide --out's undecided claims on fresh seeds (sles_jax/thesis/decide.py)")
    p.add_argument("--budget-min", type=float, default=180.0, metavar="MIN",
                   help="--decide: projected minutes its stages may take (default %(default)g)")
    p.add_argument("--max-units", type=int, default=40, metavar="N",
                   help="--decide: the most seeds (attempts, timing repeats) a claim may take (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def _decide(args) -> int:
    if not args.budget_min > 0:
        raise ConfigError(f"invalid --budget-min {args.budget_min:g}: must be > 0")
    if args.max_units < 3:
        raise ConfigError(f"invalid --max-units {args.max_units}: must be >= 3 (robustness leaves one unit out)")
    path = decide.decide(Path(args.out or f"runs/reproduce_{args.scale}"), args.scale, args.budget_min * 60,
                         args.max_units, progress=not args.no_progress, dry_run=args.dry_run,
                         checkpoint_every=args.checkpoint_every if args.checkpoint_every >= 0 else None)
    if path is not None:
        print(path)
    return 0


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        codegen.configure(deterministic=not args.fast_nondeterministic, compile_cache=not args.no_compile_cache)
        if args.scale not in reproduce_lib.SCALES:
            raise ConfigError(f"invalid --scale {args.scale!r}: allowed are {', '.join(reproduce_lib.SCALES)}")
        if args.decide:
            return _decide(args)
        if args.dry_run:
            reproduce_lib.read_from(args.from_dirs)
            reproduce_lib.dry_run(args.scale)
            return 0
        only = None
        if args.stages:
            known = {s.name: s for s in reproduce_lib.stages(args.scale)}
            bad = [n for n in args.stages if n not in known]
            if bad:
                raise ConfigError(f"unknown stage {bad[0]!r}: the stages are {', '.join(known)}")
            only = [known[n] for n in args.stages]
        path = reproduce_lib.reproduce(args.scale, Path(args.out or f"runs/reproduce_{args.scale}"), args.from_dirs,
                                       args.checkpoint_every if args.checkpoint_every >= 0 else None,
                                       not args.no_progress, only)
        print(path)
        return 0
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: run the same command again to continue from the last checkpoint", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
