"""An agent's actors and its learner on two devices at once, exchanging every K steps (``pipeline`` K).

An agent's step is its actors' stage (acting, the environments, the
transitions) and its learner's (minibatch, update, guard); within a step
neither needs the other's result, so the two can run side by side where there
are two devices for one agent (a single seed on a 2-core CPU, or a sweep with
fewer agents than devices).  With ``pipeline`` K >= 1 a graph runs over a mesh
axis ``stage`` of two devices (``engine/placement.py``): in every block of K
steps device :data:`ACTORS` runs the actors' K steps (:func:`actors_step`)
and device :data:`LEARNER` the learner's K learning steps (:func:`off_policy.learn`
under :func:`off_policy.guard`), each a real branch of its own, concurrently; then
one all-reduce (:func:`exchange`) hands the K steps' transitions and rewards to
the learner's device and the parameters, the guard's verdict and the losses to
the actors' device.  Against the one-device loop:

* the learner's minibatches in a block come from the memory as it was at the
  block's start (without the block's K x E newest transitions), and the
  priorities of what they sampled (PER) reach the memory at the block's end;
* the actors act on the parameters of the last exchange, up to K learning
  steps old (Ape-X's actors fetch the learner's every 400 frames; Horgan et al.
  2018, sec. 3);
* the learner's ``discovered`` (HERGD's goal input) is the last exchange's, and
  the ``updates_per_step`` gradient steps of a learning step sample the same
  priorities.

Without gradient steps the two loops are the same.  Each device holds the whole
agent and what it does not own goes stale between exchanges; a chunk's result
takes each part from its owner (the actors' fields from :data:`ACTORS`, the rest
from :data:`LEARNER`), so at a chunk boundary the carry is the agent state the
rest of the engine knows (checkpoints, resume, a search's exchanges, the saved
policy).  Both devices run the episode-end stages and the tests on the same
exchanged parameters and keys; the metrics are the learner device's.  An
exchange costs tens of microseconds on a CPU (a rendezvous of the two devices'
threads), hence K.  Off-policy learners only; not with parameter noise (it
adapts on the memory the actors do not hold); ``warmup_steps`` >= K, so that no
gradient step samples a memory the first exchange has not filled yet.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from sles_jax.engine import episodes, off_policy
from sles_jax.engine.acting import actors_step, step_split
from sles_jax.engine.agent_state import AgentState, Carry, Loop, held

ACTORS, LEARNER = 0, 1  # the devices of the ``stage`` axis
ACTOR_FIELDS = ("explore", "env_state", "obs", "step", "expert", "param_noise")  # AgentState's fields the actors own


class _Acting(NamedTuple):
    """What the actors' stage reads of the learner: its parameters."""

    params: Any


def _to_words(x):
    """``x`` as exact uint32 words: 4-byte types bit for bit, booleans and narrower types widened first."""
    x = jnp.asarray(x)
    if x.dtype == jnp.bool_:
        return x.astype(jnp.uint32).reshape(-1)
    if x.dtype.itemsize != 4:
        x = x.astype(jnp.float32 if jnp.issubdtype(x.dtype, jnp.floating) else jnp.int32)
    return jax.lax.bitcast_convert_type(x, jnp.uint32).reshape(-1)


def _from_words(words, like):
    """:func:`_to_words`'s inverse for an array shaped and typed like ``like``."""
    if like.dtype == jnp.bool_:
        return (words != 0).reshape(like.shape)
    if like.dtype.itemsize == 4:
        return jax.lax.bitcast_convert_type(words, like.dtype).reshape(like.shape)
    wide = jnp.float32 if jnp.issubdtype(like.dtype, jnp.floating) else jnp.int32
    return jax.lax.bitcast_convert_type(words, wide).astype(like.dtype).reshape(like.shape)


