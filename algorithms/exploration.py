"""Exploration methods, the thesis's E (2.1.10, 3.2.2-3.2.3).

Each method is a pure function ``(key, action, action_mask, noise, hp, t) ->
action`` on the learner's behaviour action, registered in ``METHODS`` with
the kind of learner it serves.  Within a kind the method is data
(``hp.exploration`` indexes the kind's names), so e.g. EGC and OU agents
share one graph; a kind's bundle (:func:`for_learner`) carries the state all
its methods share: ``init(action_size) -> state``, ``reset(state) -> state`` at
every episode start, ``act(state, key, action, action_mask, hp, t) -> (action, state)``.

* discrete learners: ``eg`` -- epsilon-greedy (eq. 2.20).
* continuous learners (actions in ``[-1, 1]^d``; the state is one OU process
  that advances every step whichever method an agent uses):
  ``egc`` -- epsilon-greedy continuous (eq. 3.1): with probability epsilon
  every dimension is replaced by a uniform draw from ``[-1, 1]``;
  ``ou`` -- Ornstein-Uhlenbeck noise added to the action (eq. 2.21/2.22),
  Euler-Maruyama with dt = 1 (SPEC decision), ``X_0 = 0`` at every episode
  start, result clipped to ``[-1, 1]``; not annealed (thesis 3.3); with
  ``ou_theta = 1`` it is i.i.d. Gaussian noise of std ``ou_sigma`` (TD3's);
  ``oua`` -- OU annealed (eq. 3.2): the noise times ``f(t)``, linear 1 -> 0
  over ``explore_steps``;
  ``none`` -- the behaviour action as it is (SAC explores by sampling its own policy);
  ``gauss`` -- i.i.d. Gaussian noise ``N(0, gauss_sigma^2)`` added, clipped to
  ``[-1, 1]`` (TD3's, Fujimoto et al. 2018 sec. 6.1: sigma 0.1).
* both kinds: ``param`` -- parameter-space noise (``algorithms/param_noise.py``):
  the action of a perturbed copy of the network, which the training loop
  computes; the method passes it on as it is.

With ``random_warmup`` the warm-up steps (before the first gradient step) act
uniformly at random instead, whatever the method (:func:`uniform_action`): the
purely exploratory start of TD3 and SAC.

epsilon anneals linearly ``eps_start -> eps_end`` over ``explore_steps``
(thesis 3.3: e = episodes x steps per episode).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from sles_jax.declare import Derived, Field, nonneg, positive_or_auto, unit


class Method(NamedTuple):
    name: str
    discrete: bool  # for learners that act by an index (DQN/DDQN) or by a vector (DDPG, TD3, SAC)
    act: Callable  # (key, action, action_mask, noise, hp, t) -> action


class Exploration(NamedTuple):
    """The methods of one learner kind as one bundle (``hp.exploration`` indexes ``names``)."""

    names: tuple
    init: Any
    reset: Any
    act: Any


FIELDS = (
    Field("eps_start", 1.0, "epsilon at step 0", check=unit),
    Field("eps_end", 0.1, "epsilon after explore_steps", check=unit),
    Field("explore_steps", None, "annealing horizon ('auto' = episodes x steps)", type=int, dtype="float32",
          check=positive_or_auto, resolve=lambda cfg: cfg.episodes * cfg.steps_per_episode),
    Field("ou_theta", 0.15, "OU mean reversion theta (table 3.1)", check=nonneg),
    Field("ou_mu", 0.0, "OU mean mu"),
    Field("ou_sigma", 0.2, "OU volatility sigma", check=nonneg),
    Field("gauss_sigma", 0.1, "std of gauss exploration noise (TD3: 0.1)", check=nonneg),
    Field("random_warmup", False, "warm-up steps act uniformly at random (TD3's and SAC's start steps)"),
)
DERIVED = (  # a graph computes only the methods its agents use, and draws warm-up actions only if one takes them
    Derived("explorations", tuple, lambda configs: tuple(sorted({c.exploration for c in configs})), group=True),
    Derived("param_noise", bool, lambda configs: any(c.exploration == "param" for c in configs), group=True,
            default=False),
    Derived("warmup_random", bool, lambda configs: any(c.random_warmup and c.warmup_steps > 0 for c in configs),
            group=True),
)
EGC_COIN, EGC_UNIFORM, OU_NOISE = range(3)  # the streams of split(key, 3) every continuous step draws
GAUSS_STREAM = 0x6A55  # folded into the step's key for gauss noise


def linear_schedule(start, end, horizon, t):
    """Linear annealing from ``start`` at t = 0 to ``end`` at t = ``horizon``, then flat (3.3)."""
    frac = jnp.clip(t / jnp.maximum(horizon, 1), 0.0, 1.0)
    return start + frac * (end - start)


def epsilon(hp, t):
    """The epsilon of eqs. 2.20 and 3.1 at global step ``t``."""
    return linear_schedule(hp.eps_start, hp.eps_end, hp.explore_steps, t)


def annealing(hp, t):
    """``f(t)`` of eq. 3.2: 1 at t = 0, linearly down to 0 at ``explore_steps``."""
    return linear_schedule(1.0, 0.0, hp.explore_steps, t)


def ou_step(x, key, theta, mu, sigma):
    """One Euler-Maruyama step (dt = 1) of ``dX = theta (mu - X) dt + sigma dW`` (eq. 2.21)."""
    return x + theta * (mu - x) + sigma * jax.random.normal(key, jnp.shape(x))


def random_action(key, action_mask):
    """A uniform draw among the valid discrete actions."""
    return jax.random.categorical(key, jnp.where(action_mask, 0.0, -jnp.inf))


def eg(key, action, action_mask, noise, hp, t):
    """epsilon-greedy (eq. 2.20): a random valid action with probability epsilon."""
    k_coin, k_action = jax.random.split(key)
    explore = jax.random.uniform(k_coin) < epsilon(hp, t)
    return jnp.where(explore, random_action(k_action, action_mask), action)


def egc(key, action, action_mask, noise, hp, t):
    """epsilon-greedy continuous (eq. 3.1): every dimension uniform in [-1, 1] with probability epsilon."""
    keys = jax.random.split(key, 3)  # the third drives the OU process
    uniform = jax.random.uniform(keys[EGC_UNIFORM], action.shape, minval=-1.0, maxval=1.0)
    return jnp.where(jax.random.uniform(keys[EGC_COIN]) < epsilon(hp, t), uniform, action)


def ou(key, action, action_mask, noise, hp, t):
    return jnp.clip(action + noise, -1.0, 1.0)


def oua(key, action, action_mask, noise, hp, t):
    return jnp.clip(action + noise * annealing(hp, t), -1.0, 1.0)


def none(key, action, action_mask, noise, hp, t):
    return action


def gauss(key, action, action_mask, noise, hp, t):
    noise = hp.gauss_sigma * jax.random.normal(jax.random.fold_in(key, GAUSS_STREAM), action.shape)
    return jnp.clip(action + noise, -1.0, 1.0)


def uniform_action(key, action, action_mask):
    """A uniform draw from the learner's action space: a valid index, or ``U[-1, 1]^d``."""
    if jnp.issubdtype(action.dtype, jnp.integer):
        return random_action(key, action_mask).astype(action.dtype)
    return jax.random.uniform(key, action.shape, minval=-1.0, maxval=1.0)


