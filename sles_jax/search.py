"""The search CLI: ``python -m sles_jax.search --grid NAME --method random|sha|pbt --agents N``.

Searches the space declared beside a grid (``SPACE`` in its ``sweeps/``
module) and/or given with ``--space key=choice:a,b | key=uniform:lo,hi |
key=log:lo,hi``, around the grid's base config, as one compiled graph
(``sles_jax.engine.search``), then draws the lineage figure
(``sles_jax.thesis.lineage``).  ``run_search`` here is the engine's with the
figure; ``from sles_jax import run_search`` gives this one.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import jax

import sweeps
from sles_jax.engine import cli, codegen, distributed, search as engine
from sles_jax.engine.config import ConfigError, parse_set
from sles_jax.engine.space import SCORES, Space, parse_dim
from sles_jax.thesis import lineage

Options = engine.Options
__all__ = ["Options", "build_parser", "main", "run_search"]


def run_search(grid, space: Space, *, overrides=None, out=None, progress=True, root="runs", **options):
    """Search ``space`` around ``grid``'s base config (``options``: the fields of :class:`Options`, e.g.
    ``method="pbt", agents=16, budget=40_000, seed=0``); writes the run directory and its figure."""
    result = engine.run_search(grid, space, Options(**options), overrides=overrides, out=out, progress=progress,
                               root=root)
    if jax.process_index() == 0:  # the figure is written where the results are
        lineage.draw(result.run_dir)
    return result


def build_parser() -> argparse.ArgumentParser:
    d = Options()
    p = cli.Parser(prog="python -m sles_jax.search", description="Hyperparameter search as one compiled graph: "
                "random search, successive halving or population-based training across the agent axis.",
                epilog="Any dynamic config key can be searched (python -m sles_jax.sweep --help lists them); "
                "static keys fix the graph and can only be --set.")
    p.add_argument("--grid", help="grid whose base config the search starts from (see --list)")
    p.add_argument("--list", action="store_true", help="list the grids that declare a search space")
    p.add_argument("--method", default=d.method, help="random | sha | pbt (default %(default)s)")
    p.add_argument("--agents", type=int, default=d.agents, help="population size (default %(default)s)")
    p.add_argument("--budget", type=int, default=None, metavar="STEPS",
                   help="environment steps per agent (default: the grid's episodes)")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of every draw of the search (default %(default)s)")
    p.add_argument("--out", default=None, type=cli.out_dir, help="output directory (default: runs/<grid>-<method>-<timestamp>/)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field (a searched key is pinned); repeatable")
    p.add_argument("--space", action="append", default=[], metavar="KEY=SPEC",
                   help="add or replace a searched key: KEY=choice:a,b,.. | KEY=uniform:lo,hi | KEY=log:lo,hi")
    p.add_argument("--score", default=None, help=f"what ranks agents: {' | '.join(SCORES)} (default: the space's)")
    p.add_argument("--interval", type=int, default=None, metavar="EPISODES",
                   help="episodes between exchanges, one compiled chunk (default: about a tenth of the run)")
    p.add_argument("--quantile", type=float, default=d.quantile, help="PBT: bottom/top fraction (default %(default)s)")
    p.add_argument("--resample", type=float, default=d.resample,
                   help="PBT: probability a copied value is redrawn, not perturbed x0.8/x1.2 (default %(default)s)")
    p.add_argument("--eta", type=int, default=d.eta, help="SHA: the best 1/eta survive a rung (default %(default)s)")
    p.add_argument("--rungs", type=int, default=d.rungs, help="SHA: rungs at budget/eta^k (default %(default)s)")
    p.add_argument("--replace", default=d.replace, help="SHA: dropped agents become copies of survivors or fresh "
                   "samples: copy | fresh (default %(default)s)")
    p.add_argument("--retests", type=int, default=d.retests,
                   help="held-out greedy re-test at the end: rounds of eval_episodes (default %(default)s)")
    cli.add_device_choices(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    distributed.add_arguments(p)
    return p


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    codegen.configure(deterministic=not args.fast_nondeterministic, compile_cache=not args.no_compile_cache)
    distributed.from_arguments(args)
    if args.list:
        for name in sweeps.names():
            if (space := sweeps.space(name)) is not None:
                dims = ", ".join(f"{k}={v}" for k, v in space.describe().items())
                print(f"{name:<22} {sweeps.get(name).description}\n{'':<22} space: {dims}; score {space.score}")
        return 0
    if not args.grid:
        raise ConfigError("--grid is required (see --list for the grids with a search space)")
    grid = sweeps.get(args.grid)
    space = sweeps.space(args.grid) or Space()
    space = space.with_dims(dict(parse_dim(item) for item in args.space))
    if args.score is not None:
        space = dataclasses.replace(space, score=args.score)
    if not space.dims:
        raise ConfigError(f"grid {args.grid!r} declares no search space (SPACE in sweeps/{args.grid}.py): "
                          "give one with --space KEY=SPEC")
    overrides = dict(parse_set(item) for item in args.set)
    with distributed.partners_lost():
        run_search(grid, space, overrides=overrides, out=args.out, progress=not args.no_progress,
                   method=args.method, agents=args.agents, budget=args.budget, seed=args.seed,
                   interval=args.interval, quantile=args.quantile, resample=args.resample, eta=args.eta,
                   rungs=args.rungs, replace=args.replace, retests=args.retests)
    return 0


def main(argv=None) -> int:
    try:
        return cli.run(lambda: _main(argv))
    except KeyboardInterrupt:
        print("interrupted: a search keeps no checkpoint (run it again; its seed gives the same search)",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
