"""Bit-flip environment (thesis 3.4.2; Andrychowicz et al. 2017, HER, sec. 3.1).

The agent sees a bit vector of length ``n`` and flips one bit per step until it
equals a target vector.  ``n`` is *data*: vectors are padded to a static
``n_max`` so agents with different ``n`` run side by side in one graph.

Observation: ``uint8[n_max]``, bit ``i`` of the current vector at index ``i``;
indices ``>= n`` are always 0.
Action: ``int32`` index of the bit to flip, valid in ``[0, n)``; an index
``>= n`` is a no-op (learners never pick one: see :func:`action_mask`).
Reset: the vector is all zeros (thesis: "always reset to zero").
Target: :func:`target_bits` ``(n, target_seed)``, a fixed, documented look-up.
With ``random_goal`` (the HER paper's setting, sec. 3.1) the start vector and
the goal are instead drawn uniformly at random at every reset.
Done: never.  An episode is exactly 200 flips (thesis: "exactly after 200 bit
flips"); reaching the target is a *success* (see :func:`success`), not a
terminal state.  Decision: with the target terminal, the shaped reward (eq.
3.5) pays a neighbour of the target as much as the target itself (count/(n-1)
= 1), so a terminal +1 would be worth less than circling next to it and the
greedy policy would learn to avoid the target; as in the HER paper's bit-flip,
the episode runs on.

Rewards are not computed here (thesis 3.1, adapted interaction model): see
:data:`REWARDS`, which the agent applies to what it senses.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sles_jax.declare import Field, nonneg, positive, positive_or_auto

FIELDS = (
    Field("n", 8, "bit-flip vector length", check=positive),
    Field("n_max", None, "bit-flip padding length ('auto' = largest n)", static=True, type=int,
          check=positive_or_auto, resolve_group=lambda configs: max(c.n for c in configs)),
    Field("target_seed", 0, "bit-flip target table seed", dtype=np.uint32, check=nonneg),
    Field("random_goal", False, "bit-flip: random start and goal each episode (HER paper setting)"),
)


def check(cfg):
    if cfg.n_max is not None and cfg.n > cfg.n_max:
        return f"invalid n {cfg.n}: must be <= n_max ({cfg.n_max})"
    return None


class Params(NamedTuple):
    n: jax.Array  # int32, actual vector length, 1 <= n <= n_max
    target: jax.Array  # uint8[n_max], the goal vector (zeros beyond n)
    random_goal: jax.Array  # bool: random start and goal per episode instead


class State(NamedTuple):
    bits: jax.Array  # uint8[n_max]
    goal: jax.Array  # uint8[n_max], this episode's goal


def sample_observations(params: Params, count: int, rng) -> np.ndarray:
    """``count`` random bit vectors of the task's length, padding 0 (the int8 export's calibration)."""
    obs = (rng.random((count, params.target.shape[0])) < 0.5).astype(np.float32)
    obs[:, int(params.n):] = 0
    return obs


def default_config() -> dict:
    """Config defaults for bit-flip runs (thesis 3.4.2)."""
    return {"steps_per_episode": 200, "n": 8, "reward": "shaped"}


def _mix32(x: jax.Array) -> jax.Array:
    """The 'lowbias32' 32-bit integer hash (C. Wellons): xorshift-multiply, 2 rounds."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def target_bits(n: jax.Array, target_seed: jax.Array, n_max: int) -> jax.Array:
    """The target vector for length ``n`` and table seed ``target_seed``.

    Bit ``i < n`` is the top bit of ``mix32(mix32(mix32(seed) ^ n) ^ i)`` with
    ``mix32`` = :func:`_mix32` on uint32; bits ``>= n`` are 0.  If all ``n`` bits
    come out 0, bit 0 is set, so the target is never the all-zero start state.
    Pure integer arithmetic: the same table on every platform and JAX version.
    """
    n = jnp.asarray(n, jnp.uint32)
    row = _mix32(_mix32(jnp.asarray(target_seed, jnp.uint32)) ^ n)
    i = jnp.arange(n_max, dtype=jnp.uint32)
    bits = (_mix32(row ^ i) >> 31).astype(jnp.uint8) * (i < n)
    return bits.at[0].set(jnp.where(bits.any(), bits[0], 1))


