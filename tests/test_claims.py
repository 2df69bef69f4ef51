"""The thesis's claims as data (sles_jax/thesis/claims.py): every verdict on hand-built results whose answer
is known, a wrong predicate fails, and the statistics against hand-computed values."""
import copy
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from sles_jax.thesis import claims, stats
from sles_jax.thesis.measures import RunData
from sles_jax.thesis.protocol import sequential_outcome
from tests import thesis_world


@pytest.fixture(autouse=True, scope="module")
def fewer_draws():
    """1 000 bootstrap draws instead of the report's 4 000: the hand-built worlds' contrasts are far wider than
    the standard error's draw noise at 1 000 (about 2 %), and the claims' tests run 4x faster."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(stats, "N_BOOT", 1000)
        yield


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    root = tmp_path_factory.mktemp("worlds")
    return {w: {name: RunData(name, d) for name, d in thesis_world.build(root, w).items()} for w in ("thesis", "null")}


@pytest.fixture(scope="module")
def thesis_results(worlds):
    """Every claim evaluated in the thesis world, once (a test that changes them works on a copy)."""
    return [claims.evaluate(c, worlds["thesis"]) for c in claims.CLAIMS]


# ---------------------------------------------------------------------------------------------- statistics

@pytest.mark.parametrize("low, high, relation, expected", [
    (0.1, 0.5, ">", "agrees"), (-0.5, -0.1, ">", "disagrees"), (-0.1, 0.5, ">", "undecided"),
    (-0.5, -0.1, "<", "agrees"), (0.1, 0.5, "<", "disagrees"), (0.0, 0.0, ">", "undecided"),
])
def test_verdict_is_where_the_interval_lies(low, high, relation, expected):
    assert stats.verdict(stats.Interval(0.0, low, high, False), relation) == expected


def test_similar_verdicts_use_the_margin():
    iv = lambda lo, hi: stats.Interval(0.0, lo, hi, False)  # noqa: E731
    assert stats.verdict(iv(-0.04, 0.03), "~", margin=0.05) == "agrees"
    assert stats.verdict(iv(0.06, 0.2), "~", margin=0.05) == "disagrees"
    assert stats.verdict(iv(-0.03, 0.2), "~", margin=0.05) == "undecided"
    assert stats.overall(["agrees", "undecided"]) == "undecided"
    assert stats.overall(["agrees", "disagrees", "undecided"]) == "disagrees"
    assert stats.overall(["agrees", "agrees"]) == "agrees"


def test_pairing_uses_the_same_seeds_for_both_arms():
    """B is A minus 1 on every seed but seeds differ by much more: paired the difference is exactly 1, unpaired
    the interval straddles 0."""
    a = np.array([10.0, 40.0, 20.0, 50.0, 30.0])
    seeds = ("seed", (0, 1, 2, 3, 4))
    iv = stats.interval(stats.mean_sample(a, seeds), stats.mean_sample(a - 1, seeds), stats.rng_for("p"))
    assert iv.paired and (iv.value, iv.low, iv.high) == pytest.approx((1.0, 1.0, 1.0))
    iv = stats.interval(stats.mean_sample(a, seeds), stats.mean_sample(a - 1, ("seed", (5, 6, 7, 8, 9))),
                        stats.rng_for("p"))
    assert not iv.paired and iv.low < 0 < iv.high


def test_interval_of_a_mean_is_students_t_and_is_reproducible():
    """For a mean the bootstrap standard error times sqrt(k / (k - 1)) is s / sqrt(k): the interval is the
    textbook t interval (to the bootstrap's noise at 4 000 draws, about 1 %)."""
    from scipy import stats as scipy_stats

    v = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    s = stats.mean_sample(v, ("seed", tuple(range(5))))
    first, again = (stats.interval(s, None, stats.rng_for("x"), n_boot=4000) for _ in range(2))
    assert first == again and first.value == pytest.approx(6.2) and first.df == 4
    half = scipy_stats.t.ppf(0.975, 4) * v.std(ddof=1) / np.sqrt(5)  # 7.26
    assert (first.high - first.low) / 2 == pytest.approx(half, rel=0.03)
    assert (first.high + first.low) / 2 == pytest.approx(6.2)
    assert not np.array_equal(s.draw(stats.rng_for("x"), 50), s.draw(stats.rng_for("y"), 50))  # other claim, draws


def test_zero_spread_in_five_zero_one_units_is_not_certainty():
    """Five seeds that never reach the goal: the Jeffreys floor sqrt(p (1 - p) / 5), p = 0.5 / 6, gives the
    interval +- 2.776 * 0.1236; values that vary, or equal values strictly inside (0, 1), get no floor."""
    iv = stats.interval(stats.mean_sample(np.zeros(5), ("seed", tuple(range(5))), proportion=True), None,
                        stats.rng_for("z"))
    p = 0.5 / 6
    assert iv.se == pytest.approx(np.sqrt(p * (1 - p) / 5)) and iv.high == pytest.approx(2.7764 * 0.12359, rel=1e-3)
    assert stats.jeffreys_floor(np.full(5, 0.4)) == 0 and stats.jeffreys_floor(np.array([0, 1, 0, 0, 0.0])) == 0
    assert stats.mean_sample(np.zeros(5), ("seed",)).floor == 0  # not a proportion: no floor


def test_protocol_outcome_by_hand():
    # n=1: both attempts solve; n=2: one does; n=3: none -> the protocol stops after n=3 (its attempts count)
    success = np.array([[[True, True], [False, True], [False, False], [True, True]]])
    assert stats.protocol_outcome(success[:, None], "success_rate")[0] == pytest.approx(3 / 6)
    assert stats.protocol_outcome(success[:, None], "max_n")[0] == 2
    assert sequential_outcome({n + 1: list(s) for n, s in enumerate(success[0])}) == [1, 2, 3]
    # attempt 0 alone: n=1 solves, n=2 does not -> stop after n=2, 1 success in 2 attempts
    assert stats.protocol_outcome(success[:, None, :, :1], "success_rate")[0] == pytest.approx(2 / 4)
    assert stats.protocol_outcome(success[:, None, :, :1], "max_n")[0] == 1
    # a cell that solves everything reaches the cap: success 1, max n = N
    assert stats.protocol_outcome(np.ones((1, 1, 4, 2), bool), "max_n")[0] == 4


def test_the_largest_solved_n_has_an_interval_on_both_sides():
    """Every attempt solves n <= 3 and none solves n = 4: resampling attempts could never exceed 3 (the old
    bootstrap's ceiling); redrawn outcomes at the smoothed rate 0.5 / 6 solve n = 4 in about 35 % of draws."""
    success = np.zeros((1, 6, 5), bool)
    success[:, :3] = True
    sample = stats.protocol_sample(success, "max_n", ("attempt",), "")
    iv = stats.interval(sample, None, stats.rng_for("m"))
    assert sample.point() == 3 and iv.low < 3 < iv.high
    draws = sample.stat(sample.draw(stats.rng_for("m"), 4000))
    assert 0.30 < np.mean(draws > 3) < 0.40 and np.mean(draws < 3) < 0.01
    assert sample.less(0).k == 4 and stats.same_units(sample.less(2), sample.less(2))


def test_p_values_decide_as_the_interval_does_and_holm_by_hand():
    rng = np.random.default_rng(5)
    for _ in range(200):
        v, se = rng.normal(0, 2), rng.uniform(0.1, 2)
        half = 2.7764451 * se
        iv = stats.Interval(v, v - half, v + half, False, se, 4)
        for relation, margin in ((">", 0.0), ("<", 0.0), ("~", 1.5)):
            p_agree, p_disagree = stats.p_values(iv, relation, 0.3, margin)
            verdict = stats.verdict(iv, relation, 0.3, margin)
            assert (verdict == "agrees") == (p_agree < 0.025) and (verdict == "disagrees") == (p_disagree < 0.025)
    # m = 4: sorted 0.01, 0.02, 0.03, 0.5 -> 4 x 0.01, 3 x 0.02, max(0.06, 2 x 0.03), 0.5
    assert stats.holm([0.03, 0.5, 0.01, 0.02]) == pytest.approx([0.06, 0.5, 0.04, 0.06])


# ---------------------------------------------------------------------------------------------- claims

THESIS = Path("/work/shared/thesis/bechtold2019_self_learning_embedded_system.txt")


def normalise(text: str) -> str:
    text = text.replace("\\theta", "θ").replace("\\sigma", "σ").replace("$", "").replace("*", "")
    return re.sub(r"\s+([.,;:)])", r"\1", re.sub(r"\(\s+", "(", " ".join(text.split())))


def test_there_are_at_least_57_claims_each_with_its_words_section_test_and_kind():
    assert len(claims.CLAIMS) >= 57 and len({c.id for c in claims.CLAIMS}) == len(claims.CLAIMS)
    for c in claims.CLAIMS:
        assert c.quote and c.section and c.figure and c.reading and c.runs and c.tests and c.kind in claims.KINDS, c.id
    kinds = {k: [c.id for c in claims.CLAIMS if c.kind == k] for k in claims.KINDS}
    assert set(kinds[claims.SANITY]) == {"ou_abrupt", "ou_fine", "ou_entire", "oua_decreases", "time_batch"}
    assert set(kinds[claims.OURS]) == {"oua_feedback_late_rise", "oua_overrun_late_rise"}


@pytest.mark.skipif(not THESIS.is_file(), reason="the thesis text is not on this machine")
def test_every_quote_is_the_thesis_verbatim():
    text = normalise(THESIS.read_text())
    for c in claims.CLAIMS:
        if c.id.startswith("table_3_3"):
            continue  # "class: pick", a table cell
        for part in c.quote.split(" [...] "):
            assert normalise(part) in text, (c.id, part)


@pytest.mark.slow
def test_every_claim_agrees_in_the_thesis_world(thesis_results):
    verdicts = {r.claim.id: r for r in thesis_results}
    wrong = {k: [(t.label, t.verdict, t.reason) for t in r.tests] for k, r in verdicts.items() if r.verdict != "agrees"}
    assert wrong == {}


def _mutated(claim):
    """The claim with every predicate reversed: directions flipped, 'similar' moved off its value, the table's
    pick replaced by another candidate that must beat the others outright."""
    tests = []
    for t in claim.tests:
        if isinstance(t, claims.Best):  # another pick, which must beat the rest outright
            other = dict(t.expected, replay="expr" if t.expected.get("replay") == "pprop" else "pprop")
            tests.append(dataclasses.replace(t, expected=other, noninferior=0.0))
        elif t.relation == "~":
            tests.append(dataclasses.replace(t, threshold=t.threshold + 10 * t.margin))
        else:
            tests.append(dataclasses.replace(t, relation="<" if t.relation == ">" else ">"))
    return dataclasses.replace(claim, tests=tuple(tests))


@pytest.mark.parametrize("claim", [c if i % 4 == 0 else pytest.param(c, marks=[pytest.mark.slow, pytest.mark.full])
                                   for i, c in enumerate(claims.CLAIMS)], ids=lambda c: c.id)
def test_a_wrong_predicate_disagrees_in_the_thesis_world(claim, worlds):
    """Every claim reversed disagrees (a quarter of them in the default tier, all with -m full)."""
    assert claims.evaluate(_mutated(claim), worlds["thesis"]).verdict == "disagrees"


def test_comparisons_are_undecided_where_arms_differ_only_by_seed_noise(worlds):
    null = worlds["null"]
    for cid in ("pend_s_ddpg_best", "pend_s_egc_beats_ou", "pend_ns_batch_helps", "bf_ns_her_beats_plain",
                "bf_s_pprop_slightly_better", "table_3_3_dis_cont_shaped"):
        claim = next(c for c in claims.CLAIMS if c.id == cid)
        assert claims.evaluate(claim, null).verdict == "undecided", cid


def test_a_missing_run_or_horizon_is_undecided_with_the_reason(worlds):
    partial = {k: v for k, v in worlds["thesis"].items() if k != "rover"}
    claim = next(c for c in claims.CLAIMS if c.id == "rover_real_never_learns")
    result = claims.evaluate(claim, partial)
    assert result.verdict == "undecided" and "not available" in result.tests[0].reason
    short = next(c for c in claims.CLAIMS if c.id == "rover_simple_stops_improving")
    arm = short.tests[0].a
    longer = dataclasses.replace(short, tests=(dataclasses.replace(short.tests[0], a=dataclasses.replace(
        arm, episode=3000)),))
    result = claims.evaluate(longer, worlds["thesis"])
    assert result.verdict == "undecided" and "episode 3000" in result.tests[0].reason


@pytest.mark.parametrize("last_episode, expected", [(150, "undecided"), (250, "agrees")])
def test_a_short_rover_run_can_confirm_positive_by_400_but_not_refute_it(last_episode, expected, tmp_path):
    """The simple agent's return in the thesis world is -500 at episode 150 and +2 500 at 250."""
    run = RunData("rover", thesis_world.rover(tmp_path, "thesis", last_episode))
    claim = next(c for c in claims.CLAIMS if c.id == "rover_simple_positive_by_400")
    result = claims.evaluate(claim, {"rover": run})
    assert result.verdict == expected and f"episode {last_episode}" in result.tests[0].count


def test_table_3_3_names_every_candidate_tied_at_the_top():
    from sles_jax.thesis import report
    cell = next(c for c in claims.CLAIMS if c.id == "table_3_3_dis_dis_shaped")
    iv = stats.Interval(0.0, 0.0, 0.0, True)
    tests = [claims.TestResult(f"{a} vs {b}", "undecided", va, vb, iv, names=(a, b))
             for a, b, va, vb in (("DDQN, PPROP", "DQN, EXPR", 1.0, 1.0), ("DDQN, PPROP", "DQN, HER", 1.0, 0.8))]
    header, rule, row = report.table_3_3([claims.ClaimResult(cell, "undecided", tests)])
    assert row == ("| shaped | dis. action space, dis. state space | DDQN, PPROP | DDQN, PPROP = DQN, EXPR (tied) "
                   "| undecided |")
    tests[0].b = 0.9
    assert report.table_3_3([claims.ClaimResult(cell, "undecided", tests)])[2].endswith("| DDQN, PPROP | undecided |")


def _coverage_of(make, truth, trials, seed):
    """The share of ``trials`` samples ``make(rng)`` whose report interval holds ``truth``."""
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(trials):
        iv = stats.interval(make(rng), None, rng, n_boot=1000)
        hits += iv.low <= truth <= iv.high
    return hits / trials


def test_interval_coverage_at_five_units_holds_and_a_narrow_interval_fails():
    """Issue 30's coverage check on synthetic data with known answers, 5 units as the quick report has.
    Measured (more trials than here): normal means 0.955; 0/1 units with the Jeffreys floor 0.94-1.00 for
    p = 0.05 .. 0.95; the bit-flip protocol on a logistic success curve (p_n = 1 / (1 + e^(n - 4)), n = 1..8,
    5 attempts) 0.96 (success rate) and 0.99 (largest n), on a flat p = 0.5 0.93 / 0.94.  Known short: a
    lognormal mean covers 0.82 at 5 units (heavy skew needs more seeds).  The percentile bootstrap the report
    used before covers 0.850 of normal means -- the check fails an interval that is too narrow, as it must."""
    seeds = ("seed", tuple(range(5)))
    normal = _coverage_of(lambda r: stats.mean_sample(r.standard_normal(5), seeds), 0.0, 1500, seed=1)
    assert 0.93 <= normal <= 0.97, normal
    for p in (0.1, 0.5, 0.9):
        share = _coverage_of(lambda r: stats.mean_sample((r.random(5) < p).astype(float), seeds, proportion=True),
                             p, 600, seed=2)
        assert share >= 0.93, (p, share)
    rate = 1 / (1 + np.exp(np.arange(1, 9) - 4.0))
    many = np.random.default_rng(3).random((1, 50_000, 8, 5)) < rate[None, None, :, None]
    for statistic in ("success_rate", "max_n"):
        truth = stats.protocol_outcome(many, statistic).mean()  # the statistic's expectation at 5 attempts
        share = _coverage_of(lambda r: stats.protocol_sample(r.random((1, 8, 5)) < rate[None, :, None], statistic,
                                                             ("attempt",), ""), truth, 400, seed=4)
        assert share >= 0.93, (statistic, share)
    boot = stats.coverage(lambda v, r: stats.percentile_bounds(v, r, n_boot=1000), 5, 4000, seed=1)
    assert boot < 0.90, boot
    narrow = stats.coverage(lambda v, r: (v.mean(-1) - 0.5 * v.std(-1, ddof=1), v.mean(-1) + 0.5 * v.std(-1, ddof=1)),
                            5, 4000, seed=2)
    assert narrow < 0.93


def _two_arm_coverage(make, truth, trials, seed, n_boot=1000):
    """The share of ``trials`` pairs of samples ``make(rng) -> (a, b)`` whose interval of ``a - b`` holds
    ``truth``."""
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(trials):
        iv = stats.interval(*make(rng), rng, n_boot=n_boot)
        hits += iv.low <= truth <= iv.high
    return hits / trials


LOGISTIC = {c: 1 / (1 + np.exp(np.arange(1, 9) - c)) for c in (4.0, 5.0)}  # p_n of two methods, n = 1..8


def _protocol_truth(statistic, cells, attempts):
    """E[statistic of method 4.0] - E[statistic of method 5.0] at ``attempts`` attempts, by simulation."""
    rng = np.random.default_rng(99)
    value = lambda c: stats.protocol_outcome(rng.random((cells, 20_000, 8, attempts))
                                             < LOGISTIC[c][None, None, :, None], statistic).mean()
    return value(4.0) - value(5.0)


def _protocol_arms(statistic, cells, attempts):
    arm = lambda r, c: stats.protocol_sample(r.random((cells, 8, attempts)) < LOGISTIC[c][None, :, None],
                                             statistic, ("attempt",), "")
    return lambda r: (arm(r, 4.0), arm(r, 5.0))


@pytest.mark.full
@pytest.mark.slow
def test_two_arm_intervals_cover_paired_and_unpaired_at_5_and_34_units():
    """Issue 45: the report's tests are differences of two arms.  Per-seed means, paired (the arms share seeds,
    and a seed effect) and unpaired, at 5 and 34 seeds; the protocol's success rate and largest n at 5 attempts
    (4 cells at 34: the next test) (two methods on logistic success curves, outcomes independent,
    as two agents' are), the arms' outcomes drawn jointly from the attempts' joint outcomes.  Measured, two
    seeds each: success rate 0.939 / 0.959 (5 attempts, 1 000 trials), 0.977 / 0.980 (34, 300 trials),
    0.963 / 0.967 (4 cells, 34), largest n 0.990 / 0.997 (5).  The old pairing of protocol arms by shared
    uniforms against each arm's own rate covered 0.87-0.88 of the success rate's difference: the check fails
    it."""
    for k in (5, 34):
        seeds, others = ("seed", tuple(range(k))), ("seed", tuple(range(k, 2 * k)))

        def paired(r):
            z = 3 * r.standard_normal(k)  # the seed's own effect, shared by both arms
            return (stats.mean_sample(z + r.standard_normal(k), seeds),
                    stats.mean_sample(z + 0.5 + r.standard_normal(k), seeds))

        unpaired = lambda r: (stats.mean_sample(r.standard_normal(k), seeds),
                              stats.mean_sample(0.5 + 2 * r.standard_normal(k), others))
        for make in (paired, unpaired):
            assert _two_arm_coverage(make, -0.5, 600, seed=k) >= 0.93, (k, make.__name__)
    for statistic, cells, attempts, trials in (("success_rate", 1, 5, 1000), ("max_n", 1, 5, 300)):
        share = _two_arm_coverage(_protocol_arms(statistic, cells, attempts),
                                  _protocol_truth(statistic, cells, attempts), trials, seed=1)
        assert share >= 0.93, (statistic, cells, attempts, share)

    rng, truth, hits = np.random.default_rng(5), _protocol_truth("success_rate", 1, 5), 0
    for _ in range(200):  # the old pairing: one set of uniforms redraws both arms
        a, b = _protocol_arms("success_rate", 1, 5)(rng)
        d = a.draw(rng, 1000)
        half = 1.96 * np.std(a.stat(d) - b.stat(d), ddof=1)
        hits += abs(a.value - b.value - truth) <= half
    assert hits / 200 < 0.93, hits / 200


@pytest.mark.full
@pytest.mark.slow
def test_two_protocol_arms_cover_averaged_over_four_cells_at_34_attempts():
    """The same check at 34 attempts, averaged over 4 (method, batch size) cells (measured: 0.963 and 0.967)."""
    share = _two_arm_coverage(_protocol_arms("success_rate", 4, 34), _protocol_truth("success_rate", 4, 34), 300,
                              seed=1)
    assert share >= 0.93, share


def test_an_equivalence_verdict_at_the_margin_agrees_rarely():
    """A "~" test agrees when the interval of the difference lies inside +-margin (two one-sided tests at
    2.5 % each): where the true difference sits on the margin, fewer than 5 % of samples agree (paired seeds,
    5 and 34 of them; the protocol's success rate, 34 attempts)."""
    for k in (5, 34):
        seeds = ("seed", tuple(range(k)))
        rng, agree = np.random.default_rng(k), 0
        for _ in range(400):
            z = 3 * rng.standard_normal(k)  # the seed effect both arms share
            a = stats.mean_sample(z + 1.0 + rng.standard_normal(k), seeds)  # truth: a - b = 1.0 = the margin
            b = stats.mean_sample(z + rng.standard_normal(k), seeds)
            agree += stats.verdict(stats.interval(a, b, rng, n_boot=500), "~", 0.0, 1.0) == stats.AGREES
        assert agree / 400 < 0.05, (k, agree / 400)
    margin, rng, agree = _protocol_truth("success_rate", 1, 34), np.random.default_rng(7), 0
    for _ in range(200):
        iv = stats.interval(*_protocol_arms("success_rate", 1, 34)(rng), rng, n_boot=500)
        agree += stats.verdict(iv, "~", 0.0, margin) == stats.AGREES
    assert agree / 200 < 0.05, agree / 200


def test_holm_over_the_family_and_the_robustness_rule_give_the_final_verdicts(thesis_results):
    evaluated = claims.decide(copy.deepcopy(thesis_results))
    family = [r for r in evaluated if r.claim.kind != claims.SANITY and not r.unmet]
    # the thesis world has no disagreeing direction: a claim's p is its tests' largest two-sided agree p
    # (1 while one is unmeasured), and it agrees after Holm exactly when its adjusted p < 0.05
    p = np.array([max(min(1.0, 2 * t.p[0]) if t.interval else 1.0 for t in r.tests if t.counted) for r in family])
    order, m = np.argsort(p, kind="stable"), len(p)
    adjusted = np.empty(m)
    adjusted[order] = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    assert [r.adjusted for r in family] == ["agrees" if a < 0.05 else "undecided" for a in adjusted]
    for r in evaluated:
        robust = np.isnan(r.robustness) or r.robustness >= stats.ROBUST
        assert r.final == (r.adjusted if robust else "undecided"), r.claim.id
    one_test = [r for r in family if len(r.tests) == 1][:2]
    for r in one_test:  # each decided alone (p < 0.025), not together (Holm: the smaller doubled): stricter
        r.tests[0].p = (0.02, 0.98)
    claims.decide(evaluated)
    assert [r.adjusted for r in one_test] == ["undecided"] * 2
    fragile = next(r for r in evaluated if r.final == "agrees")
    fragile.robustness = 0.6  # 3 of 5 leave-one-out subsets keep the verdict
    assert claims.decide(evaluated) and (fragile.adjusted, fragile.final) == ("agrees", "undecided")


def _claim(cid, *ps, kind=claims.FINDING, reason=""):
    """A claim whose tests have the one-sided p-values ``ps`` = ((p_agree, p_disagree), ...)."""
    c = claims.Claim(cid, "3.4.2", "fig", "quote", (), "reading", kind=kind)
    iv = stats.Interval(0.0, -1.0, 1.0, False, 0.5, 4)
    tests = [claims.TestResult(f"{cid}{i}", stats.UNDECIDED, interval=iv, p=p, reason=reason) for i, p in enumerate(ps)]
    return claims.ClaimResult(c, stats.UNDECIDED, tests)


def test_holm_over_claims_by_hand():
    """Issue 45's rule on a small family, worked by hand (two-sided p = 2 x one-sided).  A: two tests agreeing at
    0.001 and 0.004 -> the claim's agree p is the larger, 0.004.  B: one test, 0.02.  C: three tests, one leaning
    against at 0.004 -> disagree p = 3 x 0.004 = 0.012.  D: 0.04.  Holm over (0.004, 0.02, 0.012, 0.04): sorted
    0.004 x 4 = 0.016, 0.012 x 3 = 0.036, 0.02 x 2 = 0.04, 0.04 x 1 = 0.04, all below 0.05: A, B and D agree, C
    disagrees, and C's leaning test disagrees at its claim's multiplier (0.036 / 0.012 = 3: 0.004 x 3 x 3 =
    0.036).  With a fifth claim E at 0.08: 0.004 x 5 = 0.02, 0.012 x 4 = 0.048, 0.02 x 3 = 0.06, then 0.08:
    only A and C stay decided."""
    a = _claim("A", (0.0005, 0.9995), (0.002, 0.998))
    b = _claim("B", (0.01, 0.99))
    c = _claim("C", (0.3, 0.7), (0.998, 0.002), (0.4, 0.6))
    d = _claim("D", (0.02, 0.98))
    sanity = _claim("S", (0.2, 0.8), kind=claims.SANITY)  # a family of its own: 0.4, undecided
    assert claims.claim_p(a) == pytest.approx((0.004, 1.0)) and claims.claim_p(c) == pytest.approx((1.0, 0.012))
    claims.decide([a, b, c, d, sanity])
    assert [r.adjusted for r in (a, b, c, d, sanity)] == ["agrees", "agrees", "disagrees", "agrees", "undecided"]
    assert [t.adjusted for t in c.tests] == ["undecided", "disagrees", "undecided"]
    e = _claim("E", (0.04, 0.96))
    claims.decide([a, b, c, d, e])
    assert [r.adjusted for r in (a, b, c, d, e)] == ["agrees", "undecided", "disagrees", "undecided", "undecided"]
    short = _claim("F", (0.999, 0.0001), reason="the run is shorter than the claim's horizon")
    claims.decide([short])
    assert short.adjusted == "undecided"  # a short run cannot refute


def test_an_unmet_precondition_or_a_repeated_test_does_not_decide(worlds):
    claim = next(c for c in claims.CLAIMS if c.id == "pend_ns_hergd_fails")
    assert claims.evaluate(claim, worlds["thesis"]).verdict == "agrees"
    never = dataclasses.replace(claim, requires=(dataclasses.replace(claim.requires[0], threshold=0.99),))
    result = claims.evaluate(never, worlds["thesis"])
    assert result.verdict == "undecided" and "> 0.99 is disagrees" in result.unmet
    twice = dataclasses.replace(claim, tests=(claim.tests[0], claim.tests[0]), requires=())
    first, second = claims.evaluate(twice, worlds["thesis"]).tests
    assert first.counted and second.repeat_of == first.label


def test_the_same_comparison_in_two_runs_is_no_repeat(worlds):
    """Issue 45: "DDQN above DQN and DDPG" on bit-flip with either reward labels its shaped and non-shaped tests
    alike; keyed on the label alone, the shaped half was dropped as a repeat of the non-shaped one."""
    claim = next(c for c in claims.CLAIMS if c.id == "ddqn_for_discrete_actions")
    result = claims.evaluate(claim, worlds["thesis"])
    assert len({t.label for t in result.tests}) == 2 and all(t.counted for t in result.tests)
    assert {t.runs for t in result.tests} == {("bitflip_nonshaped",) * 2, ("bitflip_shaped",) * 2}


def test_an_unmeasurable_similar_test_keeps_its_margin(worlds):
    """Issue 45: a "~" test whose run is missing kept relation and threshold but dropped its margin, so the
    report read |A| <= 0 for a +-2 500 test."""
    similar = next(c for c in claims.CLAIMS for t in c.tests if isinstance(t, claims.Compare) and t.margin == 2500.0)
    runs = {k: v for k, v in worlds["thesis"].items() if k not in similar.runs}
    [test] = [t for t in claims.evaluate(similar, runs).tests if t.relation == "~"]
    assert test.reason and test.margin == 2500.0


def test_smaller_batch_sizes_are_not_read_on_a_run_of_one_batch_size(worlds):
    """Issue 45: at the quick scale the shaped bit-flip stage has batch 128 alone, so bf_s_ddqn_consistent's
    "even with smaller batch sizes" resolved to 128 and repeated its overall test."""
    import types

    one = types.SimpleNamespace(task="train", agents=[{"batch_size": 128}], timing=[])
    small = claims.Arm("bitflip_shaped", "success_rate", {"algorithm": "ddqn", "batch_size": claims.SMALL_BATCH})
    with pytest.raises(claims.Unmeasurable, match="one batch size .128.: no smaller one"):
        claims.resolve(small, {"bitflip_shaped": one})
    large = dataclasses.replace(small, where={"algorithm": "ddqn", "batch_size": claims.LARGE_BATCH})
    assert claims.resolve(large, {"bitflip_shaped": one}).where["batch_size"] == 128
    two = types.SimpleNamespace(task="train", agents=[{"batch_size": 16}, {"batch_size": 128}], timing=[])
    assert claims.resolve(small, {"bitflip_shaped": two}).where["batch_size"] == 16
    claim = next(c for c in claims.CLAIMS if c.id == "bf_s_ddqn_consistent")
    result = claims.evaluate(claim, worlds["thesis"])  # two batch sizes: both tests measured
    assert all(not t.reason for t in result.tests) and result.verdict == "agrees"


def test_much_larger_on_bit_flip_is_more_than_the_lengths_not_much_allows():
    """Issue 45: "a much larger number of bit vector lengths", "drastically" were read as > 0; now as more than
    the 2 lengths within which the same chapter's "not much better" and "pretty much like" agree."""
    by_id = {c.id: c for c in claims.CLAIMS}
    for cid in ("bf_shaping_helps_value_learners", "bf_s_value_beats_ddpg", "shaping_helps_every_learner"):
        bit_flip = [t for t in by_id[cid].tests if t.a.metric == "max_n"]
        assert bit_flip and all(t.relation == ">" and t.threshold == 2.0 for t in bit_flip), cid
    for cid in ("bf_ddpg_shaping_gain_small", "bf_ns_ddqn_like_dqn"):
        [similar] = [t for t in by_id[cid].tests if t.relation == "~"]
        assert similar.margin == 2.0, cid


def test_solve_episode_and_best_round_by_hand(worlds):
    """The two measures of issue 45's added findings on the thesis world, from its construction rule: a DDQN
    attempt s solves its first test at episode 4 + s % 2 (DQN 3 + s % 2), every n = 3 solved by the attempts
    below SCALE x the largest k of any memory (DDQN 5, DQN 4); a real rover of seed < 10 charged in one of its
    2 test episodes of one mid-run round, the others never."""
    from sles_jax.thesis.measures import Arm, sample

    for algorithm, k, first in (("ddqn", 5, 4), ("dqn", 4, 3)):
        s = sample(worlds["thesis"], Arm(claims.BF_NS, "solve_episode", {"algorithm": algorithm, "n": (3,)}))
        seeds = range(thesis_world.SCALE * k)
        assert s.units == ("seed", tuple(seeds)) and s.value == pytest.approx(np.mean([first + x % 2 for x in seeds]))
    best = sample(worlds["thesis"], Arm(claims.ROVER, "test_reached_best", {"rover_agent": "real"}))
    assert best.k == thesis_world.ROVER_SEEDS and best.value == pytest.approx(0.5 * 10 / thesis_world.ROVER_SEEDS)
    last = sample(worlds["thesis"], Arm(claims.ROVER, "test_reached", {"rover_agent": "real"}))
    assert last.value == 0.0 and stats.paired(last, best)
    with pytest.raises(Exception, match="attempt"):  # nothing solved: no unit, no interval
        sample(worlds["thesis"], Arm(claims.BF_NS, "solve_episode", {"algorithm": "ddqn", "n": (thesis_world.N,)}))


def test_bimodal_seeds_are_flagged_and_the_t_interval_covers_where_both_modes_show():
    """Issue 45: per-seed values where a few seeds learned and the rest did not.  A mixture of N(0, 1) and
    N(10, 1) with a share p of seeds in the upper mode, 5 seeds: among the samples flagged bimodal (both modes
    show) the report's interval covers the mixture's mean 10 p >= 0.93 of the time; one that takes the seeds'
    split between the modes as fixed (the spread within the modes alone) falls far below.  Normal and uniform
    values are rarely flagged."""
    rng = np.random.default_rng(11)
    for p in (0.1, 0.3, 0.5):
        hits, fixed_split, flagged = 0, 0, 0
        for _ in range(700):
            v = np.where(rng.random(5) < p, 10.0, 0.0) + rng.standard_normal(5)
            s = stats.mean_sample(v, ("seed", tuple(range(5))))
            if not s.bimodal:
                continue
            flagged += 1
            iv = stats.interval(s, None, rng, n_boot=500)
            hits += iv.low <= 10 * p <= iv.high
            within = np.where(v > 5, v - 10, v).std(ddof=1) / np.sqrt(5)
            fixed_split += abs(iv.value - 10 * p) <= stats.t_half_width(within * np.sqrt(5), 5)
        assert flagged > 150 and hits / flagged >= 0.93, (p, flagged, hits / flagged)
        assert fixed_split / flagged < 0.8, (p, fixed_split / flagged)
    for draw in (rng.standard_normal, lambda n: rng.random(n)):
        assert np.mean([bool(stats.bimodal(draw(5))) for _ in range(2000)]) < 0.08
    assert stats.bimodal([0.0, 0.0, 0.0, 0.0, 0.9]).startswith("bimodal: 1 of 5 units at 0.9")
    assert stats.bimodal([0.5] * 5) == "" and stats.bimodal([0.0, 0.0, 9.0]) == ""  # 3 values: never
    # a paired difference keeps its arms' flags, and --decide gives such a claim BIMODAL_UNITS seeds
    a, b = (stats.mean_sample(x, ("seed", tuple(range(5)))) for x in ([0, 0, 0, 0, 9.0], [1, 2, 3, 4, 5.0]))
    assert stats.combine(a, b, np.subtract).bimodal == a.bimodal


def test_timing_intervals_cover_a_session_effect_and_rounds_as_units_do_not():
    """Issue 45: two programs timed in 3 sessions (processes) of 3 rounds; each session shifts each program's
    log time by its own N(0, 0.1) (compilation, layout, clocks), rounds within a session vary by N(0, 0.02).
    The ratio's interval over sessions (``measures.timing_sample``) covers the true log ratio >= 0.93 of the
    time; the same rows with the sessions ignored -- the 9 rounds as units, as before issue 45 -- do not."""
    from sles_jax.thesis.measures import timing_sample

    rng = np.random.default_rng(5)

    def rows(program, mu, sessions):
        return [{"graph": program, "session": s, "seconds_per_episode": float(np.exp(mu + shift + e))}
                for s, shift in zip(sessions, rng.normal(0, 0.1, 3)) for e in rng.normal(0, 0.02, 3)]

    covered, pooled = 0, 0
    for _ in range(400):
        a, b = rows("pprop", np.log(0.02), range(3)), rows("expr", np.log(0.01), range(3))
        iv = stats.interval(timing_sample(a), timing_sample(b), rng, n_boot=400)
        covered += iv.low <= np.log(2) <= iv.high
        one = [dict(r, session=0) for r in a], [dict(r, session=0) for r in b]
        iv = stats.interval(timing_sample(one[0]), timing_sample(one[1]), rng, n_boot=400)
        pooled += iv.low <= np.log(2) <= iv.high
    assert covered / 400 >= 0.93 and pooled / 400 < 0.8, (covered / 400, pooled / 400)
    assert timing_sample(a).count.startswith("3 timing sessions") and timing_sample(a).k == 3


def test_a_run_whose_tests_recorded_no_statistic_leaves_its_claim_unmeasured(worlds):
    """A rover run from before the env's test statistics (no eval_turn / eval_away in curves.npz): rover_real_spins
    is undecided, with the reason, rather than failing the report."""
    import types

    rover = worlds["thesis"]["rover"]
    old = types.SimpleNamespace(**{k: getattr(rover, k) for k in ("name", "task", "agents", "select")},
                                curves={k: v for k, v in rover.curves.items() if k not in ("eval_turn", "eval_away")})
    claim = next(c for c in claims.CLAIMS if c.id == "rover_real_spins")
    assert claims.evaluate(claim, worlds["thesis"]).verdict == "agrees"
    [test] = claims.evaluate(claim, {**worlds["thesis"], "rover": old}).tests
    assert test.verdict == "undecided" and "eval_turn" in test.reason
