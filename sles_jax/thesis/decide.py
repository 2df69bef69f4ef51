"""The second stage of a reproduction (issue 30): decide the report's undecided claims on fresh seeds alone.

    python -m sles_jax.reproduce --scale quick --out DIR --decide [--budget-min 180] [--max-units 40]

From the finished reproduction in ``DIR`` (its ``REPORT.md`` verdicts), every
undecided finding and hypothesis of ours is sorted by what limits it:

* **budget** -- the run itself cannot decide it at this scale, whatever the
  seeds: a test is unmeasurable (one batch size; tests before the thesis's
  horizon), a precondition did not agree (the comparison arm learned nothing),
  or a run stopped short of the thesis's horizon leans towards disagreeing
  (it can confirm, not refute);
* **effect** -- the estimate sits on the decision boundary (or has no spread):
  no number of seeds is estimated to decide it;
* otherwise the **units** (seeds, attempts per n, timing sessions) estimated to
  decide it: the normal sample-size rule ``k' = k ((z_a + z_b) se / d)^2`` per
  undecided test, ``d`` the estimate's distance from the boundary of its
  relation, ``se`` its standard error at ``k`` units, ``z_a`` the two-sided
  Bonferroni quantile over the tests of all candidate claims (Holm's first
  step: a bound for the later ones) and ``z_b`` the normal quantile for
  ``POWER``; the claim needs every undecided test decided (the largest
  ``k'``) -- or, where a test leans towards disagreeing, that test alone
  (the smallest such ``k'``); never fewer than the first block's units, and
  at least ``stats.BIMODAL_UNITS`` where an undecided test's per-seed values
  are bimodal (``stats.bimodal``: how many seeds land in each cluster decides
  such a mean, and 5 seeds say little about that).

Claims needing more than ``--max-units`` are left out: at ``--scale thesis`` as **cap**, at a shorter
scale as **budget** (an effect near zero in a shortened run says to rerun at the thesis's scale, not
how many seeds the short run would need; issue 45); the others
are taken, fewest units first, while the projected time of the stages they
need (each stage run once, at the largest units any taken claim needs of it)
stays within ``--budget-min`` (**time** otherwise).  The plan is printed and
kept (``DIR/decide/plan.json``) before anything runs; a rerun resumes it.
The stages then run from seed ``FRESH_SEED`` on (bit-flip attempts on fresh target
vectors too; ``DIR/decide/runs``), each all in one graph per program as the
first block ran, and the taken claims are
evaluated on those runs alone -- the first block's data never enters a
decision -- and Holm's correction runs over *one family across both blocks*
(:func:`joint_family`): every first-block claim and every fresh one is a member,
so the family-wise error of everything the two blocks decide stays at 5 %
(two families of 5 % each would allow about 10 %; issue 45), and a first-block
verdict the larger family no longer holds is demoted and listed.  Then the
robustness rule (``claims.decide``).  ``DIR/decide/DECIDE.md`` and
``decide.csv`` hold the outcome.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist

from sles_jax.engine import results
from sles_jax.engine.config import ConfigError
from sles_jax.thesis import claims as claims_lib, reproduce, stats
from sles_jax.thesis.measures import RunData

FRESH_SEED = 1000  # the first block ran seeds 0.., the second block (benchmarks/second_block.py) 100..
POWER = 0.8
BUDGET, EFFECT, CAP, TIME, TAKEN = "budget", "effect", "cap", "time", "taken"
LIMITS = {BUDGET: "the run's budget (n, episodes, batch sizes), not the seeds, is the limit",
          EFFECT: "the estimate sits on the decision boundary: no number of seeds is estimated to decide it",
          CAP: "it needs more units than --max-units", TIME: "its stages do not fit the time budget"}


@dataclass
class Need:
    """What an undecided claim needs to be decided."""

    result: claims_lib.ClaimResult  # its first-block evaluation
    limit: str  # BUDGET | EFFECT | CAP | TIME | TAKEN
    units: int = 0  # estimated seeds / attempts / timing sessions (0 where BUDGET or EFFECT)
    why: str = ""


def distance(iv: stats.Interval, relation: str, threshold: float, margin: float) -> float:
    """How far the estimate lies from the boundary its relation is decided at (0: on it)."""
    if relation == "~":
        return abs(abs(iv.value - threshold) - margin)
    return abs(iv.value - threshold)


def leans_disagree(t: claims_lib.TestResult) -> bool:
    v = t.interval.value
    if t.relation == ">":
        return v < t.threshold
    if t.relation == "<":
        return v > t.threshold
    return abs(v - t.threshold) > t.margin


def units_needed(t: claims_lib.TestResult, z_alpha: float, z_beta: float = NormalDist().inv_cdf(POWER)) -> float:
    """Units at which the test's interval is estimated to clear its boundary (inf: none)."""
    d, se = distance(t.interval, t.relation, t.threshold, t.margin), t.interval.se
    if d == 0 or not math.isfinite(se) or se == 0:
        return math.inf
    return t.units * ((z_alpha + z_beta) * se / d) ** 2


