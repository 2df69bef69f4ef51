"""``REPORT.md`` of a reproduction: every claim of ``claims.py`` with the thesis's words, our measurement
(values, difference, 95 % interval, seeds or attempts) and the computed verdicts (raw, Holm-adjusted,
robustness, final); findings, our hypotheses and sanity checks apart; table 3.3 beside
the thesis's; the figures under the thesis's figure numbers; and, where we disagree, what was checked to rule
out a bug of ours.  ``claims.csv`` holds the same verdicts, one row per test.
"""
from __future__ import annotations

import math
import shutil
from pathlib import Path

from sles_jax.engine import results
from sles_jax.thesis import across, claims as claims_lib, figures, plots, protocol, rover_figures, stats, timing
from sles_jax.thesis.measures import LAST_TESTS, RunData

# What was checked to rule out a bug of ours, per run a claim needs: (what, command).
CHECKS = {
    "ou_params": [("OUA equals OU x f(t) = 1 - t/T on the same keys (to 1e-5); OU's stationary variance and mean "
                   "reversion match the closed form; the output is clipped to [-1, 1]",
                   "python -m pytest tests/test_exploration.py -q -k ou"),
                  ("the two other readings of eq. 3.2 (fed back; past its horizon) equal NumPy recursions on the "
                   "same normal draws", "python -m pytest tests/test_ou_study.py -q")],
    "timing": [("each program is timed alone, one agent in a graph of its own, in interleaved rounds; DQN/DDQN and "
                "HER/HERGD are one program each (the switches are data)", "python -m sles_jax.reproduce --scale "
                "quick --dry-run"),
               ("the replay memories' cost per learning step, measured separately",
                "python benchmarks/replay_cost.py --agents 64")],
    "bitflip": [("the vmapped protocol (every n and attempt one agent, the stopping rule applied afterwards) gives "
                 "exactly the thesis's sequential loop", "python -m pytest tests/test_protocol.py -q"),
                ("HER learns random goals where the same agent without relabelling does not",
                 "python -m pytest tests/test_hindsight.py -q"),
                ("HER solves the HER paper's 50-bit flipping (greedy success 0.99-1.00, 3 held-out seeds) where the "
                 "same agents fed the goal but never relabelled stay at 0.00 (benchmarks/RESULTS.md)",
                 "python benchmarks/learning_her.py --n 50 --episodes 60000 --seed 1 --seeds 3"),
                ("PPROP samples P(i) = p_i^alpha / sum p^alpha and updates priorities; the sum tree does not drift",
                 "python -m pytest tests/test_prioritized.py -q"),
                ("DQN (alg. 3) and DDQN (alg. 4) targets against hand-computed values",
                 "python -m pytest tests/test_dqn.py -q")],
    "pendulum": [("the pendulum's dynamics equal Gymnasium's Pendulum-v1 for the same torques",
                  "python -m pytest tests/test_pendulum.py -q"),
                 ("our DDPG solves Gymnasium's own Pendulum-v1 (mean -143 over 8 seeds, RL-Zoo: -152)",
                  "python benchmarks/learning_pendulum.py"),
                 ("DDPG's critic and actor updates against hand-computed values", "python -m pytest tests/test_ddpg.py -q")],
    "rover": [("the kinematic and MJX rovers agree for the same actions; sensors and reward as eq. 4.1/4.2",
               "python -m pytest tests/test_rover.py -q")],
}
FIGURES = [  # (file, thesis figure, caption)
    ("fig_3_2_ou.png", "Fig. 3.2", "OU noise: counted values and value over time for the three settings of table 3.2"),
    ("fig_3_3_oua.png", "Fig. 3.3", "OUA noise, with the mean |noise| over time of the three readings of eq. 3.2"),
    ("fig_3_4_success_nonshaped.png", "Fig. 3.4", "bit-flip protocol, non-shaped reward: success rate"),
    ("fig_3_5_training_time.png", "Fig. 3.5", "training time per method and batch size, each program timed alone"),
    ("fig_3_6_success_shaped.png", "Fig. 3.6", "bit-flip protocol, shaped reward: success rate"),
    ("fig_3_8_pendulum_shaped.png", "Fig. 3.8", "pendulum, shaped reward: greedy test return"),
    ("fig_3_9_pendulum_nonshaped.png", "Fig. 3.9", "pendulum, non-shaped reward: greedy test return"),
    ("fig_4_17_rover.png", "Fig. 4.17", "rover, simple and real agent: greedy test return"),
    ("fig_4_18_trajectory.png", "Fig. 4.18", "rover: a greedy episode of the best agent of each kind"),
    ("fig_4_19_reward_map.png", "Fig. 4.19", "rover: the hybrid reward over the arena, and (c) the ideal one"),
]