def default_params(n: int | jax.Array = 8, target_seed: int | jax.Array = 0,
                   n_max: int | None = None, random_goal=False) -> Params:
    """Parameters for one bit-flip task; ``n_max`` defaults to ``n`` (static)."""
    n_max = int(n) if n_max is None else n_max
    return Params(n=jnp.asarray(n, jnp.int32), target=target_bits(n, target_seed, n_max),
                  random_goal=jnp.asarray(random_goal, jnp.bool_))


def params_from(static, hp) -> Params:
    """Environment parameters from a run's static config and dynamic hparams."""
    return default_params(hp.n, hp.target_seed, static.n_max, hp.random_goal)


def obs_size(static) -> int:
    return static.n_max


def num_actions(static) -> int:
    return static.n_max


OBS_DTYPE = jnp.uint8
HAS_TERMINAL = False  # episodes end by time limit only; the loop skips reset-on-terminal
ACTION = "discrete"


def action_mask(params: Params) -> jax.Array:
    """bool[n_max]: which action indices flip a real bit."""
    return jnp.arange(params.target.shape[0]) < params.n


def reset(params: Params, key: jax.Array) -> tuple[State, jax.Array]:
    """All zeros and the table target, or (``random_goal``) random start and goal bits."""
    k_bits, k_goal = jax.random.split(key)
    valid = (jnp.arange(params.target.shape[0]) < params.n).astype(jnp.uint8)
    draw = lambda k: jax.random.bernoulli(k, 0.5, params.target.shape).astype(jnp.uint8) * valid
    bits = jnp.where(params.random_goal, draw(k_bits), jnp.zeros_like(params.target))
    goal = jnp.where(params.random_goal, draw(k_goal), params.target)
    return State(bits, goal), bits


def step(params: Params, state: State, action: jax.Array, key: jax.Array):
    """Flip bit ``action``; returns ``(state, obs, done)`` with done always false."""
    del key
    flip = ((jnp.arange(state.bits.shape[0]) == action) & (action < params.n)).astype(jnp.uint8)
    bits = state.bits ^ flip
    return State(bits, state.goal), bits, jnp.bool_(False)


def goal_is_fixed(params: Params) -> jax.Array:
    """The table target unless random goals are drawn (then a policy needs its goal given)."""
    return ~params.random_goal


def goal(params: Params, state: State) -> jax.Array:
    """The goal the reward functions compare against: this episode's (the table target unless random)."""
    del params
    return state.goal


def success(params: Params, achieved: jax.Array, goal: jax.Array) -> jax.Array:
    """The vector equals the goal (bits beyond n are 0 in both)."""
    del params
    return jnp.all(achieved == goal)


def solved(params: Params, steps_to_success: jax.Array) -> jax.Array:
    """Thesis protocol test: the greedy policy reaches the target within n flips."""
    return (steps_to_success > 0) & (steps_to_success <= params.n)


def reward_nonshaped(params: Params, obs, action, next_obs, goal) -> jax.Array:
    """Eq. 3.4: +1 if the vector equals the target, else -1."""
    return jnp.where(success(params, next_obs, goal), 1.0, -1.0)


def reward_shaped(params: Params, obs, action, next_obs, goal) -> jax.Array:
    """Eq. 3.5: +1 if equal, else (number of equal bits) / (n - 1).

    Decision: for n = 1 the printed formula divides by zero; we divide by
    max(n - 1, 1), so a wrong single bit gives 0.
    """
    valid = jnp.arange(goal.shape[0]) < params.n
    equal = jnp.sum((next_obs == goal) & valid)
    shaped = equal / jnp.maximum(params.n - 1, 1)
    return jnp.where(success(params, next_obs, goal), 1.0, shaped).astype(jnp.float32)


REWARDS = {"shaped": reward_shaped, "nonshaped": reward_nonshaped}
