"""The training loop of algorithms 3-5 as one compiled, vmapped graph: each learner family's loop, chosen once
at trace time.

``make_train(static)`` returns ``Train(init, chunk, evaluate, agent_step, ...)``:

* ``init(hparams, keys) -> Carry``: every agent's learner, memory, exploration state and environment, from
  per-agent hyperparameters and keys (``engine/agent_state.py``).
* ``chunk(carry, hparams) -> (carry, metrics)``: advances every agent by ``static.chunk_episodes`` episodes
  (``engine/episodes.py``'s ``chunk_of``), each its family's episode:

  - off-policy (``engine/off_policy.py``): a scan of steps, each the actors' step (``engine/acting.py``),
    the store into the replay memory, the learning step, the NaN guard (each step deciding by a branch whether
    it learns; on an accelerator, ``after_warmup`` for the chunks after the warm-up: which steps learn, and
    TD3's delay, known at trace time); the replay's episode end;
  - on-policy (``engine/on_policy.py``): blocks of acting steps whose transitions are the scan's outputs,
    the update where a rollout ends;
  - with ``pipeline`` K, off-policy: the actors and the learner on two devices at once, exchanging every K
    steps (``engine/pipeline.py``).

The host calls the same compiled ``chunk`` over and over (progress, metrics, checkpoints between calls); a
sweep's graphs (one per ``Static``) are compiled together as one executable (``engine/fuse.py``).  With goal
inputs (``static.goal_input``) the networks see ``obs || goal`` (``algorithms/replay/hindsight.py`` says
which goal).

Actors (``static.actors`` = E, the thesis's parallel-agents future work): an agent steps E copies of its
environment at once, each an ``Actor`` of its own (exploration state, environment, observation, the expert's
memory; a leading axis of E on those fields of ``AgentState``), acting through the one learner and storing
all E transitions into the one memory; on each learning step an off-policy learner takes
``updates_per_step`` gradient steps.  With one actor there is no actor axis and the graph is the
one-environment loop of algorithms 3-5.  Optionally the actors explore on Ape-X's ladder
(``actor_noise_alpha``: actor i's epsilon and noise times 0.4^(alpha i/(E-1))).
"""
from __future__ import annotations

import os

import jax
import jax.numpy as jnp

import envs_mjx
from algorithms import actions as actions_lib, exploration, replay as replay_lib
from sles_jax.engine import off_policy, on_policy, pipeline, placement
from sles_jax.engine.agent_state import Carry, Loop, Train, init_agent, learner_statics
from sles_jax.engine.config import ConfigError, Static
from sles_jax.engine.episodes import chunk_of, evaluate


def loop_of(static: Static) -> Loop:
    """The environment, action mapping, learner (M), replay memory (RM), exploration (E) and rewards (RF)."""
    env = envs_mjx.get(static.env)
    actions = actions_lib.make(env, static, static.discrete)
    own = learner_statics(static) | ({"discrete": actions.discrete} if static.learner.DISCRETE is None else {})
    learner = static.learner.make(static.hidden, actions.size, **own)
    return Loop(static, env, actions, learner, replay_lib.get(static.prioritized),
                exploration.for_learner(static.discrete, static.explorations), tuple(env.REWARDS.values()))


BRANCH_FREE_ENV = "SLES_BRANCH_FREE"  # 1 / 0: every off-policy graph with / without the accelerator's program


def branch_free_by_default(mesh=None) -> bool:
    """``make_train``'s default ``branch_free``: on an accelerator (the default backend, or ``mesh``'s devices),
    unless ``SLES_BRANCH_FREE`` is 1 or 0 (e.g. the accelerator's program on the CPU, to test it in a sweep)."""
    env = os.environ.get(BRANCH_FREE_ENV)
    if env not in (None, "", "0", "1"):
        raise ConfigError(f"invalid {BRANCH_FREE_ENV}={env!r}: allowed 1 (no branch per step after the warm-up) "
                          "or 0 (a branch per step)")
    if env:
        return env == "1"
    return (jax.default_backend() if mesh is None else mesh.devices.flat[0].platform) != "cpu"


def make_train(static: Static, mesh=None, branch_free: bool | None = None) -> Train:
    """The graph of ``static``: its agents' init and chunk, vmapped over agents and jitted.  With ``pipeline``
    the chunk runs each agent's actors and learner on two devices (``engine/pipeline.py``) over ``mesh``'s
    ``stage`` axis (the placement's: ``Placement(..., stages=2)``; default all devices in pairs).

    ``branch_free`` (default: :func:`branch_free_by_default`, on an accelerator) compiles an off-policy graph's steps after the warm-up without
    a branch per step (``off_policy.make_chunks``: ``Train.after_warmup`` from chunk ``Train.warmup_chunks`` on,
    the host choosing): a GPU waits for each branch's predicate on the host.  The
    CPU keeps one branch per step, which costs it nothing of the kind: without it DDQN ran 0.83x as fast at one
    agent there (RESULTS.md, issue 44), and the warm-up's own program costs compile time."""
    loop = loop_of(static)

    def init(hparams, keys) -> Carry:
        return Carry(jax.vmap(lambda hp, k: init_agent(loop, hp, k))(hparams, keys), jnp.int32(0))

    agent_step, cycle, after, warmup = None, 1, None, 0
    if static.on_policy:
        chunk = chunk_of(loop, on_policy.run_episode)
    elif not static.pipeline:
        branch_free = branch_free_by_default(mesh) if branch_free is None else branch_free
        chunk, after = off_policy.make_chunks(loop, branch_free)
        agent_step = jax.jit(jax.vmap(lambda a, hp, t: off_policy.agent_step(loop, a, hp, t), in_axes=(0, 0, None)))
        cycle = off_policy.cycle(static)[0] if branch_free else 1
        warmup = off_policy.warmup_chunks(static) if after is not None else 0
    else:
        if static.pipeline * static.actors > static.memory_slots:  # a block's writes would overlap themselves
            raise ConfigError(f"invalid pipeline {static.pipeline}: a block's {static.pipeline} x {static.actors} "
                              f"transitions exceed the replay memory's {static.memory_slots} slots")
        if mesh is not None and "stage" not in mesh.axis_names:
            raise ConfigError(f"invalid pipeline {static.pipeline}: the graph is placed on devices without stages "
                              "(engine/placement.py: Placement(..., stages=2))")
        chunk = pipeline.make_chunk(loop, placement.pair_mesh() if mesh is None else mesh)
    return Train(init=jax.jit(init), chunk=jax.jit(chunk, donate_argnums=0),
                 evaluate=jax.jit(jax.vmap(lambda a, hp: evaluate(loop, a, hp))), agent_step=agent_step,
                 cycle=cycle, after_warmup=None if after is None else jax.jit(after, donate_argnums=0),
                 warmup_chunks=warmup)
