"""Do a report's verdicts hold on fresh seeds?  One stage of a finished reproduction rerun on a second block of
seeds, every claim that reads it decided again on the new block alone (issue 30).

    python benchmarks/second_block.py --report benchmarks/results/reproduce_quick --stage pendulum_shaped \
        --seed 100 --out /tmp/second

The stage runs as its scale runs it (same budget, same number of seeds) but from ``--seed`` on, into
``OUT/runs/STAGE``; the other stages' runs are the report's.  Prints, per claim that reads the stage, the raw
and final verdicts of both blocks and whether they held, and writes them to ``OUT/second_block.csv``.
"""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from sles_jax.engine import cli, results
from sles_jax.engine.config import ConfigError
from sles_jax.thesis import claims, reproduce
from sles_jax.thesis.measures import RunData


def verdicts(run_dirs: dict[str, Path], chosen: list[claims.Claim]) -> dict[str, claims.ClaimResult]:
    runs = {name: RunData(name, d) for name, d in run_dirs.items()}
    evaluated = claims.decide([claims.evaluate(c, runs) for c in claims.CLAIMS])
    return {r.claim.id: r for r in evaluated if r.claim in chosen}


def main(argv=None) -> int:
    p = cli.Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--report", required=True, help="a finished reproduction directory (its runs/ are reused)")
    p.add_argument("--stage", required=True, help="the stage to rerun on fresh seeds")
    p.add_argument("--seed", type=int, default=100, help="the first seed of the new block (default %(default)s)")
    p.add_argument("--out", required=True, help="where the new block's run and the table go")

    def body() -> int:
        args = p.parse_args(argv)
        report = Path(args.report)
        marker = report / "reproduce.json"
        if not marker.is_file():
            raise ConfigError(f"{str(report)!r} is not a reproduction directory (no reproduce.json)")
        scale = json.loads(marker.read_text())["scale"]
        stages = {s.name: s for s in reproduce.stages(scale)}
        if args.stage not in stages or stages[args.stage].grid is None:
            raise ConfigError(f"invalid --stage {args.stage!r}: allowed are "
                              f"{', '.join(n for n, s in stages.items() if s.grid is not None)}")
        first = {n: report / "runs" / n for n in stages if (report / "runs" / n / "summary.csv").is_file()}
        if args.stage not in first:
            raise ConfigError(f"{str(report)!r} has no finished {args.stage!r} run")
        stage = stages[args.stage]
        fresh = dataclasses.replace(stage, overrides={**stage.overrides, "seed": args.seed})
        out = Path(args.out)
        new_run = reproduce.run_stage(fresh, out, {}, None, progress=True)
        chosen = [c for c in claims.CLAIMS if args.stage in c.runs]
        a, b = verdicts(first, chosen), verdicts({**first, args.stage: new_run}, chosen)
        rows = [{"claim": cid, "kind": a[cid].claim.kind, "first_raw": a[cid].verdict, "first": a[cid].final,
                 "second_raw": b[cid].verdict, "second": b[cid].final, "held": a[cid].final == b[cid].final}
                for cid in a]
        results.write_csv(out / "second_block.csv", rows)
        print(f"{'claim':<36} {'first block':>22} {'second block':>22}  held")
        for r in rows:
            print(f"{r['claim']:<36} {r['first'] + ' (' + r['first_raw'] + ')':>22} "
                  f"{r['second'] + ' (' + r['second_raw'] + ')':>22}  {'yes' if r['held'] else 'NO'}")
        decided = [r for r in rows if r["first"] != "undecided"]
        print(f"{sum(r['held'] for r in rows)}/{len(rows)} final verdicts held; of the {len(decided)} decided in "
              f"the first block, {sum(r['held'] for r in decided)} held")
        return 0

    return cli.run(body)


if __name__ == "__main__":
    sys.exit(main())