def exchange(role, from_actors, from_learner):
    """``(from_actors, from_learner)`` as device :data:`ACTORS` and device :data:`LEARNER` hold them, on both
    devices: one all-reduce of their words over ``stage`` (each device contributes its own part, zeros for the
    other's), exact for every dtype."""
    parts = [jax.tree.leaves(from_actors), jax.tree.leaves(from_learner)]
    words = [jnp.concatenate([_to_words(x) for x in leaves]) for leaves in parts]
    mine = jnp.concatenate([jnp.where(role == ACTORS, words[0], 0), jnp.where(role == LEARNER, words[1], 0)])
    summed = jax.lax.psum(mine, "stage")
    out, at = [], 0
    for tree, leaves in zip((from_actors, from_learner), parts):
        got = []
        for x in leaves:
            got.append(_from_words(summed[at:at + jnp.size(x)], jnp.asarray(x)))
            at += jnp.size(x)
        out.append(jax.tree.unflatten(jax.tree.structure(tree), got))
    return tuple(out)


def step_keys(agent: AgentState, k: int):
    """The next ``k`` steps' keys (``agent_state.STEP_KEYS``, a leading axis of ``k``) and the agent's key after them,
    as ``k`` calls of :func:`off_policy.live_step` split them."""
    def one(key, _):
        key, stage = step_split(key)
        return key, jnp.stack(stage)
    return jax.lax.scan(one, agent.key, None, length=k)


def _actors(loop: Loop, hp, ts, keys, agent: AgentState):
    """The actors' ``K`` steps (:func:`actors_step`) on the parameters they hold: ``(agent, (transitions,
    reward))``, stacked over the steps."""
    def one(agent, x):
        t, (k_act, k_env, k_reset, _) = x
        moved, items, r = actors_step(loop, agent, hp, t, k_act, k_env, k_reset)
        return moved._replace(step=agent.step + 1), (items, r)
    return jax.lax.scan(one, agent, (ts, keys))


def _learner(loop: Loop, hp, ts, keys, agent: AgentState, replay):
    """The learner's ``K`` learning steps (:func:`off_policy.learn`, deferred priorities) under the guard, on
    ``replay`` as it is: ``(agent, (priorities, loss, frozen))``, stacked over the steps."""
    def one(agent, x):
        t, (_, _, _, k_learn) = x
        learner_state, priorities, loss = off_policy.learn(loop, agent, replay, k_learn, hp, t, defer=True)
        agent, _, loss = off_policy.guard(loop, agent, agent._replace(learner=learner_state), jnp.float32(0), loss, t)
        return agent, (priorities, loss, agent.diverged_at >= 0)
    return jax.lax.scan(one, agent, (ts, keys))


def _on(role, mine, run, state, *operands):
    """``run(state, *operands)`` on the device of role ``mine``; elsewhere ``state`` as it is and zeros for the
    rest of ``run``'s result (each device's stage is a real branch, so neither pays for the other's)."""
    def skip(state, *operands):
        _, rest = jax.eval_shape(run, state, *operands)
        return state, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), rest)
    return jax.lax.cond(role == mine, run, skip, state, *operands)