def _run_family(name: str) -> str:
    return name.split("_")[0] if name.startswith(("bitflip", "pendulum")) else name


def _copied_or_drawn(run_dir: Path, figs: Path, names: tuple, draw) -> list[str]:
    """The figures a run drew when it finished (the OU study's, the rover's greedy trajectories: seconds each),
    copied; drawn afresh where the run directory lacks one."""
    if all((run_dir / name).is_file() for name in names):
        for name in names:
            shutil.copyfile(run_dir / name, figs / name)
        return list(names)
    return [p.name for p in draw()]


def draw_figures(out: Path, runs: dict[str, RunData]) -> list[str]:
    """Every figure the runs allow, into ``out/figures``; returns the files written."""
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    written = []
    if "ou_params" in runs:
        written += _copied_or_drawn(runs["ou_params"].dir, figs, ("fig_3_2_ou.png", "fig_3_3_oua.png"),
                                    lambda: figures.draw(runs["ou_params"].dir, figs))
    for name, number in (("bitflip_nonshaped", "3_4"), ("bitflip_shaped", "3_6")):
        if name in runs:
            reward = name.split("_")[1]
            written += [p.name for p in protocol.draw(runs[name].dir, out_dir=figs, names={
                "success_rate": f"fig_{number}_success_{reward}.png"})]
    if "timing" in runs:
        rows = runs["bitflip_nonshaped"].dir / "protocol.csv" if "bitflip_nonshaped" in runs else None
        device = runs["timing"].meta["device"]
        written.append(timing.draw_fig_3_5(figs / "fig_3_5_training_time.png", runs["timing"].timing,
                                           results.read_csv(rows) if rows else None,
                                           f"fig 3.5, bit-flip non-shaped, {device}").name)
    for name, file in (("pendulum_shaped", "fig_3_8_pendulum_shaped.png"),
                       ("pendulum_nonshaped", "fig_3_9_pendulum_nonshaped.png"), ("rover", "fig_4_17_rover.png")):
        if name in runs:
            run = runs[name]
            written.append(plots.curve_figure(run.meta, run.curves, "eval_return",
                                              plots.value_label(run.meta, "eval_return"), figs / file).name)
    if "rover" in runs:
        written += _copied_or_drawn(runs["rover"].dir, figs, ("fig_4_18_trajectory.png", "fig_4_19_reward_map.png"),
                                    lambda: figures.rover_figures_of(runs["rover"].dir, runs["rover"].meta, figs))
    elif written:
        written.append(rover_figures.draw_reward_maps(figs / "fig_4_19_reward_map.png").name)
    return written


def fmt(x: float | None) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if x == 0 or 1e-3 <= abs(x) < 1e5:
        return f"{x:.3g}" if abs(x) < 1000 else f"{x:,.0f}"
    return f"{x:.2e}"


