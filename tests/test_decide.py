"""The second stage of a reproduction (``sles_jax/thesis/decide.py``): the units a claim needs by the normal
sample-size rule computed by hand, the limits that no seeds lift, the plan within its budget, bad input."""
import math
from statistics import NormalDist

import pytest

from sles_jax.thesis import claims, decide, stats
from sles_jax.thesis.claims import Claim, ClaimResult, Compare
from sles_jax.thesis.measures import Arm
from sles_jax.reproduce import main
from one_line import assert_one_line_error
from test_reproduce import tiny_stages


def measured(value, se, units=5, relation=">", threshold=0.0, margin=0.0, adjusted=stats.UNDECIDED, reason=""):
    iv = stats.Interval(value, value - 2 * se, value + 2 * se, False, se, units - 1)
    return claims.TestResult("t", stats.UNDECIDED, interval=iv, relation=relation, threshold=threshold, margin=margin,
                      units=units, adjusted=adjusted, reason=reason)


def result(*tests, unmet="", run="bitflip_shaped"):
    c = Claim("c", "3.4.2", "fig", "quote", (Compare(Arm(run, "success_rate")),))
    return ClaimResult(c, stats.UNDECIDED, list(tests), 1.0, unmet)


def test_units_needed_is_the_normal_sample_size_rule():
    z_a, z_b = 1.96, NormalDist().inv_cdf(0.8)
    # k' = k ((z_a + z_b) se / d)^2, d the distance from the boundary of the relation
    assert decide.units_needed(measured(0.3, 0.1), z_a) == pytest.approx(5 * ((1.96 + 0.8416) * 0.1 / 0.3) ** 2,
                                                                          rel=1e-4)
    assert decide.units_needed(measured(0.3, 0.1, threshold=0.1), z_a) == pytest.approx(
        5 * ((z_a + z_b) * 0.1 / 0.2) ** 2)
    # "~" within margin 0.05: the distance to the margin's edge, 0.05 - 0.02
    assert decide.units_needed(measured(0.02, 0.01, units=8, relation="~", margin=0.05), z_a) == pytest.approx(
        8 * ((z_a + z_b) * 0.01 / 0.03) ** 2)
    assert math.isinf(decide.units_needed(measured(0.0, 0.1), z_a))  # on the boundary
    assert math.isinf(decide.units_needed(measured(0.2, 0.0), z_a))  # no spread
    assert decide.z_for(1) == pytest.approx(1.959964, abs=1e-5)
    assert decide.z_for(10) == pytest.approx(NormalDist().inv_cdf(1 - 0.0025))


def test_limits_that_no_seeds_lift_and_the_units_a_claim_takes():
    z = 1.96
    assert decide.need(result(measured(0.3, 0.1), unmet="precondition"), z, 40).limit == decide.BUDGET
    blind = claims.TestResult("t", stats.UNDECIDED, reason="the run has one batch size")
    assert decide.need(result(blind), z, 40).limit == decide.BUDGET
    # a run short of the thesis's horizon that leans towards disagreeing can never refute
    n = decide.need(result(measured(-0.3, 0.2, reason="the run ends at episode 150")), z, 40)
    assert n.limit == decide.BUDGET and "episode 150" in n.why
    # ... even beside a test that could agree: the claim cannot agree while that one leans against
    both = decide.need(result(measured(0.3, 0.1), measured(-0.3, 0.2, reason="the run ends at episode 150")), z, 40)
    assert both.limit == decide.BUDGET
    assert decide.need(result(measured(0.0, 0.1)), z, 40).limit == decide.EFFECT
    # every undecided test must be decided: the largest need; never fewer than the first block's units
    a, b = measured(0.3, 0.1), measured(0.1, 0.1)
    assert decide.need(result(a, b), z, 400).units == math.ceil(decide.units_needed(b, z))
    assert decide.need(result(measured(3.0, 0.1)), z, 40).units == 5
    # a test leaning towards disagreeing decides the claim alone: the smallest such need
    lean = measured(-0.2, 0.1)
    assert decide.need(result(measured(0.05, 0.1), lean), z, 400).units == math.ceil(decide.units_needed(lean, z))
    assert decide.need(result(b), z, 20).limit == decide.CAP  # needs about 40
    short = decide.need(result(b), z, 20, scale="quick")  # at a shortened scale the budget is the limit
    assert short.limit == decide.BUDGET and short.why.startswith("budget: rerun at --scale thesis")


