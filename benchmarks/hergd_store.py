"""Is the report's HERGD(PPROP) disagreement on the non-shaped bit-flip ours or the thesis's (issue 30, item 5)?

    python benchmarks/hergd_store.py [--attempts 20] [--seed 200] [--out benchmarks/results/issue30/hergd_store]

Our HERGD relabels when a sample is drawn, so a PPROP slot's priority comes
from whichever goal it was last relabelled with; the thesis's Keras code (like
the HER paper's Algorithm 1) may have stored the relabelled copies, each with a
priority of its own.  This runs the quick scale's non-shaped bit-flip protocol
(n = 1..8, 6 episodes x 200 flips, batch 16 and 128, DQN/DDQN/DDPG) with
HERGD(PPROP) both ways -- at sample time (the report's) and at store time
(``her_store_k=4``, ``algorithms/replay/hindsight.py``) -- beside plain EXPR and
PPROP, on fresh attempts (seeds from ``--seed``), and decides with the
report's intervals and Holm's correction over the three tests below.
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from sles_jax.engine import cli, codegen
from sles_jax.engine.config import ConfigError
from sles_jax.thesis import claims, reproduce
from sles_jax.thesis.claims import BF_NS, OURS, PLAIN, Claim, Compare
from sles_jax.thesis.measures import Arm, RunData

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks/ is a package of the root
from benchmarks import own_tests  # noqa: E402

STORE_K = 4  # table 3.1's her_k: the copies per real transition
SAMPLE = {"hindsight": "hergd", "replay": "pprop", "her_store_k": 0}
STORE = {"hindsight": "hergd", "replay": "pprop", "her_store_k": STORE_K}
QUOTE = "use HERGD in combination with PPROP. This will help to successfully solve sparse reward environments."
CHECKS = (
    Claim("hergd_pprop_store_beats_plain", "3.5", "fig 3.4, table 3.3", QUOTE,
          (Compare(Arm(BF_NS, "success_rate", STORE), Arm(BF_NS, "success_rate", PLAIN)),),
          "store-time HERGD(PPROP)'s success rate above plain EXPR's and PPROP's", kind=OURS),
    Claim("hergd_pprop_sample_beats_plain", "3.5", "fig 3.4, table 3.3", QUOTE,
          (Compare(Arm(BF_NS, "success_rate", SAMPLE), Arm(BF_NS, "success_rate", PLAIN)),),
          "the report's claim 10 on fresh attempts: sample-time HERGD(PPROP) above plain", kind=OURS),
    Claim("hergd_pprop_store_beats_sample", "3.5", "table 3.3", QUOTE,
          (Compare(Arm(BF_NS, "success_rate", STORE), Arm(BF_NS, "success_rate", SAMPLE)),),
          "store-time relabelling above sample-time, paired by attempt", kind=OURS),
)


def grid(stage: reproduce.Stage):
    """The stage's grid with plain EXPR/PPROP and HERGD(PPROP) at sample and at store time."""
    methods = [m for m in stage.grid.axes["method"] if m["hindsight"] == "none"
               or (m["hindsight"] == "hergd" and m["replay"] == "pprop")]
    methods += [{**m, "her_store_k": STORE_K} for m in methods if m["hindsight"] == "hergd"]
    return dataclasses.replace(stage.grid, name="bitflip_nonshaped", axes={**stage.grid.axes, "method": methods})


def main(argv=None) -> int:
    p = cli.Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--attempts", type=int, default=20, help="attempts per n and method (default %(default)s)")
    p.add_argument("--seed", type=int, default=200, help="the first attempt's seed (default %(default)s)")
    p.add_argument("--out", default="benchmarks/results/issue30/hergd_store", help="output directory")

    def body() -> int:
        args = p.parse_args(argv)
        codegen.configure()  # a CPU device per core, as a sweep runs (and the device the results name)
        if args.attempts < 3:
            raise ConfigError(f"invalid --attempts {args.attempts}: must be >= 3")
        [stage] = [s for s in reproduce.stages("quick") if s.name == BF_NS]
        stage = dataclasses.replace(stage, grid=grid(stage), seeds=args.attempts,
                                    overrides={**stage.overrides, "seed": args.seed})
        out = Path(args.out)
        run_dir = reproduce.run_stage(stage, out, {}, None, progress=True)
        runs = {BF_NS: RunData(BF_NS, run_dir)}
        decided = claims.judge(runs, CHECKS)
        own_tests.write_and_print(decided, out / "hergd_store.csv", "attempts", runs)
        return 0

    return cli.run(body)


if __name__ == "__main__":
    sys.exit(main())