def measured(t: claims_lib.TestResult) -> tuple[str, str, str]:
    """(A, B, difference [interval]) of a test as text."""
    if t.interval is None:
        return "-", "-", f"not measured: {t.reason}"
    iv = t.interval
    if t.ratio:
        return (f"{math.exp(t.a) * 1e3:.3g} ms", f"{math.exp(t.b) * 1e3:.3g} ms",
                f"ratio {math.exp(iv.value):.3g} [{math.exp(iv.low):.3g}, {math.exp(iv.high):.3g}]")
    b = fmt(t.b) if t.b is not None else f"threshold {fmt(t.threshold)}"
    what = "A - B" if t.b is not None else "A"
    return fmt(t.a), b, f"{what} = {fmt(iv.value)} [{fmt(iv.low)}, {fmt(iv.high)}]" + (" paired" if iv.paired else "")


def expectation(t: claims_lib.TestResult) -> str:
    if t.relation == "~":
        return f"|{'A - B' if t.b is not None else 'A'}| <= {fmt(t.margin)}"
    value = f"{math.exp(t.threshold):.3g}x" if t.ratio else fmt(t.threshold)
    side = "A / B" if t.ratio else ("A - B" if t.b is not None else "A")
    return f"{side} {t.relation} {value}"


def table_3_3(evaluated: list[claims_lib.ClaimResult]) -> list[str]:
    """Per class, the thesis's pick beside ours: the candidate(s) of the highest point value, ties all named
    (so that a tie is not shown as the thesis's pick)."""
    lines = ["| reward | class | thesis | ours (highest point value) | verdict |", "|---|---|---|---|---|"]
    for r in evaluated:
        if not r.claim.id.startswith("table_3_3_"):
            continue
        values = {}
        for t in r.tests:
            if t.names and t.interval is not None:
                values[t.names[0]], values[t.names[1]] = t.a, t.b
        top = [name for name, v in values.items() if v == max(values.values())]
        ours = " = ".join(top) + (" (tied)" if len(top) > 1 else "") if values else "(not measured)"
        cls, pick = r.claim.quote.split(": ")
        reward = cls.rsplit(", ", 1)[1]
        lines.append(f"| {reward} | {cls.rsplit(', ', 1)[0]} | {pick} | {ours} | {r.final} |")
    return lines


def _runs_table(runs: dict[str, RunData], log: dict) -> list[str]:
    lines = ["| stage | what ran | wall time here | run directory |", "|---|---|---:|---|"]
    for name, run in runs.items():
        entry = log["stages"].get(name, {})
        seconds = entry.get("seconds")
        lines.append(f"| {name} | {entry.get('what', run.meta.get('description', ''))} | "
                     f"{f'{seconds / 60:.1f} min' if seconds else 'reused'} | `{run.dir}` |")
    return lines


def _sessions(log: dict) -> list[str]:
    load = lambda avg: "/".join(f"{x:.2f}" for x in avg)  # noqa: E731
    total = sum(e["seconds"] for e in log["stages"].values())
    lines = [f"The stages took **{total / 60:.1f} min** of wall time in all. Invocations (wall time; the process's "
             "CPU time, all threads, which is about what it takes on an idle machine; load average over 1/5/15 min "
             "before and after -- other work shares these cores, so where the load exceeds their number the wall "
             "times are upper bounds):", ""]
    for s in log["sessions"]:
        cpu = f", {s['cpu_s'] / 60:.1f} min of CPU" if s.get("cpu_s") is not None else ""
        lines.append(f"* `{' '.join(['python -m sles_jax.reproduce', *s['command'][1:]])}` on {s['device']}, "
                     f"finished {s['finished']}: {s['wall_s'] / 60:.1f} min{cpu}, load {load(s['load_before'])} "
                     f"before, {load(s['load_after'])} after; stages {', '.join(s['stages'])}")
    return lines


def _tally(evaluated: list, kind: str, attribute: str) -> str:
    chosen = [getattr(r, attribute) for r in evaluated if r.claim.kind == kind]
    return ", ".join(f"{sum(v == verdict for v in chosen)} {verdict}" for verdict in
                     (stats.AGREES, stats.DISAGREES, stats.UNDECIDED))


