"""Rules across components: which learner, environment and demonstrations a config may put together.

A component checks its own fields (``check`` in its module); what needs two
kinds at once is decided here, where the engine sees the learners
(``algorithms``) and the environments (``envs_mjx``) side by side, so that
neither package imports the other.  ``config.validate`` applies :data:`RULES`.
"""
from __future__ import annotations

import algorithms
import envs_mjx
from algorithms import demonstrations
from sles_jax.declare import own_reward


def _learner(cfg):
    return algorithms.get(algorithms.family_of(cfg.algorithm))


def acts_discretely(learner, env: str) -> bool:
    """Whether ``learner`` (a module) acts by an index on environment ``env``: its ``DISCRETE``, or, where that is
    None (PPO, A2C: categorical or Gaussian policies), the environment's own kind of action."""
    if learner.DISCRETE is not None:
        return learner.DISCRETE
    return envs_mjx.known(env) is None and envs_mjx.get(env).ACTION == "discrete"


def actions(cfg):
    """A discrete learner spreads its K outputs over one actuator's range; it cannot drive several
    (``algorithms/actions.py``)."""
    env = envs_mjx.get(cfg.env)
    if _learner(cfg).DISCRETE is True and env.ACTION == "continuous" and env.action_size(cfg) > 1:
        continuous = [a for m in algorithms.learners() if m.DISCRETE is not True for a in m.ALGORITHMS]
        return (f"invalid algorithm {cfg.algorithm!r} for {cfg.env}: its {env.action_size(cfg)} actuators need a "
                f"continuous learner ({', '.join(continuous)})")
    return None


def learner_statics(cfg):
    """A learner's static field (it shapes that learner's networks) set for a learner that has no such field
    would split graphs for nothing: refused."""
    own = {f.name for f in _learner(cfg).FIELDS}
    for m in algorithms.learners():
        for f in m.FIELDS:
            if f.static and f.name not in own and getattr(cfg, f.name) != f.default:
                users = [a for other in algorithms.learners() if f in other.FIELDS for a in other.ALGORITHMS]
                return (f"invalid {f.name} {getattr(cfg, f.name)!r} for {cfg.algorithm}: it is a field of "
                        f"{', '.join(users)} only (leave it unset)")
    return None


def demos(cfg):
    """Demonstrations need the environment's expert for this config, in the learner's kind of action; cloning
    them needs a learner that declares ``CLONES`` (``algorithms/demonstrations.py``)."""
    if cfg.bc_weight > 0 and not getattr(_learner(cfg), "CLONES", False):
        cloners = [a for m in algorithms.learners() if getattr(m, "CLONES", False) for a in m.ALGORITHMS]
        return (f"invalid bc_weight {cfg.bc_weight} for {cfg.algorithm}: only a learner that clones "
                f"demonstrations takes it ({', '.join(cloners)}); else bc_weight 0")
    if cfg.bc_weight > 0 and cfg.demo_prob == 0:
        return f"invalid bc_weight {cfg.bc_weight}: it clones demonstrations, so it needs demo_prob > 0"
    if cfg.demo_prob == 0:
        return None
    env = envs_mjx.get(cfg.env)
    if not demonstrations.has_expert(env, cfg):
        which = " for this config" if hasattr(env, "expert_action") else ""
        return f"invalid demo_prob {cfg.demo_prob}: {cfg.env} has no expert{which} (demo_prob must be 0)"
    if acts_discretely(_learner(cfg), cfg.env) != (env.ACTION == "discrete"):
        return (f"invalid demo_prob {cfg.demo_prob}: {cfg.algorithm}'s actions cannot hold {cfg.env}'s "
                f"{env.ACTION} expert actions (demo_prob must be 0)")
    return None


def hindsight(cfg):
    """HER and HERGD relabel goals and recompute the agent's reward for them: they need an environment with a
    goal and a success test, and a reward function of the agent's (not the environment's own)."""
    if cfg.hindsight in ("none", "goal"):
        if cfg.her_store_k:
            return (f"invalid her_store_k {cfg.her_store_k}: it relabels at store time, so it needs hindsight her "
                    f"or hergd (hindsight is {cfg.hindsight!r})")
        return None
    env = envs_mjx.get(cfg.env)
    if env.REWARDS.get(cfg.reward) is own_reward or not hasattr(env, "success"):
        return (f"invalid hindsight {cfg.hindsight!r} for {cfg.env}: relabelling recomputes the reward for another "
                "goal, which needs the environment's goal and success and an agent-side reward (hindsight none)")
    return None


def n_step(cfg):
    """n-step returns read an off-policy learner's replay ring; store-time HER copies are not episodes."""
    if cfg.n_step == 1:
        return None
    if getattr(_learner(cfg), "ROLLOUT", False):
        return f"invalid n_step {cfg.n_step}: {cfg.algorithm} learns from rollouts (its own GAE), not a replay memory"
    if cfg.her_store_k:
        return (f"invalid n_step {cfg.n_step}: with her_store_k {cfg.her_store_k} the ring holds copies, not "
                "episodes (n_step must be 1, or relabel at sample time: her_store_k 0)")
    return None


def adaptive_replay(cfg):
    """An adaptive replay size resizes an off-policy learner's replay ring, not a rollout."""
    if cfg.replay_adapt and getattr(_learner(cfg), "ROLLOUT", False):
        return (f"invalid replay_adapt True for {cfg.algorithm}: it learns from rollouts, not a replay memory "
                "(replay_adapt False)")
    return None


def rollouts(cfg):
    """An on-policy learner learns once per rollout from the rollout itself (``engine/on_policy.py``): no extra
    gradient steps a step, no replay memory for parameter noise to adapt on or store-time HER to write to."""
    if not getattr(_learner(cfg), "ROLLOUT", False):
        return None
    if cfg.updates_per_step != 1:
        return (f"invalid updates_per_step {cfg.updates_per_step} for {cfg.algorithm}: it updates once per rollout "
                "(epochs sets its passes; updates_per_step must be 1)")
    if cfg.exploration == "param":
        return (f"invalid exploration 'param' for {cfg.algorithm}: parameter noise adapts on a replay memory, and "
                f"{cfg.algorithm} learns from rollouts (its own policy explores: exploration none)")
    if cfg.her_store_k:
        return (f"invalid her_store_k {cfg.her_store_k} for {cfg.algorithm}: store-time HER writes a replay memory, "
                f"and {cfg.algorithm} learns from rollouts (her_store_k 0)")
    return None


RULES = (actions, learner_statics, demos, hindsight, n_step, adaptive_replay, rollouts)


def check(cfg):
    """The first rule ``cfg`` breaks, as its one-line message, or None."""
    for rule in RULES:
        if msg := rule(cfg):
            return msg
    return None