def z_for(tests: int) -> float:
    """The two-sided Bonferroni quantile at ``stats.LEVEL`` over ``tests`` tests (the plan counts every counted
    test of the candidates, measured or not: a bound on Holm's family of the fresh runs)."""
    return NormalDist().inv_cdf(1 - (1 - stats.LEVEL) / 2 / max(tests, 1))


def need(r: claims_lib.ClaimResult, z_alpha: float, max_units: int, scale: str = "thesis") -> Need:
    """The limit and units of one undecided claim (module docstring); at a scale shorter than the thesis's, a
    claim needing more than ``max_units`` is limited by the budget (its effect is near zero at this budget:
    rerun at ``--scale thesis``), not by the seeds."""
    if r.unmet:
        return Need(r, BUDGET, why=f"precondition {r.unmet}")
    counted = [t for t in r.tests if t.counted]
    open_ = [t for t in counted if t.adjusted == stats.UNDECIDED] or counted  # all decided: not robust enough
    blind = [t for t in open_ if t.interval is None]
    if blind:
        return Need(r, BUDGET, why=blind[0].reason)
    against = [t for t in open_ if leans_disagree(t)]
    refutable = [t for t in against if not t.reason]
    if against and not refutable:  # it cannot agree while that test leans against, nor disagree through it
        return Need(r, BUDGET, why=f"leans towards disagreeing, but {against[0].reason}")
    if refutable:
        units = min(units_needed(t, z_alpha) for t in refutable)
    else:
        units = max(units_needed(t, z_alpha) for t in open_)
    if math.isinf(units):
        return Need(r, EFFECT, why="an undecided test's estimate lies on its boundary or has no spread")
    units = max(math.ceil(units), max(t.units for t in counted))
    flagged = [t for t in open_ if t.bimodal]
    if flagged:  # a few seeds learned, the rest not: the seeds' split, not the spread, decides (stats.bimodal)
        units = max(units, stats.BIMODAL_UNITS)
    if units > max_units and scale != "thesis":
        return Need(r, BUDGET, units, f"budget: rerun at --scale thesis (about {units} units at --scale {scale})")
    if units > max_units:
        return Need(r, CAP, units, f"needs about {units} units")
    return Need(r, TAKEN, units, f"{flagged[0].bimodal} (at least {stats.BIMODAL_UNITS} seeds)" if flagged else "")


def fresh(stage: reproduce.Stage, units: int) -> reproduce.Stage:
    """The stage at ``units`` seeds (timing: sessions), from :data:`FRESH_SEED` on; a bit-flip stage's attempts
    also face fresh target vectors (``target_seed`` :data:`FRESH_SEED`: the first block's are table row 0)."""
    if stage.timing_cases:
        return dataclasses.replace(stage, timing_sessions=units)
    targets = {"target_seed": FRESH_SEED} if stage.grid.base.get("env") == "bitflip" else {}
    return dataclasses.replace(stage, seeds=units, overrides={**stage.overrides, "seed": FRESH_SEED, **targets})