def block(loop: Loop, agent: AgentState, hp, ts, role):
    """The ``K`` steps ``ts``: the actors' on device :data:`ACTORS` and the learner's on :data:`LEARNER`
    at once, then the exchange; both devices apply the deferred priorities and store the actors' transitions
    (in that order: the priorities are of slots sampled before; the actors' device keeps an unused copy, which
    costs it less than a branch would), and take the actors' ``discovered`` and the learner's parameters and
    guard.  ``(agent, (reward, loss))``, the reward NaN where
    the learner had frozen the agent (as :func:`off_policy.guard` masks it)."""
    key, keys = step_keys(agent, ts.shape[0])
    acting = agent._replace(learner=_Acting(agent.learner.params), replay=None, diverged_at=None, key=None, best=None)
    acting, (items, r) = _on(role, ACTORS, lambda a: _actors(loop, hp, ts, keys, a), acting)
    learning = AgentState(learner=agent.learner, replay=None, explore=None, env_state=None, obs=None, step=None,
                          discovered=agent.discovered, diverged_at=agent.diverged_at, key=None, expert=None)
    learning, (priorities, loss, frozen) = _on(role, LEARNER, lambda a, m: _learner(loop, hp, ts, keys, a, m),
                                               learning, agent.replay)
    (items, r, discovered), (params, diverged_at, loss, frozen) = exchange(
        role, (items, r, acting.discovered), (learning.learner.params, learning.diverged_at, loss, frozen))
    replay = off_policy.reprioritise(loop, agent.replay, priorities, hp)
    # the K steps' transitions in step order (actor e of step s at s E + e), as K stores would write them
    flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[1 + (loop.static.actors > 1):]), items)
    with jax.named_scope("replay_add"):
        replay = loop.memory.add_many(replay, flat, hp, aligned=False)
    agent = acting._replace(learner=learning.learner._replace(params=params), replay=replay, discovered=discovered,
                            diverged_at=diverged_at, key=key, best=agent.best)
    return agent, (jnp.where(frozen.reshape(frozen.shape + (1,) * (r.ndim - 1)), jnp.nan, r), loss)


def episode(loop: Loop, agent: AgentState, hp, number, role):
    """Training episode ``number`` as :func:`off_policy.run_episode` runs it, its steps in blocks of ``K``."""
    agent = episodes.start_episode(loop, agent, hp, number)
    ts = episodes.episode_steps(loop, number).reshape(-1, loop.static.pipeline)
    agent, (r, loss) = jax.lax.scan(lambda a, t: block(loop, a, hp, t, role), agent, ts)
    agent = off_policy.end_of_episode(loop, agent, hp, number)
    return episodes.finish_episode(loop, agent, hp, number, r.reshape((-1,) + r.shape[2:]), loss.reshape(-1),
                                   held(loop, agent.replay))


def owned(agents: AgentState) -> AgentState:
    """``agents`` with a leading ``stage`` axis -> each field from the device that owns it."""
    pick = {f: getattr(agents, f) for f in AgentState._fields}
    return AgentState(**{f: jax.tree.map(lambda x: x[ACTORS if f in ACTOR_FIELDS else LEARNER], v)
                               for f, v in pick.items()})


def make_chunk(loop: Loop, mesh: Mesh):
    """``chunk(carry, hparams)`` as :func:`train.make_train` gives it, each agent pipelined over ``mesh``'s
    ``stage`` axis (its agents over ``agents``)."""

    def local(carry: Carry, hparams):
        role = jax.lax.axis_index("stage")
        out = episodes.chunk_of(loop, lambda loop, a, hp, number: episode(loop, a, hp, number, role))(carry, hparams)
        return jax.tree.map(lambda x: x[None], out)  # a leading stage axis: each device's own

    def chunk(carry: Carry, hparams):
        agents, per_agent = PartitionSpec("agents"), PartitionSpec(None, "agents")  # metrics: [episode, agent]
        staged, metrics = jax.shard_map(
            local, mesh=mesh, in_specs=(Carry(agents, PartitionSpec()), agents),
            out_specs=(Carry(PartitionSpec("stage", "agents"), PartitionSpec("stage")),
                       PartitionSpec("stage", None, "agents")), check_vma=False)(carry, hparams)
        # the metrics are the learner device's, but for whether an expert drove the episode: the actors' field
        metrics = {k: v[ACTORS if k == "demo" else LEARNER] for k, v in metrics.items()}
        at = lambda spec: lambda x: jax.lax.with_sharding_constraint(x, NamedSharding(mesh, spec))  # noqa: E731
        return (Carry(jax.tree.map(at(agents), owned(staged.agents)), at(PartitionSpec())(staged.episode[0])),
                jax.tree.map(at(per_agent), metrics))

    return chunk