def _robustness(r: claims_lib.ClaimResult) -> str:
    return "-" if math.isnan(r.robustness) else f"{r.robustness:.2f}"


METHOD = (
    "**How to read a test.** A and B are the two arms' values (a bit-flip arm: the protocol's success rate or "
    "largest n solved, averaged over its (method, batch size) cells; a pendulum or rover arm: the mean greedy "
    f"test return of the last {LAST_TESTS} tests, per seed averaged over the arm's agents). The bracket is a "
    f"{int(stats.LEVEL * 100)} % interval of A - B: the value +- t(0.975, k - 1) x se, with se the bootstrap "
    f"standard deviation ({stats.N_BOOT:,} draws from a generator seeded by the claim's id) times "
    "sqrt(k / (k - 1)) over the k units (seeds, attempts, runs, timed repeats) -- for a mean, Student's t "
    "interval -- paired where both arms share their seeds (resampled together). The bit-flip protocol's draws "
    "redraw every attempt's outcome from its n's Jeffreys-smoothed success rate (s + 1/2) / (A + 1), so the "
    "largest solved n can move both ways, and take the normal quantile; two arms over the same attempts redraw "
    "each attempt's pair of outcomes from the smoothed shares of the four joint outcomes the attempts showed "
    "((c + 1/4) / (A + 1)), so they move together as much as their real outcomes did. A share whose k units are "
    "all 0 or all 1 has its standard error floored at the Jeffreys one. In simulation at 5 units this covers "
    "0.955 of normal means, 0.94-1.00 of 0/1 shares, 0.96-0.99 of the protocol's statistics and 0.94-0.99 of a "
    "difference of two protocol arms (0.96-0.98 at 34 attempts), where the percentile bootstrap used before "
    "covered 0.850 of means and the old pairing of protocol arms (shared uniforms) 0.87-0.88 of differences "
    "(`tests/test_claims.py`); it still covers only 0.82 of a heavily skewed (lognormal) mean. A test "
    "**agrees** when the interval lies wholly on the thesis's side of its threshold, **disagrees** when wholly "
    "on the other, and is **undecided** when it straddles; a claim agrees when all its tests agree and "
    "disagrees when any disagrees.")
MULTIPLICITY = (
    "**Many claims, one report.** Every test's interval is a 95 % one, so among the report's many claims some "
    "would decide by chance alone. The *Holm* column corrects for that, claim by claim: each measured test's "
    "two-sided p-values (twice the one-sided p of its t statistic, towards agreeing and towards disagreeing; "
    "for a 'similar' test the two one-sided tests' larger p) give the claim one p-value -- to agree, the "
    "largest of its tests' (all must agree), to disagree, the smallest times its number of tests (one "
    "suffices: Bonferroni within the claim), the smaller of the two in the direction it points -- and these "
    "enter Holm's step-down procedure over the family of the findings and our hypotheses (the sanity checks "
    "are a family of their own), which keeps the chance of any false claim verdict in the family at most 5 %; "
    "`--decide` later runs one Holm family across this report's claims and its fresh ones together, and lists "
    "any verdict of this report that the larger family no longer holds. "
    "A test's Holm verdict is its own at its claim's multiplier. **Robustness** is the share of the claim's leave-one-unit-out subsets (the j-th seed or "
    f"attempt left out of every sample) whose raw verdict is the claim's. The **verdict** is the Holm-adjusted "
    f"one, reported undecided where the robustness is below {stats.ROBUST:g}. A precondition that did not "
    "agree (the comparison arm learned nothing at this budget) leaves a claim undecided. Sanity checks hold by "
    "construction -- they check our code, not the thesis -- and are not counted among the findings; our own "
    "hypotheses are apart too.")