def projected_s(stage: reproduce.Stage, units: int, kind: str) -> float:
    """The stage's projected seconds at ``units`` on this kind of device (``reproduce.plan``)."""
    return reproduce.plan(fresh(stage, units), with_memory=False).projected_s[kind]


def plan(needs: list[Need], stages: dict[str, reproduce.Stage], budget_s: float, kind: str) -> dict[str, int]:
    """Take claims, fewest units first, while their stages' projected time fits ``budget_s``; returns the units
    each stage runs at (a TAKEN need that does not fit becomes TIME)."""
    cost = {}

    def seconds(units_of: dict[str, int]) -> float:
        for name, u in units_of.items():
            if (name, u) not in cost:
                cost[name, u] = projected_s(stages[name], u, kind)
        return sum(cost[name, u] for name, u in units_of.items())

    chosen: dict[str, int] = {}
    for n in sorted((n for n in needs if n.limit == TAKEN), key=lambda n: n.units):
        trial = dict(chosen)
        for name in n.result.claim.runs:
            trial[name] = max(trial.get(name, 0), n.units)
        if seconds(trial) <= budget_s:
            chosen = trial
        else:
            n.limit, n.why = TIME, f"needs {n.units} units; with it the stages would take {seconds(trial) / 60:.0f} min"
    return chosen


def first_block(out: Path) -> dict[str, RunData]:
    log = out / "stages.json"
    if not (out / "REPORT.md").is_file() or not log.is_file():
        raise ConfigError(f"{str(out)!r} holds no finished report (REPORT.md, stages.json): run "
                          "python -m sles_jax.reproduce with the same --scale and --out first")
    stages = json.loads(log.read_text())["stages"]
    return {name: RunData(name, Path(e["dir"])) for name, e in stages.items()
            if (Path(e["dir"]) / "summary.csv").is_file()}


def candidates(evaluated: list[claims_lib.ClaimResult], stage_names) -> list[claims_lib.ClaimResult]:
    """Undecided findings and hypotheses whose runs are all stages of the scale."""
    return [r for r in evaluated if r.final == stats.UNDECIDED and r.claim.kind != claims_lib.SANITY
            and set(r.claim.runs) <= set(stage_names)]