def test_the_plan_takes_claims_fewest_units_first_within_the_budget():
    stages = {s.name: s for s in tiny_stages()}
    small, large = decide.Need(result(), decide.TAKEN, 6), decide.Need(result(run="pendulum_shaped"), decide.TAKEN, 9)
    from sles_jax.thesis import reproduce

    cost = {name: reproduce.plan(decide.fresh(stages[name], u), with_memory=False).projected_s["cpu"]
            for name, u in (("bitflip_shaped", 6), ("pendulum_shaped", 9))}
    assert decide.plan([large, small], stages, sum(cost.values()) + 1, "cpu") == {"bitflip_shaped": 6,
                                                                                  "pendulum_shaped": 9}
    small.limit = large.limit = decide.TAKEN
    assert decide.plan([large, small], stages, cost["bitflip_shaped"] + 1, "cpu") == {"bitflip_shaped": 6}
    assert small.limit == decide.TAKEN and large.limit == decide.TIME
    fresh = decide.fresh(stages["bitflip_shaped"], 6)
    assert fresh.seeds == 6 and fresh.overrides["seed"] == decide.FRESH_SEED  # never the first block's seeds
    assert fresh.overrides["target_seed"] == decide.FRESH_SEED  # nor its target vectors (issue 45)
    assert "target_seed" not in decide.fresh(stages["pendulum_shaped"], 9).overrides


@pytest.mark.parametrize("argv, needle", [
    (["--budget-min", "0"], "invalid --budget-min 0: must be > 0"),
    (["--max-units", "2"], "invalid --max-units 2: must be >= 3"),
    ([], "is not a --scale quick reproduction"),
])
def test_decide_refuses_bad_input_in_one_line(tmp_path, capsys, argv, needle):
    assert main(["--scale", "quick", "--out", str(tmp_path), "--decide", *argv]) == 2
    assert_one_line_error(capsys.readouterr().err, needle)
    assert not (tmp_path / "decide").exists()


def test_a_reproduction_without_its_report_is_refused(tmp_path, capsys):
    (tmp_path / "reproduce.json").write_text('{"scale": "quick"}')
    assert main(["--scale", "quick", "--out", str(tmp_path), "--decide"]) == 2
    assert_one_line_error(capsys.readouterr().err, "holds no finished report")


def test_one_holm_family_across_both_blocks_by_hand():
    """Holm over the first block's claims and the fresh ones together (issue 45): two-sided agree p-values
    a = 0.02, b = 0.6 in the first block, b again on fresh seeds.  Alone, a's adjusted p is 2 x 0.02 = 0.04:
    agrees.  With fresh b = 0.3 the family has 3 members: a's is 3 x 0.02 = 0.06, demoted; with fresh b = 0.01:
    3 x 0.01 = 0.03 (b agrees), then max(0.03, 2 x 0.02) = 0.04 (a still agrees).  Fresh b = 0.04 would agree in
    a family of its own; in the joint one it does not (3 x 0.02 = 0.06 stops Holm at the first step)."""
    def claim(cid, p):
        t = claims.TestResult(cid, stats.UNDECIDED, interval=stats.Interval(0.0, -1.0, 1.0, False, 0.5, 4),
                              p=(p / 2, 1 - p / 2))
        return claims.ClaimResult(claims.Claim(cid, "3.4.2", "fig", "quote", (), "reading"), stats.UNDECIDED, [t])

    first = claims.decide([claim("a", 0.02), claim("b", 0.6)])
    assert [r.final for r in first] == ["agrees", "undecided"]
    for fresh_p, demoted, fresh_final in ((0.3, ["a"], "undecided"), (0.01, [], "agrees"), (0.04, ["a"], "undecided")):
        block = claims.decide([claim("a", 0.02), claim("b", 0.6)])
        fresh = [claim("b", fresh_p)]
        assert decide.joint_family(block, fresh) == demoted and fresh[0].final == fresh_final, fresh_p
        assert claims.decide([claim("b", fresh_p)])[0].final == ("agrees" if fresh_p < 0.05 else "undecided")


def test_a_bimodal_arm_asks_for_at_least_bimodal_units_seeds():
    z = decide.z_for(1)
    plain = measured(3.0, 0.1)  # decided at the first block's 5 units by the sample-size rule
    flagged = measured(3.0, 0.1)
    flagged.bimodal = "bimodal: 1 of 5 units at 9, 4 at 0"
    assert decide.need(result(plain), z, 40).units == 5
    n = decide.need(result(flagged), z, 40)
    assert (n.limit, n.units) == (decide.TAKEN, stats.BIMODAL_UNITS) and n.why.startswith("bimodal: 1 of 5")
    assert decide.need(result(flagged), z, stats.BIMODAL_UNITS - 1).limit == decide.CAP