METHODS = (
    Method("eg", True, eg),
    Method("none", True, none),  # a learner that samples its own actions (PPO, A2C)
    Method("egc", False, egc),
    Method("ou", False, ou),
    Method("oua", False, oua),
    Method("none", False, none),
    Method("gauss", False, gauss),
    Method("param", True, none),  # parameter-space noise: the perturbed network's action (algorithms/param_noise.py)
    Method("param", False, none),
)


def _kind(discrete: bool, used: tuple | None) -> Exploration:
    """The methods of one learner kind; the graph computes only ``used`` ones (None: all of the kind)."""
    methods = [m for m in METHODS if m.discrete == discrete]
    names = tuple(m.name for m in methods)
    run = [(names.index(m.name), m.act) for m in methods if used is None or m.name in used]

    def act(noise, key, action, action_mask, hp, t):
        if not discrete:  # one OU process per agent, advanced every step (the stream egc leaves it)
            noise = ou_step(noise, jax.random.split(key, 3)[OU_NOISE], hp.ou_theta, hp.ou_mu, hp.ou_sigma)
        outs = [f(key, action, action_mask, noise, hp, t) for _, f in run]
        if len(outs) == 1:
            return outs[0], noise
        return jnp.select([hp.exploration == i for i, _ in run[:-1]], outs[:-1], outs[-1]), noise

    if discrete:
        return Exploration(names, lambda size: (), lambda state: state, act)
    return Exploration(names, lambda size: jnp.zeros((size,), jnp.float32), jnp.zeros_like, act)


EPSILON_GREEDY = _kind(True, None)
CONTINUOUS_NOISE = _kind(False, None)


def for_learner(discrete: bool, used: tuple | None = None) -> Exploration:
    """The exploration bundle of a learner kind, computing the ``used`` methods (a graph's
    ``static.explorations``; None: every method of the kind)."""
    return _kind(discrete, None if used is None else tuple(used))
