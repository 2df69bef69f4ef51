"""The thesis's findings as data: each claim is the thesis's words, their section and figure, and the
tests over our runs that decide it (thesis 3.4.1-3.4.3, 3.5, table 3.3, 4.4).

A test is a :class:`Compare` -- an arm against another arm (``a - b``, paired
over shared seeds) or against a threshold -- or a :class:`Best` -- the
thesis's pick of a class beats every other candidate of the class (table
3.3).  ``evaluate`` computes every interval (``stats.interval``) and verdict
(``stats.verdict``); nothing here is typed as a result.  Where the thesis's
words need a number to become a predicate ("near the boundaries", "a lot
more", "very similar"), the claim's ``reading`` says which.

Arms select agents by config field (``measures.Arm``): ``hindsight="none"``
is plain EXPR/PPROP, ``hindsight="her"`` with ``replay="expr"`` is HER,
``hindsight="hergd"`` with ``replay="pprop"`` is HERGD(PPROP).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from sles_jax.thesis import stats
from sles_jax.thesis.measures import Arm, RunData, Unmeasurable, matches, sample, value_range
from sles_jax.thesis.protocol import method_name

BF_NS, BF_S, PEND_S, PEND_NS = "bitflip_nonshaped", "bitflip_shaped", "pendulum_shaped", "pendulum_nonshaped"
OU, TIMING, ROVER = "ou_params", "timing", "rover"
VALUE = ("dqn", "ddqn")
PLAIN = {"hindsight": "none"}
HER = {"hindsight": "her", "replay": "expr"}
HERGD = {"hindsight": "hergd", "replay": "expr"}
HERGD_PPROP = {"hindsight": "hergd", "replay": "pprop"}
EXPR = {"hindsight": "none", "replay": "expr"}
PPROP = {"hindsight": "none", "replay": "pprop"}
FIG_3_9 = {"hindsight": ("none", "hergd")}  # the memories of fig. 3.9 (HER run too, "omitted" as HERGD's like)
SMALL_BATCH, LARGE_BATCH = "small", "large"  # resolved to the run's smallest / largest batch size
LOW_N, HIGH_N = "low", "high"  # resolved to the lower / upper half of the run's n values
FINDING, SANITY, OURS = "finding", "sanity check", "our hypothesis"
KINDS = (FINDING, OURS, SANITY)


@dataclass(frozen=True)
class Compare:
    a: Arm
    b: Arm | None = None  # None: a against the threshold
    relation: str = ">"  # the thesis's direction: ">", "<", or "~" (similar within margin)
    threshold: float = 0.0
    margin: float = 0.0
    ratio: bool = False  # arms are logs: show exp of the difference (a time ratio)


@dataclass(frozen=True)
class Best:
    """Table 3.3: the thesis's ``expected`` candidate beats every other candidate of the class ``where`` --
    or, with ``noninferior`` (a share of the measure's range, ``measures.value_range``), is worse than none
    by more than that margin ("performs quite same ... but requires less training time") -- the margin applies to
    the candidates of the pick's own algorithm (other memories); another algorithm's it must beat."""

    run: str
    metric: str
    where: dict
    expected: dict
    by: tuple = ("algorithm", "replay", "hindsight")  # what makes a candidate
    within: str | None = None  # a field whose best value (by point estimate) each candidate uses
    noninferior: float = 0.0
    exclude: tuple = ()  # selectors of agents that are no candidate (e.g. HER, not a rival in the thesis's eyes)


@dataclass(frozen=True)
class Claim:
    id: str
    section: str
    figure: str
    quote: str  # the thesis's words
    tests: tuple
    reading: str = ""  # how the words became the tests
    checks: tuple = ()  # (what, command): checked against a bug of ours, shown where we disagree
    kind: str = FINDING  # FINDING: the thesis's; SANITY: holds by construction (checks our code); OURS: our reading
    requires: tuple = ()  # Compare tests that must agree for the claim to be decided (the comparison arm learned)

    @property
    def runs(self) -> tuple:
        out = []
        for t in (*self.tests, *self.requires):
            arms = [t.a, t.b] if isinstance(t, Compare) else [Arm(t.run, t.metric)]
            for arm in arms:
                while arm is not None:
                    out.append(arm.run)
                    arm = arm.minus
        return tuple(dict.fromkeys(out))


def _ou(metric, process, theta, sigma):
    return Arm(OU, metric, {"process": process, "theta": theta, "sigma": sigma})


def _bf(run, metric="success_rate", **where):
    return Arm(run, metric, where)


def _time(**where):
    return Arm(TIMING, "log_seconds", where)


def _bf_time(**where):  # fig. 3.5: bit-flip with the non-shaped reward
    return _time(env="bitflip", reward="nonshaped", **where)


def _pend(run, metric="test_return", **where):
    return Arm(run, metric, where)


def _left_out(exclude: tuple, run: str) -> str:
    """What a table 3.3 cell leaves out of its candidates, and why."""
    if not exclude:
        return ""
    if run in (BF_NS, BF_S):
        return "; HER is no candidate (the thesis recommends HERGD for not needing the goal in advance)"
    if run == PEND_S:
        return "; the candidates of fig. 3.8 (EXPR, PPROP): HER and HERGD were discarded there"
    return "; the candidates of fig. 3.9 (EXPR, PPROP, HERGD): HER was omitted there"


A_LOT = math.log(1.5)  # "a lot more" / "drastically" read as at least 1.5x
MUCH_N = 2.0  # bit-flip lengths: "much larger" / "drastically" more than 2 more n solved; "like" / "not much" within 2
UNIFORM_SHARE = 0.1  # the share of [-1, 1] within 0.1 of zero (or of the bounds): an even spread's
QUITE_SAME = 0.05  # "quite same" / "very similar": within 5 % of the measure's range (bit-flip success: 0.05)
TIMED_ALONE = (("each program timed alone, one agent per graph, 5 rounds interleaved so load changes hit all "
                "programs alike; the replay memories' own cost per learning step, separately",
                "python benchmarks/replay_cost.py --agents 64"),)

CLAIMS = (
    # -- 3.4.1, OU and OUA (figs 3.2, 3.3, table 3.2) --
    Claim("ou_abrupt", "3.4.1", "fig 3.2(a, b), table 3.2",
          "setting θ smaller than σ will cause the process to output a lot of values near to the range boundries",
          (Compare(_ou("near_bounds", "ou", 0.15, 0.3), _ou("near_bounds", "ou", 0.3, 0.3)),
           Compare(_ou("near_bounds", "ou", 0.15, 0.3), _ou("near_bounds", "ou", 0.3, 0.2))),
          "share of |x| >= 0.9 of OU(0.15, 0.3) above both other OU settings; a sanity check: an OU process's "
          "stationary spread is sigma / sqrt(2 theta), largest for this setting", kind=SANITY),
    Claim("ou_fine", "3.4.1", "fig 3.2(c, d), table 3.2",
          "Here θ is set to be greater than σ. This results in many output values being close to zero.",
          (Compare(_ou("near_zero", "ou", 0.3, 0.2), _ou("near_zero", "ou", 0.3, 0.3)),
           Compare(_ou("near_zero", "ou", 0.3, 0.2), _ou("near_zero", "ou", 0.15, 0.3))),
          "share of |x| <= 0.1 of OU(0.3, 0.2) above both other OU settings; a sanity check: this setting has the "
          "smallest stationary spread", kind=SANITY),
    Claim("ou_entire", "3.4.1", "fig 3.2(e, f), table 3.2",
          "the output values are concentrated close to zero and at the boundaries of the range. This setting may "
          "be useful for environments where the entire output range must be approached.",
          (Compare(_ou("near_bounds", "ou", 0.3, 0.3), _ou("near_bounds", "ou", 0.3, 0.2)),
           Compare(_ou("near_zero", "ou", 0.3, 0.3), _ou("near_zero", "ou", 0.15, 0.3))),
          "OU(0.3, 0.3) has more values near the bounds than the fine setting and more near zero than the abrupt "
          "one; a sanity check: its stationary spread lies between theirs, so the ordering is guaranteed",
          kind=SANITY),
    Claim("ou_equal_concentrated", "3.4.1", "fig 3.2(e, f), table 3.2",
          "the output values are concentrated close to zero and at the boundaries of the range",
          (Compare(_ou("near_zero", "ou", 0.3, 0.3), threshold=UNIFORM_SHARE),
           Compare(_ou("near_bounds", "ou", 0.3, 0.3), threshold=UNIFORM_SHARE)),
          "in absolute terms (the orderings are claim ou_entire's): OU(0.3, 0.3)'s share of |x| <= 0.1 and its "
          "share of |x| >= 0.9 each above 0.1, the share a value spread evenly over [-1, 1] puts there -- "
          "'concentrated' as more than an even spread"),
    Claim("oua_decreases", "3.4.1", "fig 3.3(c-f)",
          "Especially in the second (θ = 1.0 and σ = 0.5) and third evaluation (θ = 0.5 and σ = 1.0) a linear "
          "decreasing of the output values can be observed.",
          (Compare(_ou("abs_change", "oua", 1.0, 0.5), relation="<"),
           Compare(_ou("abs_change", "oua", 0.5, 1.0), relation="<")),
          "mean |x| of the last quarter of the run below that of the first quarter (OUA as trained, eq. 3.2); a "
          "sanity check: eq. 3.2 multiplies the noise by a falling f(t)", kind=SANITY),
    Claim("oua_late_rise", "3.4.1", "fig 3.3(f)",
          "Unfortunately, since an OU process uses the previous outputted value, the output value increases over "
          "some time again. [...] can be recognized best in the third evaluation (θ = 0.5 and σ = 1.0).",
          (Compare(_ou("late_rise", "oua", 0.5, 1.0), threshold=0.1),),
          "OUA as trained (eq. 3.2 as printed): the mean |x| curve (20 windows, mean of the runs) rises above its "
          "running minimum by more than 10 % of its starting level",
          checks=(("eq. 3.2 as printed scales a stationary OU process by a falling f(t), so its mean |x| can only "
                   "fall; the same study with f run past its horizon (oua_overrun_late_rise) does show a rise",
                   "python -m sles_jax.sweep --grid ou_params"),)),
    Claim("oua_feedback_late_rise", "3.4.1", "fig 3.3(f)",
          "since an OU process uses the previous outputted value, the output value increases over some time again",
          (Compare(_ou("late_rise", "oua_feedback", 0.5, 1.0), threshold=0.1),),
          "the reading this project suspected: the annealed, clipped value fed back as the process's state; "
          "same predicate as oua_late_rise; this project's hypothesis, not the thesis's", kind=OURS,
          checks=(("fed back, the process's state is the annealed value, whose scale falls with f(t) like the "
                   "output's: nothing rises; the recursion is checked against NumPy on the same draws",
                   "python -m pytest tests/test_ou_study.py -q"),)),
    Claim("oua_overrun_late_rise", "3.4.1", "fig 3.3(f)",
          "the output value increases over some time again",
          (Compare(_ou("late_rise", "oua_overrun", 0.5, 1.0), threshold=0.1),),
          "a reading that would explain the rise: f(t) = 1 - t/T left running past its horizon T (half the run), "
          "so f turns negative; same predicate as oua_late_rise; this project's hypothesis, not the thesis's",
          kind=OURS),
    Claim("oua_not_usable", "3.4.1", "fig 3.3(f)",
          "Therefore, the OUA process can not be used.",
          (Compare(_ou("end_level", "oua", 0.5, 1.0), threshold=0.1),),
          "OUA was meant to anneal the noise away 'to enable soft switching from exploring to exploiting'; it "
          "can not be used where it fails that: the mean |x| of its last window (OUA as trained, eq. 3.2, the "
          "third setting) above 10 % of its first window's"),
    # -- 3.4.2, bit-flip, non-shaped (fig 3.4) --
    Claim("bf_ns_her_beats_plain", "3.4.2", "fig 3.4",
          "Only HER has the advantage that the Q-network knows the goal state of the environment right from the "
          "beginning.",
          (Compare(_bf(BF_NS, **HER), _bf(BF_NS, **PLAIN)),),
          "success rate of HER above that of EXPR and PPROP, over all learners and batch sizes"),
    Claim("bf_ns_hergd_beats_plain", "3.5", "fig 3.4, table 3.3",
          "for discrete state space environments, where a non shaped reward function is used, it is recommended to "
          "use HERGD in combination with PPROP. This will help to successfully solve sparse reward environments.",
          (Compare(_bf(BF_NS, **HERGD_PPROP), _bf(BF_NS, **PLAIN)),),
          "success rate of HERGD(PPROP) -- 'HERGD in combination with PPROP', not HERGD over EXPR -- above that "
          "of EXPR and PPROP, over all learners and batch sizes"),
    Claim("bf_ns_her_beats_hergd", "3.4.2", "fig 3.4",
          "HERGD first has the same discovery issue as PPROP and EXPR until the goal is experienced once.",
          (Compare(_bf(BF_NS, **HER), _bf(BF_NS, **HERGD)),),
          "HER's success rate above HERGD's (same memory, EXPR): HERGD pays for discovering the goal"),
    *(Claim(f"bf_ns_batch_helps_{name}", "3.4.2", "fig 3.4",
            "using larger batch sizes in combination with HER, HERGD or PPROP really helps when dealing with sparse "
            "rewards",
            (Compare(_bf(BF_NS, **memory, batch_size=LARGE_BATCH), _bf(BF_NS, **memory, batch_size=SMALL_BATCH)),),
            f"{label}'s success rate at the largest batch size above that at the smallest, over all learners")
      for name, label, memory in (("her", "HER", HER), ("hergd", "HERGD", HERGD), ("pprop", "PPROP", PPROP))),
    Claim("bf_ns_ddqn_consistent", "3.4.2", "fig 3.4",
          "Comparing DQN with DDQN, it can be observed that DDQN solves more consistently a bit vector length n, "
          "even with smaller batch sizes.",
          (Compare(_bf(BF_NS, algorithm="ddqn"), _bf(BF_NS, algorithm="dqn")),
           Compare(_bf(BF_NS, algorithm="ddqn", batch_size=SMALL_BATCH),
                   _bf(BF_NS, algorithm="dqn", batch_size=SMALL_BATCH))),
          "DDQN's success rate above DQN's over all memories and batch sizes, and at the smallest batch size"),
    Claim("bf_ns_harder_with_n", "3.4.2", "fig 3.4",
          "All methods suffered from the fact, that with raising bit vector lengths n the target bit vector BVT_n "
          "is more difficult to discover.",
          tuple(Compare(_bf(BF_NS, "solved_share", n=LOW_N, algorithm=a, **m),
                        _bf(BF_NS, "solved_share", n=HIGH_N, algorithm=a, **m))
                for a in ("dqn", "ddqn", "ddpg") for m in (EXPR, PPROP, HER, HERGD, HERGD_PPROP)),
          "'all methods', each on its own: for each of the 15 (learner, memory) methods, the share of attempts "
          "solved at the lower half of the n values above that at the upper half (every n counted, without the "
          "protocol's stopping rule; all batch sizes), paired by attempt"),
    Claim("bf_ns_ddqn_like_dqn", "3.4.2", "fig 3.4",
          "One reason that DDQN behaved in this evaluation pretty much like DQN is the low number of episodes",
          (Compare(_bf(BF_NS, "max_n", algorithm="ddqn"), _bf(BF_NS, "max_n", algorithm="dqn"), relation="~",
                   margin=MUCH_N),),
          "DDQN's largest n solved within 2 of DQN's over all memories and batch sizes; the same paragraph finds "
          "DDQN solving 'more consistently' (claim bf_ns_ddqn_consistent, on the success rate, the share of "
          "attempts): both hold where DDQN reaches the same lengths as DQN with more of its attempts"),
    Claim("ddqn_needs_more_steps", "3.4.2", "figs 3.4, 3.6",
          "Since the target network used by DDQN is updated only slowly to avoid divergence, this method requires "
          "more training steps than DQN.",
          tuple(Compare(_bf(run, "solve_episode", algorithm="ddqn", n=LOW_N),
                        _bf(run, "solve_episode", algorithm="dqn", n=LOW_N)) for run in (BF_NS, BF_S)),
          "with either reward: DDQN's first solving test episode later than DQN's, per attempt over the lower "
          "half of the n values (where both mostly solve), over the agents that solved, all memories and batch "
          "sizes; paired by attempt where both arms have the same attempts that solved"),
    Claim("bf_ns_ddpg_unexpectedly_good", "3.4.2", "fig 3.4",
          "Although the DDPG results may not seem promising at first glance, they are unexpectedly good.",
          (Compare(_bf(BF_NS, "max_n", algorithm="ddpg"), threshold=2.0),),
          "DDPG's largest n solved above 2, over all memories and batch sizes: past the lengths that random "
          "flipping solves within a few episodes"),
    Claim("bf_ns_ddpg_harder", "3.4.2", "fig 3.4",
          "For DDGP, the environment was even more difficult to solve because a continuous action space has to "
          "be searched, while DQN and DDQN only have to search a discrete action space with length n.",
          (Compare(_bf(BF_NS, "max_n", algorithm="ddpg"), _bf(BF_NS, "max_n", algorithm=VALUE), relation="<"),),
          "DDPG's largest n solved below DQN's and DDQN's, over all memories and batch sizes"),
    # -- 3.4.2, training time (fig 3.5): seconds per training episode, each program in a graph of its own --
    Claim("time_batch", "3.4.2", "fig 3.5",
          "Considering the average training time, observable in figure 3.5, it can be said, that higher batch sizes "
          "require more training time.",
          (Compare(_bf_time(batch_size=LARGE_BATCH), _bf_time(batch_size=SMALL_BATCH),
                   ratio=True),),
          "seconds per training episode at the largest batch size over those at the smallest (geometric mean over "
          "methods) above 1; a sanity check: a larger minibatch is more arithmetic per learning step",
          checks=TIMED_ALONE, kind=SANITY),
    Claim("time_pprop", "3.4.2", "fig 3.5",
          "In addition, methods using PPROP or DDPG require a lot more training time. [...] PPROP internally uses a "
          "sum-tree to store transitions, which lengthens training times.",
          (Compare(_bf_time(memory="pprop"), _bf_time(memory="expr"), threshold=A_LOT,
                   ratio=True),),
          "PPROP's seconds per episode over EXPR's (same learners and batch sizes) at least 1.5x ('a lot more')",
          checks=TIMED_ALONE),
    Claim("time_ddpg", "3.4.2", "fig 3.5",
          "methods using PPROP or DDPG require a lot more training time. One reason is that the DDPG Q-network "
          "architecture is more complex than the others since it consists in total of four neural nets.",
          (Compare(_bf_time(family="ddpg"), _bf_time(family="dqn"), threshold=A_LOT,
                   ratio=True),),
          "DDPG's seconds per episode over DQN/DDQN's (same memories and batch sizes) at least 1.5x",
          checks=TIMED_ALONE),
    Claim("time_pprop_pendulum", "3.4.3", "fig 3.8 (training time)",
          "considering the average training time diagrams, it can be said, that PPROP increases the training times "
          "drastically",
          (Compare(_time(env="pendulum", memory="pprop"), _time(env="pendulum", memory="expr"), threshold=A_LOT,
                   ratio=True),),
          "PPROP's seconds per pendulum episode over EXPR's at least 1.5x ('drastically')",
          checks=TIMED_ALONE),
    Claim("time_expr_least_pendulum", "3.5", "fig 3.8 (training time)",
          "For continuous state space environments it is recommended to use EXPR as replay memory, because it "
          "performs quite same as PPROP and HERGD, but requires less training time.",
          (Compare(_time(env="pendulum", memory="pprop"), _time(env="pendulum", memory="expr"), ratio=True),
           Compare(_time(env="pendulum", memory="her"), _time(env="pendulum", memory="expr"), ratio=True)),
          "seconds per pendulum episode of PPROP and of HERGD over EXPR's each above 1 (HERGD runs HER's program: "
          "timing.PROGRAM_OF; 'quite same' is the table 3.3 cells')",
          checks=TIMED_ALONE),
    Claim("time_shaped_like_nonshaped", "3.4.2", "fig 3.6 (training time)",
          "The average training times do not differ much from the non shaped ones",
          (Compare(_time(env="bitflip", reward="shaped"), _bf_time(memory="expr"),
                   relation="~", margin=A_LOT, ratio=True),),
          "seconds per episode with the shaped reward within 1.5x either way ('not much', the opposite of 'a "
          "lot more') of those with the non-shaped one: DQN/DDQN and DDPG with EXPR at every batch size",
          checks=TIMED_ALONE),
    # -- 3.4.2, bit-flip, shaped (fig 3.6) --
    Claim("bf_shaping_helps_value_learners", "3.4.2", "figs 3.4, 3.6",
          "First, it can be noticed that DQN and DDQN were [...] able to solve a much larger number of bit "
          "vector lengths n. Reward shaping drastically improved the task solving performance.",
          (Compare(_bf(BF_S, "max_n", algorithm=VALUE, batch_size=LARGE_BATCH),
                   _bf(BF_NS, "max_n", algorithm=VALUE, batch_size=LARGE_BATCH), threshold=MUCH_N),),
          "DQN's and DDQN's largest n solved with the shaped reward more than 2 above that with the non-shaped one "
          "('a much larger number', 'drastically'), at the largest batch size (paired by attempt)"),
    Claim("bf_ddpg_shaping_gain_small", "3.4.2", "figs 3.4, 3.6",
          "Only DDPG performed not much better with non shaped rewards.",
          (Compare(Arm(BF_S, "max_n", {"algorithm": "ddpg", "batch_size": LARGE_BATCH},
                       minus=Arm(BF_NS, "max_n", {"algorithm": "ddpg", "batch_size": LARGE_BATCH})),
                   Arm(BF_S, "max_n", {"algorithm": VALUE, "batch_size": LARGE_BATCH},
                       minus=Arm(BF_NS, "max_n", {"algorithm": VALUE, "batch_size": LARGE_BATCH})),
                   relation="<"),
           Compare(Arm(BF_S, "max_n", {"algorithm": "ddpg", "batch_size": LARGE_BATCH},
                       minus=Arm(BF_NS, "max_n", {"algorithm": "ddpg", "batch_size": LARGE_BATCH})),
                   relation="~", margin=MUCH_N)),
          "DDPG's gain in largest n solved from shaping below DQN's and DDQN's gain, and within 2 of no gain "
          "('not much better': neither a gain nor a loss of 2 or more n), at the largest batch size"),
    Claim("bf_s_value_beats_ddpg", "3.4.2", "fig 3.6",
          "DQN and DDQN were [...] able to solve a much larger number of bit vector lengths n. [...] Only DDPG "
          "performed not much better",
          (Compare(_bf(BF_S, "max_n", algorithm=VALUE), _bf(BF_S, "max_n", algorithm="ddpg"), threshold=MUCH_N),),
          "with the shaped reward, DQN's and DDQN's largest n solved more than 2 above DDPG's ('much larger')"),
    Claim("bf_s_ddqn_consistent", "3.4.2", "fig 3.6",
          "Comparing DQN with DDQN, it can be seen that DDQN solves more consistently a bit vector length, even "
          "with smaller batch sizes, as it was the case with the non shaped reward function.",
          (Compare(_bf(BF_S, algorithm="ddqn"), _bf(BF_S, algorithm="dqn")),
           Compare(_bf(BF_S, algorithm="ddqn", batch_size=SMALL_BATCH),
                   _bf(BF_S, algorithm="dqn", batch_size=SMALL_BATCH))),
          "DDQN's success rate above DQN's, overall and at the smallest batch size"),
    Claim("bf_s_her_worse", "3.4.2", "fig 3.6",
          "HER and HERGD performed very similar, but worse than the EXPR or PPROP.",
          (Compare(_bf(BF_S, **HER), _bf(BF_S, **PLAIN), relation="<"),
           Compare(_bf(BF_S, **HERGD), _bf(BF_S, **PLAIN), relation="<")),
          "with the shaped reward, HER's and HERGD's success rates below EXPR's and PPROP's, over all learners"),
    Claim("bf_s_her_hergd_similar", "3.4.2", "fig 3.6",
          "HER and HERGD performed very similar",
          (Compare(_bf(BF_S, **HER), _bf(BF_S, **HERGD), relation="~", margin=QUITE_SAME),),
          "HER's and HERGD's success rates within 0.05 of each other"),
    Claim("bf_s_pprop_slightly_better", "3.4.2", "fig 3.6",
          "PPROP performed a little bit better than EXPR.",
          (Compare(_bf(BF_S, **PPROP), _bf(BF_S, **EXPR)),),
          "with the shaped reward, PPROP's success rate above EXPR's, over all learners and batch sizes"),
    Claim("ddqn_for_discrete_actions", "3.5", "figs 3.4, 3.6",
          "For discrete action spaces, it is strongly recommended to use DDQN, as it works better in such "
          "environments than DQN and DDPG.",
          (Compare(_bf(BF_NS, algorithm="ddqn"), _bf(BF_NS, algorithm="dqn")),
           Compare(_bf(BF_NS, algorithm="ddqn"), _bf(BF_NS, algorithm="ddpg")),
           Compare(_bf(BF_S, algorithm="ddqn"), _bf(BF_S, algorithm="dqn")),
           Compare(_bf(BF_S, algorithm="ddqn"), _bf(BF_S, algorithm="ddpg"))),
          "on bit-flip (discrete actions), DDQN's success rate above DQN's and DDPG's with either reward"),
    # -- 3.4.3, pendulum, shaped (fig 3.8): mean greedy test return of the last tests --
    Claim("pend_s_ddpg_best", "3.4.3", "fig 3.8",
          "DDPG performed very well, while DQN and DDQN did very poorly in comparison.",
          (Compare(_pend(PEND_S, algorithm="ddpg", **PLAIN), _pend(PEND_S, algorithm="ddqn", **PLAIN)),
           Compare(_pend(PEND_S, algorithm="ddpg", **PLAIN), _pend(PEND_S, algorithm="dqn", **PLAIN))),
          "DDPG's test return above DDQN's and above DQN's (all explorations, fig. 3.8's memories EXPR and PPROP, "
          "batch sizes)"),
    Claim("pend_s_ddpg_very_well", "3.4.3", "fig 3.8",
          "DDPG performed very well",
          (Compare(_pend(PEND_S, "test_upright", algorithm="ddpg", **PLAIN), threshold=0.5),),
          "in absolute terms: DDPG holds the pendulum upright -- within 1 degree, the band eq. 3.7 rewards -- in "
          "more than half of its shaped test steps ('very well': up for most of the test, swing-up included; all "
          "explorations, EXPR and PPROP, batch sizes). A policy that holds steady 1.5 degrees off the top scores 0. "
          "Read before on the share of test episodes that pass within 1 degree at some step, which a pendulum "
          "swinging through the top also scores (the quick report of 2026-12-24: DDPG 0.53, DQN/DDQN 0.83)"),
    Claim("pend_s_value_learners_poor", "3.4.3", "fig 3.8",
          "DQN and DDQN did very poorly in comparison",
          (Compare(_pend(PEND_S, "test_upright", algorithm="ddpg", **PLAIN),
                   _pend(PEND_S, "test_upright", algorithm=VALUE, **PLAIN), threshold=0.25),),
          "'very poorly in comparison' with DDPG: DDPG's share of shaped test steps upright (within 1 degree) more "
          "than 0.25 (a quarter of the share's range) above DQN's and DDQN's, EXPR and PPROP, paired by seed (the "
          "test return's order is claim pend_s_ddpg_best's)"),
    Claim("pend_s_expr_beats_pprop", "3.4.3", "fig 3.8",
          "Surprisingly, EXPR delivered a little bit better results than PPROP.",
          (Compare(_pend(PEND_S, **EXPR), _pend(PEND_S, **PPROP)),),
          "EXPR's test return above PPROP's, over all learners, explorations and batch sizes"),
    Claim("pend_s_pprop_small_batches", "3.4.3", "fig 3.8",
          "PPROP prioritizes the transitions that are new or surprising. For continuous state spaces, this almost "
          "applies to every transition. Especially this affects the learning performance for small batch sizes.",
          (Compare(Arm(PEND_S, "test_return", {**EXPR, "batch_size": SMALL_BATCH},
                       minus=Arm(PEND_S, "test_return", {**PPROP, "batch_size": SMALL_BATCH})),
                   Arm(PEND_S, "test_return", {**EXPR, "batch_size": LARGE_BATCH},
                       minus=Arm(PEND_S, "test_return", {**PPROP, "batch_size": LARGE_BATCH}))),),
          "EXPR's lead over PPROP in test return larger at the smallest batch size than at the largest"),
    Claim("pend_s_egc_beats_ou", "3.4.3", "fig 3.8",
          "For the exploration methods it can be said that EGC performed better than OU.",
          (Compare(_pend(PEND_S, algorithm="ddpg", exploration="egc", **PLAIN),
                   _pend(PEND_S, algorithm="ddpg", exploration="ou", **PLAIN)),),
          "DDPG with EGC: test return above DDPG with OU (EXPR and PPROP, all batch sizes)"),
    Claim("pend_s_hindsight_poor", "3.4.3", "fig 3.8",
          "HER and HERGD in combination with shaped reward functions, already mentioned in Section 3.4.3, "
          "performed poorly, these evaluations are discarded",
          (Compare(_pend(PEND_S, **EXPR), _pend(PEND_S, **HER)), Compare(_pend(PEND_S, **EXPR), _pend(PEND_S, **HERGD))),
          "the shaped test return of EXPR above HER's and above HERGD's (both over EXPR), over the same learners, "
          "explorations and batch sizes, paired by seed"),
    # -- 3.4.3, pendulum, non-shaped (fig 3.9) --
    Claim("pend_ns_quite_bad", "3.4.3", "fig 3.9",
          "In general it can be said that the task solving performance was quite bad.",
          (Compare(_pend(PEND_NS, **FIG_3_9), relation="<"),),
          "mean non-shaped test return over all methods below 0: upright (within 1 degree) less than half the "
          "time; decided only where DDPG learned the shaped pendulum at this budget (upright in more than 10 % of "
          "its test episodes), so that 'bad' is the reward's doing, not the budget's",
          requires=(Compare(_pend(PEND_S, "test_reached", algorithm="ddpg", **PLAIN), threshold=0.1),)),
    Claim("pend_ns_harder", "3.4.3", "figs 3.8, 3.9",
          "Again, as it was the case in the bit-flip environment 3.4.2, it can be seen that with non shaped rewards "
          "the task is much harder to solve.",
          (Compare(_pend(PEND_S, "test_upright", **PLAIN), _pend(PEND_NS, "test_upright", **PLAIN)),),
          "share of test steps upright (within 1 degree; the one measure both rewards share: eq. 3.7's return "
          "rescaled) higher when trained with the shaped reward, same methods, paired by seed"),
    Claim("pend_ns_hergd_fails", "3.4.3", "fig 3.9",
          "HERGD was not able to solve the environment at all.",
          (Compare(_pend(PEND_NS, hindsight="hergd"), relation="<"),
           Compare(_pend(PEND_NS, hindsight="hergd"), _pend(PEND_NS, **EXPR), relation="<")),
          "HERGD's non-shaped test return below 0 (upright less than half the time) and below EXPR's; decided "
          "only where EXPR reached upright in more than 5 % of its non-shaped test episodes (else nothing learned "
          "at this budget and 'HERGD fails' says nothing)",
          requires=(Compare(_pend(PEND_NS, "test_reached", **EXPR), threshold=0.05),)),
    Claim("pend_ns_her_like_hergd", "3.4.3", "fig 3.9",
          "The HER delivers quite the same result as HERGD and is therefore omitted.",
          (Compare(_pend(PEND_NS, **HER), _pend(PEND_NS, **HERGD), relation="~", margin=QUITE_SAME * 2 * 300),),
          "HER's non-shaped test return within 30 (5 % of the return's range: 300 steps of -1 .. +1, eq. 3.7) of "
          "HERGD's, both over EXPR, same learners, explorations and batch sizes, paired by seed"),
    Claim("pprop_hergd_bad_continuous", "4.3", "figs 3.8, 3.9",
          "Since PPROP and HERGD performed bad in continuous state space environments, EXPR is selected as replay "
          "memory method.",
          tuple(Compare(_pend(run, **EXPR), _pend(run, **other)) for run in (PEND_S, PEND_NS)
                for other in (PPROP, HERGD)),
          "on the pendulum (the continuous state space), with either reward: EXPR's test return above PPROP's "
          "and above HERGD's (over EXPR), same learners, explorations and batch sizes, paired by seed"),
    Claim("pend_ns_only_expr_eg_acceptable", "3.4.3", "fig 3.9",
          "Only, DDQN and DDPG in combination with EXPR as replay memory and EG or EGC as exploration method somehow "
          "managed to [...] perform acceptable.",
          (Compare(_pend(PEND_NS, algorithm="ddqn", **EXPR), _pend(PEND_NS, algorithm="dqn", **EXPR)),
           Compare(_pend(PEND_NS, algorithm="ddqn", **EXPR), _pend(PEND_NS, algorithm="ddqn", **PPROP)),
           Compare(_pend(PEND_NS, algorithm="ddpg", exploration="egc", **EXPR),
                   _pend(PEND_NS, algorithm="ddpg", exploration="ou", **EXPR)),
           Compare(_pend(PEND_NS, algorithm="ddpg", exploration="egc", **EXPR),
                   _pend(PEND_NS, algorithm="ddpg", exploration="egc", **PPROP))),
          "DDQN+EXPR above DQN+EXPR and DDQN+PPROP; DDPG+EGC+EXPR above DDPG+OU+EXPR and DDPG+EGC+PPROP"),
    Claim("pend_ns_batch_helps", "3.4.3", "fig 3.9",
          "In the other cases, where HERGD is not used, it can be seen that larger batch sizes will help to solve "
          "the task",
          (Compare(_pend(PEND_NS, **PLAIN, batch_size=LARGE_BATCH), _pend(PEND_NS, **PLAIN, batch_size=SMALL_BATCH)),),
          "non-shaped test return at the largest batch size above that at the smallest, methods without HERGD"),
    Claim("shaping_helps_every_learner", "3.5", "figs 3.4, 3.6, 3.8, 3.9",
          "Obviously, in all cases a shaped reward function should be used, since it drastically improves the "
          "learning performance.",
          (*(Compare(_bf(BF_S, "max_n", algorithm=a, batch_size=LARGE_BATCH),
                     _bf(BF_NS, "max_n", algorithm=a, batch_size=LARGE_BATCH), threshold=MUCH_N) for a in VALUE),
           *(Compare(_pend(PEND_S, "test_upright", algorithm=a, **PLAIN),
                     _pend(PEND_NS, "test_upright", algorithm=a, **PLAIN)) for a in ("dqn", "ddqn", "ddpg"))),
          "each learner on its own: DQN's and DDQN's largest n solved on bit-flip (largest batch) more than 2 "
          "higher ('drastically'), and each of "
          "DQN's, DDQN's and DDPG's share of pendulum test steps upright (EXPR and PPROP), higher when "
          "trained with the shaped reward; DDPG on bit-flip is claim bf_ddpg_shaping_gain_small's (there the "
          "thesis itself finds it 'not much better')"),
    Claim("batch_matters_more_when_sparse", "3.5", "figs 3.4, 3.6",
          "For the batch size it is recommended to choose a larger value depending on how sparse the rewards are.",
          (Compare(Arm(BF_NS, "success_rate", {"batch_size": LARGE_BATCH},
                       minus=Arm(BF_NS, "success_rate", {"batch_size": SMALL_BATCH})),
                   Arm(BF_S, "success_rate", {"batch_size": LARGE_BATCH},
                       minus=Arm(BF_S, "success_rate", {"batch_size": SMALL_BATCH}))),),
          "the gain in success rate from the smallest to the largest batch size larger with the sparse "
          "(non-shaped) reward than with the shaped one"),
    # -- table 3.3: each cell's pick beats every other candidate of its class --
    *(Claim(f"table_3_3_{cell}", "3.5", "table 3.3", f"{label}: {pick}",
            (Best(run, metric, {"algorithm": algorithms}, expected, within=within,
                  noninferior=QUITE_SAME if state == "cont" else 0.0, exclude=exclude),),
            f"{'success rate of the protocol' if metric == 'success_rate' else 'test return'} of {pick} "
            + ("above every other (algorithm, memory) of the class" if state == "dis" else
               "above every candidate of another algorithm, and no more than 5 % of the return's range below any "
               "other memory of its algorithm (the thesis recommends EXPR 'because it performs quite same as "
               "PPROP and HERGD, but requires less training time'; the time is claim time_pprop_pendulum's)")
            + (", each with its best exploration" if within else "")
            + _left_out(exclude, run))
      for cell, label, run, metric, algorithms, expected, pick, within, state, exclude in (
          ("cont_cont_nonshaped", "cont. action space, cont. state space, non shaped", PEND_NS, "test_return",
           ("ddpg",), {"algorithm": "ddpg", **EXPR}, "DDPG, EXPR", "exploration", "cont", (HER,)),
          ("dis_cont_nonshaped", "dis. action space, cont. state space, non shaped", PEND_NS, "test_return", VALUE,
           {"algorithm": "ddqn", **EXPR}, "DDQN, EXPR", None, "cont", (HER,)),
          ("cont_dis_nonshaped", "cont. action space, dis. state space, non shaped", BF_NS, "success_rate",
           ("ddpg",), {"algorithm": "ddpg", **HERGD_PPROP}, "DDPG, HERGD(PPROP)", None, "dis", (HER,)),
          ("dis_dis_nonshaped", "dis. action space, dis. state space, non shaped", BF_NS, "success_rate", VALUE,
           {"algorithm": "ddqn", **HERGD_PPROP}, "DDQN, HERGD(PPROP)", None, "dis", (HER,)),
          ("cont_cont_shaped", "cont. action space, cont. state space, shaped", PEND_S, "test_return", ("ddpg",),
           {"algorithm": "ddpg", **EXPR}, "DDPG, EXPR", "exploration", "cont", (HER, HERGD)),
          ("dis_cont_shaped", "dis. action space, cont. state space, shaped", PEND_S, "test_return", VALUE,
           {"algorithm": "ddqn", **EXPR}, "DDQN, EXPR", None, "cont", (HER, HERGD)),
          ("cont_dis_shaped", "cont. action space, dis. state space, shaped", BF_S, "success_rate", ("ddpg",),
           {"algorithm": "ddpg", **EXPR}, "DDPG, EXPR", None, "dis", ()),
          ("dis_dis_shaped", "dis. action space, dis. state space, shaped", BF_S, "success_rate", VALUE,
           {"algorithm": "ddqn", **PPROP}, "DDQN, PPROP", None, "dis", ()))),
    # -- 4.4, the rover (fig 4.17) --
    Claim("rover_simple_positive_by_400", "4.4", "fig 4.17",
          "Considering the simple agent, whose line is drawn in red, it can be observed that after ≈ 400 episodes "
          "the average reward becomes positive.",
          (Compare(Arm(ROVER, "test_return", {"rover_agent": "simple"}, episode=500, early=True)),),
          "the simple agent's mean test return over its last tests up to episode 500 (the tests after 'about "
          "400') above 0 (a test episode scores -5 000 when the LED is never seen); a shorter run can confirm "
          "this, not refute it"),
    Claim("rover_simple_stops_improving", "4.4", "fig 4.17",
          "After ≈ 1000 episodes the improvement stops.",
          (Compare(Arm(ROVER, "test_return", {"rover_agent": "simple"}, episode=1500,
                       minus=Arm(ROVER, "test_return", {"rover_agent": "simple"}, episode=1000)),
                   relation="~", margin=2500.0),),
          "the simple agent's test return at episode 1 500 within 2 500 (5 % of the range) of that at episode 1 000"),
    Claim("rover_simple_keeps_improving", "4.4", "fig 4.17",
          "From then on, it can be seen, that the simple agent is constantly improving its task solving "
          "performance.",
          (Compare(Arm(ROVER, "test_return", {"rover_agent": "simple"}, episode=1000,
                       minus=Arm(ROVER, "test_return", {"rover_agent": "simple"}, episode=500))),),
          "the simple agent's test return at episode 1 000 above that at episode 500, paired by seed"),
    Claim("rover_simple_docks_almost_everywhere", "4.4", "fig 4.17",
          "From then on the simple agent has learned to find the charging station from almost every state of the "
          "environment.",
          (Compare(Arm(ROVER, "test_reached", {"rover_agent": "simple"}, episode=1500), threshold=0.8),),
          "the simple agent charges in more than 80 % of its test episodes (each from a random start) up to "
          "episode 1 500"),
    Claim("rover_real_never_learns", "4.4", "fig 4.17",
          "However, looking at the real agent model, drawn in blue, it can be said that no learning success was made.",
          (Compare(Arm(ROVER, "test_reached", {"rover_agent": "real"}), relation="<", threshold=0.1),
           Compare(Arm(ROVER, "test_reached", {"rover_agent": "simple"}),
                   Arm(ROVER, "test_reached", {"rover_agent": "real"}))),
          "the real agent charges in fewer than 10 % of its last test episodes, and in fewer than the simple "
          "agent; decided only where the simple agent charges in more than 10 % (else no rover learned at this "
          "budget)", requires=(Compare(Arm(ROVER, "test_reached", {"rover_agent": "simple"}), threshold=0.1),)),
    Claim("rover_real_spins", "4.4", "fig 4.17",
          "Due to the drifting behaviour of OU, in most cases the agent only learns to spin around its own axis.",
          (Compare(Arm(ROVER, "test_spin", {"rover_agent": "real"}, episode=1500, early=True), threshold=0.5),),
          "'in most cases': the real agent spins in place -- nets at least two full turns of heading one way while "
          "staying on average within 0.3 m (a tenth of the arena's side) of its start (measures.spun) -- in more "
          "than half of its last test episodes up to episode 1 500, per seed; a shorter run can confirm this, not "
          "refute it"),
    Claim("rover_real_reached_not_repeated", "4.4", "fig 4.17",
          "Even if the agent has managed to reach the charging pads properly within an episode, it will not learn "
          "to repeat this behaviour after training ends",
          (Compare(Arm(ROVER, "test_reached", {"rover_agent": "real"}),
                   Arm(ROVER, "test_reached_best", {"rover_agent": "real"}), relation="<"),),
          "the real agent's share of charging last test episodes below the best share it reached in any one round "
          "of tests, paired by seed; decided only where some round of its tests charged (it 'managed to reach "
          "the charging pads')",
          requires=(Compare(Arm(ROVER, "test_reached_best", {"rover_agent": "real"}), threshold=0.0),)),
)


# ---------------------------------------------------------------------------------------------- evaluation

@dataclass
class TestResult:
    label: str  # what was compared
    verdict: str  # raw: where the 95 % interval lies
    a: float | None = None
    b: float | None = None
    interval: stats.Interval | None = None
    count: str = ""
    relation: str = ">"
    threshold: float = 0.0
    margin: float = 0.0
    ratio: bool = False
    reason: str = ""  # why a test could not be measured
    names: tuple = ()  # table 3.3 tests: the two candidates' labels
    units: int = 0  # the seeds, attempts or repeats the interval is over
    left_out: tuple = ()  # the raw verdict with each unit left out in turn (robustness)
    p: tuple = (1.0, 1.0)  # one-sided (p_agree, p_disagree): stats.p_values
    adjusted: str = stats.UNDECIDED  # the verdict after Holm's correction over the report's family (decide)
    repeat_of: str = ""  # the label of an earlier test of the claim that this one repeats (not counted)
    runs: tuple = ()  # the runs its arms read (a repeat reads the same runs with the same arms)
    bimodal: str = ""  # an arm's per-unit values in two clusters (stats.bimodal): few seeds decide little there

    @property
    def counted(self) -> bool:
        return not self.repeat_of


@dataclass
class ClaimResult:
    claim: Claim
    verdict: str  # raw: from the tests' raw verdicts (stats.overall)
    tests: list = field(default_factory=list)
    robustness: float = math.nan  # the share of leave-one-unit-out subsets whose raw verdict is the same
    unmet: str = ""  # a precondition that did not agree: the claim stays undecided
    adjusted: str = stats.UNDECIDED  # from the tests' Holm-adjusted verdicts
    final: str = stats.UNDECIDED  # the report's verdict: adjusted, and undecided where not robust


def resolve(arm: Arm | None, runs: dict[str, RunData]) -> Arm | None:
    """``batch_size="small"/"large"`` as the run's smallest / largest batch size, ``n="low"/"high"`` as the
    lower / upper half of its n values.  "small" in a run of one batch size is :class:`Unmeasurable`: the
    thesis's "even with smaller batch sizes" is not read on its largest one (which the quick scale's shaped
    bit-flip stage alone has: the test would repeat its claim's overall one)."""
    if arm is None:
        return None
    where = dict(arm.where)
    if where.get("batch_size") in (SMALL_BATCH, LARGE_BATCH) or where.get("n") in (LOW_N, HIGH_N):
        if arm.run not in runs:
            raise Unmeasurable(f"run {arm.run!r} is not available")
        run = runs[arm.run]
    if where.get("batch_size") in (SMALL_BATCH, LARGE_BATCH):
        sizes = sorted({int(r["batch_size"]) for r in run.timing} if run.task == "timing"
                       else {a["batch_size"] for a in run.agents})
        if where["batch_size"] == SMALL_BATCH and len(sizes) == 1:
            raise Unmeasurable(f"run {arm.run!r} has one batch size ({sizes[0]}): no smaller one to read")
        where["batch_size"] = sizes[0] if where["batch_size"] == SMALL_BATCH else sizes[-1]
    if where.get("n") in (LOW_N, HIGH_N):
        ns = sorted({a["n"] for a in run.agents})
        half = len(ns) // 2
        where["n"] = tuple(ns[:half] if where["n"] == LOW_N else ns[half:])
    return dataclasses.replace(arm, where=where, minus=resolve(arm.minus, runs))


def _verdict(iv: stats.Interval, test: Compare, short: str) -> str:
    verdict = stats.verdict(iv, test.relation, test.threshold, test.margin)
    return stats.UNDECIDED if verdict == stats.DISAGREES and short else verdict  # not yet is not never


def _runs_of(*arms) -> tuple:
    """The runs ``arms`` (and the arms they subtract) read, in order."""
    return tuple(x.run for arm in arms if arm is not None for x in (arm, arm.minus) if x is not None)


def _compare(test: Compare, runs, rng) -> TestResult:
    label = test.a.label() + (f" vs {test.b.label()}" if test.b else f" vs {test.threshold:g}")
    try:
        a, b = resolve(test.a, runs), resolve(test.b, runs)
        if a == b or any(x is not None and x.minus is not None and dataclasses.replace(x, minus=None) == x.minus
                         for x in (a, b)):
            raise Unmeasurable(f"both arms of {label} are the same: the run has one batch size")
        label = a.label() + (f" vs {b.label()}" if b else "")
        sa, sb = sample(runs, a), (sample(runs, b) if b else None)
    except Unmeasurable as e:
        return TestResult(label, stats.UNDECIDED, relation=test.relation, threshold=test.threshold,
                          margin=test.margin, ratio=test.ratio, reason=str(e), runs=_runs_of(test.a, test.b))
    iv = stats.interval(sa, sb, rng)
    short = sa.short_of or (sb.short_of if sb else "")
    units = min(sa.k, sb.k) if sb else sa.k
    left_out = tuple(_verdict(stats.interval(sa.less(j), sb.less(j) if sb else None, rng), test, short)
                     for j in range(units)) if units > 2 else ()
    flag = "; ".join(x for x in (sa.bimodal, sb.bimodal if sb else "") if x)
    return TestResult(label, _verdict(iv, test, short), sa.point(), sb.point() if sb else None, iv,
                      sa.count + (f"; {flag}" if flag else ""),
                      test.relation, test.threshold, test.margin, test.ratio, reason=short, units=units, bimodal=flag,
                      left_out=left_out, p=stats.p_values(iv, test.relation, test.threshold, test.margin),
                      runs=_runs_of(a, b))


def candidates(run: RunData, best: Best) -> list[dict]:
    """The class's candidates, each as the selector of its agents (with its best ``within`` value)."""
    out = []
    excluded = {i for where in best.exclude for i, a in enumerate(run.agents) if matches(a, {**best.where, **where})}
    chosen = [i for i in run.select(best.where) if i not in excluded]
    for key in dict.fromkeys(tuple(run.agents[i][k] for k in best.by) for i in chosen):
        where = {**best.where, **dict(zip(best.by, key))}
        if best.within:
            options = sorted({run.agents[i][best.within] for i in run.select(where)})
            where[best.within] = max(options, key=lambda o: sample({run.name: run}, Arm(
                run.name, best.metric, {**where, best.within: o})).point())
        out.append(where)
    return out


def _best(test: Best, runs, rng) -> list[TestResult]:
    try:
        if test.run not in runs:
            raise Unmeasurable(f"run {test.run!r} is not available")
        run = runs[test.run]
        options = candidates(run, test)
        [mine] = [w for w in options if all(w[k] == v for k, v in test.expected.items())]
        margin = test.noninferior * value_range(run, test.metric) if test.noninferior else 0.0
    except (Unmeasurable, ValueError) as e:
        return [TestResult(f"best of {test.where}", stats.UNDECIDED, reason=str(e))]
    out = []
    for other in options:
        if other is mine:
            continue
        same_algorithm = other.get("algorithm") == mine.get("algorithm")
        r = _compare(Compare(Arm(test.run, test.metric, mine), Arm(test.run, test.metric, other),
                             threshold=-margin if same_algorithm and margin else 0.0), runs, rng)
        names = tuple(method_name(w) + (f" ({w[test.within].upper()})" if test.within else "") for w in (mine, other))
        r.label, r.names = f"{names[0]} vs {names[1]}", names
        out.append(r)
    return out


def _robustness(tests: list[TestResult], verdict: str) -> float:
    """The share of leave-one-unit-out subsets (unit j left out of every sample) whose claim verdict is
    ``verdict``; nan where no test was measured over more than two units."""
    measured = [t for t in tests if t.counted and t.interval is not None]
    if not measured or not all(t.left_out for t in measured):
        return math.nan
    subsets = min(len(t.left_out) for t in measured)
    return float(np.mean([stats.overall([t.left_out[j] for t in measured]) == verdict for j in range(subsets)]))


def evaluate(claim: Claim, runs: dict[str, RunData]) -> ClaimResult:
    """Every test of the claim with its interval, raw verdict and leave-one-out verdicts; the claim's raw
    verdict (``stats.overall`` of its counted tests; undecided while a precondition does not agree) and
    robustness.  ``decide`` adds the Holm-adjusted and final verdicts over a whole report."""
    rng = stats.rng_for(claim.id)
    tests = []
    for t in claim.tests:
        tests += _best(t, runs, rng) if isinstance(t, Best) else [_compare(t, runs, rng)]
    seen = {}
    for t in tests:  # a test whose arms resolve to an earlier one's (a run of one batch size) is not counted twice
        if t.interval is not None:
            key = (t.runs, t.label, t.relation, t.threshold, t.margin)
            t.repeat_of = seen.get(key, "")
            seen.setdefault(key, t.label)
    verdict = stats.overall([t.verdict for t in tests if t.counted])
    unmet = ""
    for pre in claim.requires:
        r = _compare(pre, runs, rng)
        if r.verdict != stats.AGREES:
            unmet = f"{r.label} {pre.relation} {pre.threshold:g} is {r.verdict}"
            unmet += f" ({r.reason})" if r.reason else ""
            verdict = stats.UNDECIDED
            break
    robustness = math.nan if unmet else _robustness(tests, verdict)
    return ClaimResult(claim, verdict, tests, robustness, unmet)


def claim_p(r: ClaimResult) -> tuple[float, float]:
    """The claim's two-sided p-values ``(agree, disagree)`` from its counted tests' (issue 45): it agrees only
    if every test agrees, so its agree p is the largest of theirs (an intersection-union test, no correction
    within the claim; 1 while a test is unmeasured); it disagrees if any test does, so its disagree p is the
    smallest times the number of tests (Bonferroni within the claim), over the tests that can refute (a run
    short of the claim's horizon cannot)."""
    counted = [t for t in r.tests if t.counted]
    two = lambda p: min(1.0, 2 * p)
    measured = [t for t in counted if t.interval is not None]
    agree = max((two(t.p[0]) for t in measured), default=1.0) if measured and len(measured) == len(counted) else 1.0
    refuting = [two(t.p[1]) for t in measured if not t.reason]
    disagree = min(1.0, len(counted) * min(refuting)) if refuting else 1.0
    return agree, disagree


def decide(evaluated: list[ClaimResult]) -> list[ClaimResult]:
    """Holm's correction over claims: one p-value per claim (:func:`claim_p`, the smaller of its two, in the
    direction it points) in the family of the findings and our hypotheses (the sanity checks a family of their
    own); a claim with an unmet precondition is undecided and not in the family.  Each test's ``adjusted``
    verdict is its own at the multiplier its claim received.  Then each claim's final verdict: the adjusted one
    where its robustness is at least ``stats.ROBUST`` (or not defined), else undecided."""
    for kinds in ((FINDING, OURS), (SANITY,)):
        family = [r for r in evaluated if r.claim.kind in kinds and not r.unmet]
        ps = [claim_p(r) for r in family]
        adjusted = stats.holm([min(p) for p in ps])
        for r, (agree, disagree), held in zip(family, ps, adjusted):
            direction = stats.AGREES if agree <= disagree else stats.DISAGREES
            r.adjusted = direction if held < 1 - stats.LEVEL else stats.UNDECIDED
            factor = held / min(agree, disagree) if min(agree, disagree) > 0 else 1.0
            counted = sum(t.counted for t in r.tests)
            for t in r.tests:
                if t.counted and t.interval is not None:
                    t_agree, t_disagree = min(1.0, 2 * t.p[0]), min(1.0, 2 * t.p[1]) * counted
                    t.adjusted = (stats.AGREES if t_agree * factor < 1 - stats.LEVEL else
                                  stats.DISAGREES if t_disagree * factor < 1 - stats.LEVEL and not t.reason else
                                  stats.UNDECIDED)
    for r in evaluated:
        if r.unmet:
            r.adjusted = stats.UNDECIDED
        robust = math.isnan(r.robustness) or r.robustness >= stats.ROBUST
        r.final = r.adjusted if robust else stats.UNDECIDED
    return evaluated


def judge(runs: dict[str, RunData], chosen=CLAIMS) -> list[ClaimResult]:
    """The ``chosen`` claims evaluated on ``runs`` and decided together (one Holm family)."""
    return decide([evaluate(c, runs) for c in chosen])
