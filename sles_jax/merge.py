"""``python -m sles_jax.merge RUN_DIR... --out DIR``: a job array's ``--slice I/N`` runs as one run directory
(:mod:`sles_jax.engine.merge`)."""
from __future__ import annotations

import sys

import sles_jax.thesis  # noqa: F401  (the task hooks: a merged run draws its figures as a sweep would)
from sles_jax.engine import cli
from sles_jax.engine.merge import merge


def _main(argv) -> int:
    p = cli.Parser(prog="python -m sles_jax.merge", description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="the run directories of the slices (--slice I/N), any order")
    p.add_argument("--out", required=True, type=cli.out_dir, help="the merged run directory (must not exist)")
    args = p.parse_args(argv)
    out = merge(args.runs, args.out)
    print(f"merged {len(args.runs)} slices into {out}")
    return 0


def main(argv=None) -> int:
    return cli.run(lambda: _main(argv))


if __name__ == "__main__":
    sys.exit(main())
