"""The census of the compiled step (``benchmarks/hlo_census.py``, issue 44): its reading of HLO, checked on a
module counted by hand, and each learner family's per-step loop held to its counts on the CPU, so a change that
adds a branch, a parameter copy or a scatter to every step fails here, without a GPU."""
import pytest

from benchmarks.hlo_census import census, compiled_chunk, stage_graphs
from sles_jax.engine.config import ConfigError

HAND = """HloModule m, entry_computation_layout={()->f32[2,3]{1,0}}

%add (a: f32[], b: f32[]) -> f32[] {
  %a = f32[] parameter(0)
  %b = f32[] parameter(1)
  ROOT %s = f32[] add(f32[] %a, f32[] %b)
}

%fused_computation (p0: f32[4], p1: s32[1,1], p2: f32[1]) -> f32[4] {
  %p0 = f32[4]{0} parameter(0)
  %p1 = s32[1,1]{1,0} parameter(1)
  %p2 = f32[1]{0} parameter(2)
  %inner = f32[2,3]{1,0} copy(f32[2,3]{1,0} %p0)
  ROOT %sc = f32[4]{0} scatter(f32[4]{0} %p0, s32[1,1]{1,0} %p1, f32[1]{0} %p2), update_window_dims={}, to_apply=%add
}

%branch_learn (t: (f32[2,3])) -> f32[2,3] {
  %t = (f32[2,3]{1,0}) parameter(0)
  %g = f32[2,3]{1,0} get-tuple-element((f32[2,3]{1,0}) %t), index=0
  ROOT %c = f32[2,3]{1,0} copy(f32[2,3]{1,0} %g)
}

%branch_skip (t: (f32[2,3])) -> f32[2,3] {
  %t = (f32[2,3]{1,0}) parameter(0)
  ROOT %g = f32[2,3]{1,0} get-tuple-element((f32[2,3]{1,0}) %t), index=0
}

%step_cond (s: (s32[], f32[2,3])) -> pred[] {
  %s = (s32[], f32[2,3]{1,0}) parameter(0)
  %i = s32[] get-tuple-element((s32[], f32[2,3]{1,0}) %s), index=0
  %n = s32[] constant(8)
  ROOT %lt = pred[] compare(s32[] %i, s32[] %n), direction=LT
}

%step_body (s: (s32[], f32[2,3])) -> (s32[], f32[2,3]) {
  %s = (s32[], f32[2,3]{1,0}) parameter(0)
  %i = s32[] get-tuple-element((s32[], f32[2,3]{1,0}) %s), index=0
  %w = f32[2,3]{1,0} get-tuple-element((s32[], f32[2,3]{1,0}) %s), index=1
  %p = pred[] constant(true)
  %tw = (f32[2,3]{1,0}) tuple(f32[2,3]{1,0} %w)
  %learned = f32[2,3]{1,0} conditional(pred[] %p, (f32[2,3]{1,0}) %tw, (f32[2,3]{1,0}) %tw), branch_computations={%branch_learn, %branch_skip}
  %kept = f32[2,3]{1,0} copy(f32[2,3]{1,0} %learned)
  %small = f32[3]{0} copy(f32[3]{0} %x)
  %f = f32[4]{0} fusion(f32[4]{0} %y, s32[1,1]{1,0} %z, f32[1]{0} %u), kind=kLoop, calls=%fused_computation, metadata={op_name="jit(chunk)/vmap()/replay_add/scatter"}
  ROOT %out = (s32[], f32[2,3]{1,0}) tuple(s32[] %i, f32[2,3]{1,0} %kept)
}

%eval_body (s: (s32[], f32[2,3])) -> (s32[], f32[2,3]) {
  %s = (s32[], f32[2,3]{1,0}) parameter(0)
  %again = f32[2,3]{1,0} conditional(pred[] %p, (f32[2,3]{1,0}) %tw, (f32[2,3]{1,0}) %tw), branch_computations={%branch_learn, %branch_skip}
  ROOT %o = (s32[], f32[2,3]{1,0}) tuple(s32[] %i, f32[2,3]{1,0} %again)
}

%run_eval (t: (s32[], f32[2,3])) -> (s32[], f32[2,3]) {
  %t = (s32[], f32[2,3]{1,0}) parameter(0)
  ROOT %ev = (s32[], f32[2,3]{1,0}) while((s32[], f32[2,3]{1,0}) %t), condition=%step_cond, body=%eval_body, backend_config={"known_trip_count":{"n":"8"}}
}

ENTRY %main (w0: f32[2,3]) -> f32[2,3] {
  %w0 = f32[2,3]{1,0} parameter(0)
  %zero = s32[] constant(0)
  %init = (s32[], f32[2,3]{1,0}) tuple(s32[] %zero, f32[2,3]{1,0} %w0)
  %loop = (s32[], f32[2,3]{1,0}) while((s32[], f32[2,3]{1,0}) %init), condition=%step_cond, body=%step_body, backend_config={"known_induction_variable":{"tuple_index":"0"},"known_trip_count":{"n":"8"}}
  %tests = (s32[], f32[2,3]{1,0}) conditional(pred[] %q, (s32[], f32[2,3]{1,0}) %loop, (s32[], f32[2,3]{1,0}) %loop), branch_computations={%run_eval, %run_eval}
  ROOT %r = f32[2,3]{1,0} get-tuple-element((s32[], f32[2,3]{1,0}) %tests), index=1
}
"""


