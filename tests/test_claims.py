"""The thesis's claims as data (sles_jax/thesis/claims.py): every verdict on hand-built results whose answer
is known, a wrong predicate fails, and the statistics against hand-computed values."""
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from sles_jax.thesis import claims, stats
from sles_jax.thesis.measures import RunData
from sles_jax.thesis.protocol import sequential_outcome
from tests import thesis_world


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    root = tmp_path_factory.mktemp("worlds")
    return {w: {name: RunData(name, d) for name, d in thesis_world.build(root, w).items()} for w in ("thesis", "null")}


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


def test_bootstrap_interval_of_a_mean_matches_numpy_and_is_reproducible():
    v = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    s = stats.mean_sample(v, ("seed", tuple(range(5))))
    first, again = (stats.interval(s, None, stats.rng_for("x")) for _ in range(2))
    assert first == again and first.value == pytest.approx(6.2)
    rng = np.random.default_rng(0)
    means = v[rng.integers(0, 5, size=(20000, 5))].mean(axis=1)
    assert first.low == pytest.approx(np.percentile(means, 2.5), abs=0.15)
    assert first.high == pytest.approx(np.percentile(means, 97.5), abs=0.3)
    assert not np.array_equal(s.draw(stats.rng_for("x"), 50), s.draw(stats.rng_for("y"), 50))  # other claim, draws


def test_protocol_statistic_by_hand():
    # n=1: both attempts solve; n=2: one does; n=3: none -> the protocol stops after n=3 (its attempts count)
    success = np.array([[[True, True], [False, True], [False, False], [True, True]]])
    idx = np.broadcast_to(np.arange(2), (1, 4, 2))
    assert stats.protocol_statistic(success, idx, "success_rate")[0] == pytest.approx(3 / 6)
    assert stats.protocol_statistic(success, idx, "max_n")[0] == 2
    assert sequential_outcome({n + 1: list(s) for n, s in enumerate(success[0])}) == [1, 2, 3]
    # resampling attempt 0 of every n: n=1 solves, n=2 does not -> stop after n=2, 1 success in 2 attempts
    zeros = np.zeros((1, 4, 2), int)
    assert stats.protocol_statistic(success, zeros, "success_rate")[0] == pytest.approx(2 / 4)
    assert stats.protocol_statistic(success, zeros, "max_n")[0] == 1
    # a cell that solves everything reaches the cap: success 1, max n = N
    assert stats.protocol_statistic(np.ones((1, 4, 2), bool), idx, "max_n")[0] == 4


# ---------------------------------------------------------------------------------------------- claims

THESIS = Path("/work/shared/thesis/bechtold2019_self_learning_embedded_system.txt")


def normalise(text: str) -> str:
    text = text.replace("\\theta", "θ").replace("\\sigma", "σ").replace("$", "").replace("*", "")
    return re.sub(r"\s+([.,;:)])", r"\1", re.sub(r"\(\s+", "(", " ".join(text.split())))


def test_there_are_at_least_25_claims_each_with_its_words_section_and_test():
    assert len(claims.CLAIMS) >= 25 and len({c.id for c in claims.CLAIMS}) == len(claims.CLAIMS)
    for c in claims.CLAIMS:
        assert c.quote and c.section and c.figure and c.reading and c.runs and c.tests, c.id


@pytest.mark.skipif(not THESIS.is_file(), reason="the thesis text is not on this machine")
def test_every_quote_is_the_thesis_verbatim():
    text = normalise(THESIS.read_text())
    for c in claims.CLAIMS:
        if c.id.startswith("table_3_3"):
            continue  # "class: pick", a table cell
        for part in c.quote.split(" [...] "):
            assert normalise(part) in text, (c.id, part)


def test_every_claim_agrees_in_the_thesis_world(worlds):
    verdicts = {c.id: claims.evaluate(c, worlds["thesis"]) for c in claims.CLAIMS}
    wrong = {k: [(t.label, t.verdict, t.reason) for t in r.tests] for k, r in verdicts.items() if r.verdict != "agrees"}
    assert wrong == {}


def _mutated(claim):
    """The claim with every predicate reversed: directions flipped, 'similar' moved off its value, the table's
    pick replaced by another candidate."""
    tests = []
    for t in claim.tests:
        if isinstance(t, claims.Best):
            other = dict(t.expected, replay="expr" if t.expected.get("replay") == "pprop" else "pprop")
            tests.append(dataclasses.replace(t, expected=other))
        elif t.relation == "~":
            tests.append(dataclasses.replace(t, threshold=t.threshold + 10 * t.margin))
        else:
            tests.append(dataclasses.replace(t, relation="<" if t.relation == ">" else ">"))
    return dataclasses.replace(claim, tests=tuple(tests))


@pytest.mark.parametrize("claim", claims.CLAIMS, ids=lambda c: c.id)
def test_a_wrong_predicate_disagrees_in_the_thesis_world(claim, worlds):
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


def test_interval_coverage_at_five_seeds_t_holds_and_the_percentile_bootstrap_falls_short():
    """Issue 30's coverage check on synthetic data with a known mean (0): 4 000 samples of 5 units, normal and
    a skewed 0/1 mixture (success with probability 0.3, centred).  For normal units a t interval covers
    >= 93 % (0.957 here); the percentile bootstrap the report uses today covers 0.850 (its width is about
    sqrt((n-1)/n) z / t(n-1) = 0.63 of the t interval's) -- the check fails an interval that is too narrow,
    as it must.  For the 0/1 units neither reaches 93 % at 5 units (t 0.83, bootstrap 0.80): success rates
    over 5 seeds need another interval (a binomial one) or more seeds."""
    rng_draws = {"normal": None,
                 "skewed": lambda r, shape: (r.random(shape) < 0.3).astype(np.float64) - 0.3}
    for name, draw in rng_draws.items():
        t = stats.coverage(lambda v, r: stats.t_bounds(v), 5, 4000, seed=1, draw=draw)
        boot = stats.coverage(lambda v, r: stats.percentile_bounds(v, r, n_boot=1000), 5, 4000, seed=1, draw=draw)
        if name == "normal":
            assert 0.93 <= t <= 0.97, t
        assert boot < 0.90, (name, boot)
    narrow = stats.coverage(lambda v, r: (v.mean(-1) - 0.5 * v.std(-1, ddof=1), v.mean(-1) + 0.5 * v.std(-1, ddof=1)),
                            5, 4000, seed=2)
    assert narrow < 0.93