ACROSS = (
    "Each learner and each memory over the four tasks it ran on, as rliable aggregates across tasks (Agarwal et al. "
    "2021): the interquartile mean (IQM) and the mean of per-run scores, with rliable's stratified-bootstrap 95 % "
    "intervals (runs resampled within each task). A run's score is in [0, 1] on every task: on bit-flip the share "
    "of the group's (method, batch size, n) agents of that attempt that solved, on the pendulum the share of its "
    f"last {LAST_TESTS} tests' steps held upright (within 1 degree). Each task keeps as many runs as the task "
    "with the fewest (rliable takes one run count). Descriptive only: no claim reads these, and a percentile "
    "bootstrap over 5 runs per task covers less than its nominal 95 % (`sles_jax/thesis/across.py`).")
SECTIONS = ((claims_lib.FINDING, "The thesis's findings"), (claims_lib.OURS, "Our hypotheses"),
            (claims_lib.SANITY, "Sanity checks (hold by construction)"))


def _bimodal_note(evaluated: list) -> list[str]:
    """The claims whose tests read an arm with per-seed values in two clusters (``stats.bimodal``)."""
    flagged = [r.claim.id for r in evaluated if any(t.bimodal for t in r.tests)]
    if not flagged:
        return []
    return [f"**Bimodal seeds.** In {len(flagged)} claim{'s' if len(flagged) != 1 else ''} a test reads an arm whose per-seed values fall into two "
            "clusters (a few seeds learned, the rest not; the units column says how they split): its mean is "
            "decided by how many seeds land in each, which 5 seeds say little about, and a cluster no seed "
            "reached is not seen at all. `--decide` gives these claims at least "
            f"{stats.BIMODAL_UNITS} seeds: {', '.join(flagged)}.", ""]


def render(scale: str, evaluated: list, runs: dict[str, RunData], log: dict, written: list[str]) -> str:
    counts = {k: sum(r.claim.kind == k for r in evaluated) for k, _ in SECTIONS}
    out = [f"# The thesis's findings, checked (`--scale {scale}`)", "", *_sessions(log), "",
           f"**{len(evaluated)} claims: {counts[claims_lib.FINDING]} findings of the thesis -- "
           f"{_tally(evaluated, claims_lib.FINDING, 'final')}** (before Holm's correction and the robustness "
           f"rule: {_tally(evaluated, claims_lib.FINDING, 'verdict')}); {counts[claims_lib.OURS]} hypotheses of "
           f"ours: {_tally(evaluated, claims_lib.OURS, 'final')}; {counts[claims_lib.SANITY]} sanity checks: "
           f"{_tally(evaluated, claims_lib.SANITY, 'final')}. Every verdict is computed by "
           "`sles_jax/thesis/claims.py` from the run directories below; none is typed by hand.", "",
           METHOD, "", MULTIPLICITY, "", *_bimodal_note(evaluated), "## Verdicts", "",
           "| # | claim | kind | section | raw | Holm | robustness | verdict | first test: measured |",
           "|---:|---|---|---|---|---|---:|---|---|"]
    for k, r in enumerate(evaluated, 1):
        first = r.tests[0]
        note = f" (precondition: {r.unmet})" if r.unmet else ""
        out.append(f"| {k} | [{r.claim.id}](#{k}-{r.claim.id.replace('_', '-')}) | {r.claim.kind} | "
                   f"{r.claim.section} | {r.verdict} | {r.adjusted} | {_robustness(r)} | **{r.final}** | "
                   f"{measured(first)[2]}{note} |")
    scale_note = ("These runs are cut to fit half an hour on two CPU cores: every comparison keeps 5 seeds (bit-flip: 5 "
                  "attempts per n), while episodes, the n range, the batch sizes and the rover's horizon shrink (the "
                  "thesis: 50 episodes per attempt, n up to 32, batch 16/32/64/128, pendulum 250 episodes x 300 steps, "
                  "rover 1 500 episodes with 64 seeds); a verdict here is a verdict at this budget. "
                  "`python -m sles_jax.reproduce --scale thesis --dry-run` lists the full protocol's stages."
                  if scale == "quick" else "These are the thesis's protocol in full.")
    out += ["", "## Runs", "", *_runs_table(runs, log), "", scale_note, "",
            "## Table 3.3 beside the thesis's", "", *table_3_3(evaluated), "",
            "## Across tasks", "", ACROSS, "", *across.table(runs), ""]
    numbered = list(enumerate(evaluated, 1))
    for kind, title in SECTIONS:
        out += [f"## {title}", ""]
        for k, r in ((k, r) for k, r in numbered if r.claim.kind == kind):
            out += _claim_section(k, r, scale)
    out += ["## Figures", ""]
    for file, number, caption in FIGURES:
        if file in written:
            out += [f"### {number}", "", f"![{number}](figures/{file})", "", caption + ".", ""]
    return "\n".join(out)