def test_the_census_counts_what_a_reader_counts_by_hand():
    """In the training loop's body (not the tests' loop of the same length, which runs in a branch): one
    conditional; two copies of the parameter-sized f32[2,3] (one in the learning branch, one after it; the f32[3]
    copy is not a parameter's, the one inside the fusion is no instruction of its own); the scatter inside the
    fusion; one fusion; no nested loop."""
    count = census(HAND, 8, [(2, 3), (3, 4)])
    assert {k: count[k] for k in ("conditional", "param copies", "scatter", "fusion", "while", "loops")} == \
        {"conditional": 1, "param copies": 2, "scatter": 1, "fusion": 1, "while": 0, "loops": 1}
    assert count["scope:replay_add"] == 1 and sum(v for k, v in count.items() if k.startswith("scope:")) == 1
    assert census(HAND, 8, [(3, 4)])["param copies"] == 0
    with pytest.raises(ValueError, match="no while loop with a known trip count of 9"):
        census(HAND, 9, [])


# The counts per step in the step loop's body on the CPU (one agent, 64 steps an episode; RESULTS.md "The
# compiled step, counted"): ceilings that a change may lower, never raise.  Issue 44's goals: on-policy learners
# no conditional and no parameter copy per step; off-policy after the warm-up none either (which steps learn,
# and TD3's shared delay, known at trace time: engine/off_policy.py); at 87f9829 they held 1 (TD3 2) and
# 8-45 parameter copies.
CEILINGS = {
    "dqn": {"conditional": 0, "param copies": 3, "scatter": 0},  # 1 until the Q of the action was a select
    "ddqn": {"conditional": 0, "param copies": 3, "scatter": 0},
    "ddpg": {"conditional": 0, "param copies": 3, "scatter": 0},
    "td3": {"conditional": 0, "param copies": 1.5, "scatter": 0},  # two steps an iteration (its shared delay)
    "sac": {"conditional": 0, "param copies": 1, "scatter": 0},
    "ppo": {"conditional": 0, "param copies": 0, "scatter": 0},  # a scan of acting steps (engine/on_policy.py)
    "a2c": {"conditional": 0, "param copies": 0, "scatter": 0},
}
DEFAULT_TIER = ("ddpg", "ppo")  # one family of each loop; the others: -m full


@pytest.mark.slow
@pytest.mark.parametrize("family", [f if f in DEFAULT_TIER else pytest.param(f, marks=pytest.mark.full)
                                    for f in CEILINGS])
def test_the_compiled_step_adds_no_branch_copy_or_scatter(family):
    text, shapes, trip, per = compiled_chunk(family, 1, 64)
    count = census(text, trip, shapes, per)
    over = {k: (count[k], most) for k, most in CEILINGS[family].items() if count[k] > most}
    assert not over, f"{family}'s per-step loop body has more than its ceiling (found, ceiling): {over}"


@pytest.mark.full
def test_a_thesis_stage_graphs_fusions_add_up_by_part_and_only_its_prioritised_memory_updates_a_tree():
    """``--stage``: each pendulum graph's fusions split over the parts of the step; its agents running PPROP
    update priorities (``replay_update``), which the EXPR-only throughput task's step does not."""
    graphs = stage_graphs("pendulum_shaped", agents=2)
    assert [name.split(", ")[0] for name, *_ in graphs] == ["pendulum_shaped: ddpg", "pendulum_shaped: dqn"]
    for name, text, shapes, trip, per in graphs:
        count = census(text, trip, shapes, per)
        assert count["fusion"] == sum(v for k, v in count.items() if k.startswith("scope:")) > 0
        assert count["scope:replay_update"] > 0 and count["scope:learner_update"] > 0 and count["conditional"] == 0
    text, shapes, trip, per = compiled_chunk("ddpg", 1, 64)
    assert census(text, trip, shapes, per)["scope:replay_update"] == 0
    with pytest.raises(ConfigError, match="invalid stage 'timing'"):
        stage_graphs("timing")