def decide(out: Path, scale: str, budget_s: float, max_units: int, stages: list | None = None,
           progress: bool = True, checkpoint_every: float | None = None, dry_run: bool = False) -> Path | None:
    """Plan, run and write the second stage of the reproduction in ``out`` (module docstring)."""
    out = Path(out)
    marker = out / "reproduce.json"
    if not marker.is_file() or json.loads(marker.read_text())["scale"] != scale:
        raise ConfigError(f"{str(out)!r} is not a --scale {scale} reproduction (no matching reproduce.json)")
    by_name = {s.name: s for s in (stages if stages is not None else reproduce.stages(scale))}
    kind = reproduce.device_kind()
    here = out / "decide"
    plan_path = here / "plan.json"
    log = json.loads(plan_path.read_text()) if plan_path.is_file() else None
    if log is not None and (log["budget_s"], log["max_units"]) != (budget_s, max_units):
        raise ConfigError(f"{str(here)!r} was planned with --budget-min {log['budget_s'] / 60:g} --max-units "
                          f"{log['max_units']}: rerun with those to resume it, or delete it to plan afresh")
    evaluated = claims_lib.judge(first_block(out))
    undecided = candidates(evaluated, by_name)
    z_alpha = z_for(sum(t.counted for r in undecided for t in r.tests))
    needs = [need(r, z_alpha, max_units, scale) for r in undecided]
    if log is not None:  # resume the plan as made: its stages, and each claim's limit and units
        if set(log["needs"]) != {n.result.claim.id for n in needs}:
            raise ConfigError(f"the report in {str(out)!r} has other undecided claims than {str(here)!r} was "
                              "planned for: delete it to plan afresh")
        for n in needs:
            n.limit, n.units, n.why = log["needs"][n.result.claim.id]
        units, z_alpha = log["stages"], log["z_alpha"]
    else:
        units = plan(needs, by_name, budget_s, kind)
        log = {"budget_s": budget_s, "max_units": max_units, "z_alpha": z_alpha, "kind": kind, "stages": units,
               "needs": {n.result.claim.id: (n.limit, n.units, n.why) for n in needs}, "seconds": {}, "sessions": []}
    print(render_plan(needs, units, by_name, kind, budget_s, max_units, z_alpha), file=sys.stderr, flush=True)
    if dry_run:
        return None
    here.mkdir(exist_ok=True)
    results.write_json(plan_path, log)
    started, cpu_started = time.perf_counter(), time.process_time()
    dirs = {}
    for k, (name, u) in enumerate(units.items(), 1):
        print(f"[{k}/{len(units)}] {name} at {describe_units(by_name[name], u)}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        dirs[name] = reproduce.run_stage(fresh(by_name[name], u), here, {}, checkpoint_every, progress)
        log["seconds"][name] = log["seconds"].get(name, 0.0) + time.perf_counter() - t0
        results.write_json(plan_path, log)
    log["sessions"].append({"device": results.device_description(), "wall_s": time.perf_counter() - started,
                            "cpu_s": time.process_time() - cpu_started, "load_after": os.getloadavg(),
                            "command": sys.argv, "finished": time.strftime("%Y-%m-%d %H:%M:%S")})
    results.write_json(plan_path, log)
    taken = [n.result.claim for n in needs if n.limit == TAKEN]
    fresh_runs = {n: RunData(n, d) for n, d in dirs.items()}
    decided = {r.claim.id: r for r in (claims_lib.evaluate(c, fresh_runs) for c in taken)}
    demoted = {cid: next(r for r in evaluated if r.claim.id == cid).final
               for cid in joint_family(evaluated, list(decided.values()))}
    write(here, scale, needs, decided, log, demoted)
    return here / "DECIDE.md"


def joint_family(first: list[claims_lib.ClaimResult], fresh: list[claims_lib.ClaimResult]) -> list[str]:
    """Holm over claims (``claims.decide``) with the first block's claims and the fresh block's as one family,
    each block's claim a member of its own (a claim run twice has two p-values, from independent seeds).  The
    verdicts of both lists are set in place; returns the ids of the first-block claims whose final verdict the
    joint family changes (a verdict that held among the first block's claims alone, not among both blocks')."""
    before = {id(r): r.final for r in first}
    claims_lib.decide([*first, *fresh])
    return [r.claim.id for r in first if r.final != before[id(r)]]


def describe_units(stage: reproduce.Stage, units: int) -> str:
    return f"{units} timing sessions" if stage.timing_cases else f"{units} seeds from seed {FRESH_SEED}"


def render_plan(needs, units, stages, kind, budget_s, max_units, z_alpha) -> str:
    lines = [f"--decide: {len(needs)} undecided claims; z = {z_alpha:.2f} (Bonferroni over their tests), power "
             f"{POWER:g}; budget {budget_s / 60:g} min, at most {max_units} units a claim"]
    for n in needs:
        lines.append(f"  {n.result.claim.id:<40} {n.limit:<7} {n.units or '':>4}  {n.why}")
    total = 0.0
    for name, u in units.items():
        s = projected_s(stages[name], u, kind)
        total += s
        lines.append(f"  stage {name}: {describe_units(stages[name], u)}, projected {reproduce.minutes(s)}")
    lines.append(f"  projected in all: {reproduce.minutes(total)} on this {kind}")
    return "\n".join(lines)


def _interval(t: claims_lib.TestResult) -> str:
    iv = t.interval
    return f"{iv.value:.3g} [{iv.low:.3g}, {iv.high:.3g}]" if iv else t.reason


def write(here: Path, scale: str, needs: list[Need], decided: dict, log: dict, demoted: dict | None = None) -> None:
    """``DECIDE.md`` and ``decide.csv``: per undecided claim its limit, units, and the verdict on fresh seeds
    (Holm over both blocks as one family); ``demoted``: first-block claims whose verdict that family changes,
    with the verdict it gives them."""
    demoted = demoted or {}
    rows = []
    for n in needs:
        r = decided.get(n.result.claim.id)
        for t in (r.tests if r else n.result.tests):
            rows.append({"claim": n.result.claim.id, "kind": n.result.claim.kind, "limit": n.limit, "units": n.units,
                         "why": n.why, "first_final": n.result.final, "fresh_raw": r.verdict if r else "",
                         "fresh_holm": r.adjusted if r else "", "fresh_robustness": r.robustness if r else "",
                         "fresh_final": r.final if r else "", "test": t.label,
                         "interval": _interval(t), "units_measured": t.units, "test_verdict": t.verdict,
                         "test_holm": t.adjusted})
    results.write_csv(here / "decide.csv", rows)
    finals = [decided[n.result.claim.id].final for n in needs if n.result.claim.id in decided]
    wall = sum(s["wall_s"] for s in log["sessions"])
    cpu = sum(s["cpu_s"] for s in log["sessions"])
    text = [f"# Deciding the --scale {scale} report's undecided claims on fresh seeds", "",
            f"{len(needs)} claims were undecided; {len(decided)} were run on fresh seeds (from seed {FRESH_SEED}, "
            f"the first block's data unused): **{finals.count(stats.AGREES)} agree, "
            f"{finals.count(stats.DISAGREES)} disagree, {finals.count(stats.UNDECIDED)} still undecided**. "
            f"Wall time {wall / 60:.1f} min, CPU {cpu / 60:.1f} min ({log['sessions'][-1]['device']}); budget "
            f"{log['budget_s'] / 60:g} min, at most {log['max_units']} units a claim.", "",
            "Method (`sles_jax/thesis/decide.py`): the units a claim needs come from its first-block standard "
            f"errors, k' = k ((z_a + z_b) se / d)^2 with z_a = {log['z_alpha']:.2f} (Bonferroni over the "
            f"candidates' tests) and power {POWER:g}; the fresh runs are decided alone (the first block's data "
            "unused), with one p-value per claim and Holm's correction over claims in one family across both "
            "blocks -- every first-block claim and every fresh one a member, so what both blocks decide together "
            "keeps a 5 % family-wise error -- and the leave-one-unit-out robustness rule of the report.", "",
            "| claim | kind | first block | limit | units | fresh raw | fresh Holm | robustness | fresh final |",
            "|---|---|---|---|---|---|---|---|---|"]
    for n in needs:
        r = decided.get(n.result.claim.id)
        text.append(f"| {n.result.claim.id} | {n.result.claim.kind} | {n.result.final} | {n.limit} | "
                    f"{n.units or ''} | {r.verdict if r else ''} | {r.adjusted if r else ''} | "
                    f"{'' if r is None or math.isnan(r.robustness) else f'{r.robustness:.2f}'} | "
                    f"{'**' + r.final + '**' if r else n.why} |")
    if demoted:
        text += ["", f"## First-block verdicts the joint family does not hold ({len(demoted)})", "",
                 "Decided in REPORT.md among the first block's claims alone; among both blocks' claims their "
                 "Holm-adjusted p-value is no longer below 0.05:", ""]
        text += [f"* {cid}: now {verdict}" for cid, verdict in demoted.items()]
    for limit in (BUDGET, EFFECT, CAP, TIME):
        chosen = [n for n in needs if n.limit == limit]
        if chosen:
            text += ["", f"## Undecided because {LIMITS[limit]} ({len(chosen)})", ""]
            text += [f"* {n.result.claim.id}: {n.why}" for n in chosen]
    if decided:
        text += ["", "## The fresh tests", "", "| claim | test | estimate [95 % interval] | units | raw | Holm |",
                 "|---|---|---|---|---|---|"]
        text += [f"| {cid} | {t.label} | {_interval(t)} | {t.units} | {t.verdict} | {t.adjusted} |"
                 for cid, r in decided.items() for t in r.tests if t.counted]
    (here / "DECIDE.md").write_text("\n".join(text) + "\n")