def _claim_section(k: int, r: claims_lib.ClaimResult, scale: str) -> list[str]:
    c = r.claim
    out = [f"### {k}. {c.id.replace('_', '-')}: {r.final}", "", f"> {c.quote}", "",
           f"Thesis {c.section}, {c.figure}. Test: {c.reading}. Raw verdict {r.verdict}, after Holm {r.adjusted}, "
           f"robustness {_robustness(r)}" + (f"; precondition not met: {r.unmet}" if r.unmet else "") + ".", "",
           "| test | A | B | measured [95 %] | thesis expects | units | raw | Holm | units left out: same |",
           "|---|---|---|---|---|---|---|---|---|"]
    for t in r.tests:
        a, b, diff = measured(t)
        same = f"{sum(v == t.verdict for v in t.left_out)}/{len(t.left_out)}" if t.left_out else "-"
        holm = "not counted: repeats " + t.repeat_of if t.repeat_of else t.adjusted
        out.append(f"| {t.label} | {a} | {b} | {diff} | {expectation(t)} | {t.count} | {t.verdict} | {holm} | "
                   f"{same} |")
    if r.verdict == stats.DISAGREES:
        out += ["", "What we checked to rule out a bug of ours:", ""]
        for what, command in c.checks:
            out.append(f"* {what}: `{command}`")
        for run in c.runs:
            for what, command in CHECKS.get(_run_family(run), []):
                out.append(f"* {what}: `{command}`")
        out.append(f"* the budget: this is `--scale {scale}` (see Runs); "
                   "`python -m sles_jax.reproduce --scale thesis` runs the thesis's protocol in full")
    return [*out, ""]


def write(out: Path, scale: str, run_dirs: dict[str, Path], log: dict) -> Path:
    runs = {name: RunData(name, d) for name, d in run_dirs.items()}
    evaluated = claims_lib.judge(runs)
    written = draw_figures(out, runs)
    rows = [{"claim": r.claim.id, "kind": r.claim.kind, "section": r.claim.section, "claim_verdict": r.final,
             "claim_raw": r.verdict, "claim_holm": r.adjusted, "robustness": r.robustness, "precondition": r.unmet,
             "test": t.label, "a": t.a, "b": t.b, "value": t.interval.value if t.interval else "",
             "low": t.interval.low if t.interval else "", "high": t.interval.high if t.interval else "",
             "se": t.interval.se if t.interval else "", "df": t.interval.df if t.interval else "",
             "relation": t.relation, "threshold": t.threshold, "margin": t.margin, "units": t.count,
             "verdict": t.verdict, "p_agree": t.p[0], "p_disagree": t.p[1], "holm": t.adjusted,
             "repeat_of": t.repeat_of, "reason": t.reason} for r in evaluated for t in r.tests]
    results.write_csv(out / "claims.csv", rows)
    path = out / "REPORT.md"
    path.write_text(render(scale, evaluated, runs, log, written) + "\n")
    return path

