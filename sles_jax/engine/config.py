"""Run configuration: one flat, validated ``Config`` per agent, split into
``Static`` (decides the compiled graph) and ``HParams`` (vmapped data).

A run is the thesis's 4-tuple ``(M, E, RM, RF)`` (eq. 3.3) plus schedule and
hyperparameters.  Every field is marked ``static`` (it fixes array shapes or
the program) or ``dynamic`` (an array per agent, so agents that differ in it
share one graph).  ``None`` means *auto* and is resolved per graph:
``max_batch`` = the largest ``batch_size``, ``n_max`` = the largest ``n``,
``explore_steps`` = episodes x steps per episode (thesis 3.3), ``exploration``
= ``eg`` for DQN/DDQN and ``egc`` for DDPG (thesis 3.4.2).
"""
from __future__ import annotations

import dataclasses
import difflib
import typing
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

import envs_mjx
from algorithms import exploration as exploration_lib

ALGORITHMS = {"dqn": "dqn", "ddqn": "dqn", "ddpg": "ddpg"}  # algorithm -> learner family (static)
DISCRETE_FAMILIES = ("dqn",)
REPLAYS = ("expr", "pprop", "prank")  # the memory; indices as in algorithms/replay/prioritized.py
HINDSIGHT = ("none", "goal", "her", "hergd")  # goal relabelling; indices as in algorithms/replay/hindsight.py


def explorations(algorithm: str) -> tuple:
    """The exploration methods an algorithm's family can use (its learner acts discretely or not)."""
    return exploration_lib.for_learner(ALGORITHMS.get(algorithm) in DISCRETE_FAMILIES).names


class ConfigError(ValueError):
    """Bad user input; the CLI prints it as one line and exits with status 2."""


def _field(default, kind: str, help: str, check=None):
    return field(default=default, metadata={"kind": kind, "help": help, "check": check})


def _positive(v):
    return None if v >= 1 else "must be >= 1"


def _nonneg(v):
    return None if v >= 0 else "must be >= 0"


def _unit(v):
    return None if 0.0 <= v <= 1.0 else "must be in [0, 1]"


def _auto_positive(v):
    return None if v is None or v >= 1 else "must be >= 1 or 'auto'"


@dataclass(frozen=True)
class Config:
    """Everything one agent's run needs.  ``--set key=value`` overrides any field."""

    # -- the method RL = (M, E, RM, RF), thesis eq. 3.3 --
    env: str = _field("bitflip", "static", f"environment: {', '.join(envs_mjx.ENVS)}")
    algorithm: str = _field("ddqn", "static*", "M: dqn | ddqn | ddpg (DQN/DDQN share a graph: double is data)")
    exploration: typing.Optional[str] = _field(None, "dynamic", "E: eg (DQN/DDQN); egc | ou | oua (DDPG)")
    replay: str = _field("expr", "dynamic", "RM memory: expr | pprop | prank (a sum tree if any agent prioritizes)")
    hindsight: str = _field("none", "dynamic", "RM relabelling: none | goal (goal input only) | her | hergd")
    reward: str = _field("shaped", "dynamic", "RF: a reward function of the environment")
    # -- schedule --
    episodes: int = _field(50, "static", "training episodes", _positive)
    steps_per_episode: int = _field(200, "static", "environment steps per episode", _positive)
    eval_every: int = _field(1, "static", "greedy evaluation after every k-th episode", _positive)
    eval_episodes: int = _field(1, "static", "greedy episodes per evaluation", _positive)
    warmup_steps: int = _field(128, "static", "environment steps before the first gradient step", _nonneg)
    train_every: int = _field(1, "static", "environment steps per gradient step (thesis: 1; HER paper: 20)",
                              _positive)
    chunk_episodes: int = _field(1, "static", "episodes per compiled chunk call (must divide episodes)",
                                 _positive)
    # -- shapes --
    hidden: tuple = _field((64, 128), "static", "hidden layer sizes, e.g. 64,128 (table 3.1)")
    discrete_actions: int = _field(21, "static", "DQN/DDQN outputs on a continuous env (3.4.3: 21 torques)")
    capacity: int = _field(500_000, "static", "replay capacity (never more slots than steps)", _positive)
    max_batch: typing.Optional[int] = _field(None, "static", "slots sampled per step ('auto' = largest batch)",
                                             _auto_positive)
    n_max: typing.Optional[int] = _field(None, "static", "bit-flip padding length ('auto' = largest n)",
                                         _auto_positive)
    # -- dynamic hyperparameters --
    seed: int = _field(0, "dynamic", "random seed (grids add 0..seeds-1)", _nonneg)
    lr: float = _field(1e-3, "dynamic", "Adam learning rate (DQN/DDQN)", _nonneg)
    actor_lr: float = _field(1e-3, "dynamic", "DDPG actor learning rate", _nonneg)
    critic_lr: float = _field(1e-3, "dynamic", "DDPG critic learning rate", _nonneg)
    l2: float = _field(0.0, "dynamic", "L2 weight decay on the DDPG critic's kernels", _nonneg)
    gamma: float = _field(0.98, "dynamic", "discount factor", _unit)
    tau: float = _field(1e-3, "dynamic", "soft target update factor (DDQN, DDPG)", _unit)
    batch_size: int = _field(64, "dynamic", "minibatch size (masked inside max_batch)", _positive)
    eps_start: float = _field(1.0, "dynamic", "epsilon at step 0", _unit)
    eps_end: float = _field(0.1, "dynamic", "epsilon after explore_steps", _unit)
    explore_steps: typing.Optional[int] = _field(None, "dynamic",
                                                 "annealing horizon ('auto' = episodes x steps)", _auto_positive)
    per_alpha: float = _field(0.6, "dynamic", "PPROP/PRANK prioritization exponent alpha (table 3.1)", _nonneg)
    per_beta0: float = _field(0.4, "dynamic", "importance-sampling beta at the start (annealed to 1)", _unit)
    her_k: int = _field(4, "dynamic", "HER: relabelled goals per real one (strategy future, table 3.1)", _nonneg)
    input_scale: float = _field(1.0, "dynamic", "network input x -> input_scale * x + input_shift (bits as +-1: 2, -1)")
    input_shift: float = _field(0.0, "dynamic", "see input_scale")
    ou_theta: float = _field(0.15, "dynamic", "OU mean reversion theta (table 3.1)", _nonneg)
    ou_mu: float = _field(0.0, "dynamic", "OU mean mu")
    ou_sigma: float = _field(0.2, "dynamic", "OU volatility sigma", _nonneg)
    max_torque: float = _field(1.0, "dynamic", "pendulum torque limit, N*m (thesis 1.0, Gymnasium 2.0)",
                               lambda v: None if v > 0 else "must be > 0")
    n: int = _field(8, "dynamic", "bit-flip vector length", _positive)
    target_seed: int = _field(0, "dynamic", "bit-flip target table seed", _nonneg)
    random_goal: bool = _field(False, "dynamic", "bit-flip: random start and goal each episode (HER paper setting)")
    rover_agent: str = _field("simple", "static", "rover: simple (round, 4 range finders) | real (two offset wheels)")
    rover_backend: str = _field("kinematic", "static", "rover physics: kinematic (planar, fast) | mjx (MuJoCo MJX)")
    rover_substeps: int = _field(5, "static", "rover physics steps per 0.1 s control step", _positive)
    rover_slip: float = _field(0.8, "dynamic", "kinematic real rover: share of the turn lost to wheel slip", _unit)
    # -- rover docking (issue 16) --
    rover_curriculum: float = _field(0.0, "dynamic", "rover: share of training episodes that start between docked "
                                     "and a thesis start (0 = the thesis's resets; tests always use those)", _unit)

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


FIELDS = {f.name: f for f in dataclasses.fields(Config)}
_TYPES = typing.get_type_hints(Config)
STATIC_FIELDS = tuple(n for n, f in FIELDS.items() if f.metadata["kind"].startswith("static"))


def describe_fields() -> str:
    """A table of every config field, its kind, default and meaning (for ``--help``)."""
    rows = []
    for name, f in FIELDS.items():
        default = f.default if f.default is not None else "auto"
        if isinstance(default, tuple):
            default = ",".join(map(str, default))
        rows.append(f"  {name:<18} {f.metadata['kind']:<8} {str(default):<10} {f.metadata['help']}")
    return "\n".join(rows)


def _type_name(tp) -> str:
    if tp is tuple:
        return "a comma-separated list of integers"
    base = [a for a in typing.get_args(tp) if a is not type(None)] or [tp]
    name = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}[base[0]]
    return name + (" or 'auto'" if type(None) in typing.get_args(tp) else "")


def coerce(key: str, value):
    """``value`` (a CLI string or a Python object) as the type of field ``key``."""
    if key not in FIELDS:
        near = difflib.get_close_matches(key, FIELDS, n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        raise ConfigError(f"unknown config key '{key}'{hint}; see --help for the list of keys")
    tp = _TYPES[key]
    optional = type(None) in typing.get_args(tp)
    base = next((a for a in typing.get_args(tp) if a is not type(None)), tp)
    bad = ConfigError(f"invalid value {value!r} for {key}: expected {_type_name(tp)}")
    if optional and (value is None or (isinstance(value, str) and value.lower() in ("auto", "none"))):
        return None
    try:
        if base is tuple:
            items = value.split(",") if isinstance(value, str) else list(value)
            out = tuple(int(str(v).strip()) for v in items)
            if not out:
                raise ValueError
            return out
        if base is bool:
            if isinstance(value, str) and value.strip().lower() in ("true", "false", "1", "0"):
                return value.strip().lower() in ("true", "1")
            if isinstance(value, (bool, np.bool_)):
                return bool(value)
            raise ValueError
        if base is int:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            return int(value) if not isinstance(value, str) else int(value.strip())
        if base is float:
            if isinstance(value, bool):
                raise ValueError
            out = float(value)
            if not np.isfinite(out):
                raise ValueError
            return out
        if not isinstance(value, str):
            raise ValueError
        return value
    except (TypeError, ValueError):
        raise bad from None


def parse_set(item: str) -> tuple[str, object]:
    """``'key=value'`` from ``--set`` as a typed pair."""
    if "=" not in item:
        raise ConfigError(f"--set expects key=value, got {item!r}")
    key, value = item.split("=", 1)
    key = key.strip()
    return key, coerce(key, value)


def validate(cfg: Config) -> None:
    """Raise ``ConfigError`` naming the first out-of-range value and what is allowed."""

    def choice(key, allowed):
        if getattr(cfg, key) not in allowed:
            raise ConfigError(f"invalid {key} {getattr(cfg, key)!r}: allowed are {', '.join(allowed)}")

    choice("env", envs_mjx.ENVS)
    choice("algorithm", tuple(ALGORITHMS))
    if cfg.exploration is not None and cfg.exploration not in explorations(cfg.algorithm):
        raise ConfigError(f"invalid exploration {cfg.exploration!r} for {cfg.algorithm}: allowed are "
                          f"{', '.join(explorations(cfg.algorithm))}")
    choice("replay", REPLAYS)
    choice("hindsight", HINDSIGHT)
    choice("rover_agent", ("simple", "real"))
    choice("rover_backend", ("kinematic", "mjx"))
    choice("reward", tuple(envs_mjx.get(cfg.env).REWARDS))
    for name, f in FIELDS.items():
        check = f.metadata["check"]
        if check is not None and (msg := check(getattr(cfg, name))):
            raise ConfigError(f"invalid {name} {getattr(cfg, name)!r}: {msg}")
    if any(h < 1 for h in cfg.hidden):
        raise ConfigError(f"invalid hidden {cfg.hidden!r}: every layer needs >= 1 unit")
    if cfg.algorithm == "ddpg" and len(cfg.hidden) < 2:
        raise ConfigError(f"invalid hidden {cfg.hidden!r} for ddpg: needs >= 2 layers (the action joins the 2nd)")
    if cfg.env == "rover" and ALGORITHMS[cfg.algorithm] in DISCRETE_FAMILIES:
        raise ConfigError(f"invalid algorithm {cfg.algorithm!r} for the rover: its two actuators need ddpg")
    if cfg.discrete_actions < 2:
        raise ConfigError(f"invalid discrete_actions {cfg.discrete_actions}: must be >= 2")
    if cfg.batch_size > cfg.capacity:
        raise ConfigError(f"invalid batch_size {cfg.batch_size}: must be <= capacity ({cfg.capacity})")
    if cfg.max_batch is not None and cfg.batch_size > cfg.max_batch:
        raise ConfigError(f"invalid batch_size {cfg.batch_size}: must be <= max_batch ({cfg.max_batch})")
    if cfg.n_max is not None and cfg.n > cfg.n_max:
        raise ConfigError(f"invalid n {cfg.n}: must be <= n_max ({cfg.n_max})")
    if cfg.eval_every > cfg.episodes:
        raise ConfigError(f"invalid eval_every {cfg.eval_every}: must be <= episodes ({cfg.episodes})")
    if cfg.episodes % cfg.chunk_episodes:
        raise ConfigError(f"invalid chunk_episodes {cfg.chunk_episodes}: must divide episodes ({cfg.episodes})")


@dataclass(frozen=True)
class Static:
    """The shape-fixing part of a config: one compiled graph per distinct value."""

    env: str
    family: str
    episodes: int
    steps_per_episode: int
    eval_every: int
    eval_episodes: int
    warmup_steps: int
    chunk_episodes: int
    hidden: tuple
    discrete_actions: int
    slots: int  # replay slots actually allocated: min(capacity, episodes x steps)
    max_batch: int
    n_max: int
    rover_agent: str = "simple"
    rover_backend: str = "kinematic"
    rover_substeps: int = 5
    train_every: int = 1
    prioritized: bool = False  # a sum-tree memory (some agent uses PPROP or PRANK)
    goal_input: bool = False  # networks see obs || goal (some agent uses goal, HER or HERGD)

    @property
    def discrete(self) -> bool:
        """Whether the learner acts discretely (DQN/DDQN) or continuously (DDPG)."""
        return self.family in DISCRETE_FAMILIES

    @property
    def total_steps(self) -> int:
        return self.episodes * self.steps_per_episode

    @property
    def num_evals(self) -> int:
        return self.episodes // self.eval_every

    @property
    def num_chunks(self) -> int:
        return self.episodes // self.chunk_episodes


def group_key(cfg: Config) -> tuple:
    """Configs with equal keys share a graph (``algorithm`` counts through its family)."""
    return tuple(ALGORITHMS[cfg.algorithm] if k == "algorithm" else getattr(cfg, k) for k in STATIC_FIELDS)


def resolve_agent(cfg: Config) -> Config:
    """Fill the per-agent 'auto' fields: the annealing horizon and the exploration method."""
    return cfg.replace(explore_steps=cfg.explore_steps or cfg.episodes * cfg.steps_per_episode,
                       exploration=cfg.exploration or explorations(cfg.algorithm)[0])


def resolve_group(configs: list[Config]) -> tuple[Static, list[Config]]:
    """Fill the 'auto' fields of configs that share a graph; return its ``Static`` and the resolved configs."""
    first = configs[0]
    max_batch = first.max_batch or max(c.batch_size for c in configs)
    n_max = first.n_max or max(c.n for c in configs)
    resolved = [resolve_agent(c).replace(max_batch=max_batch, n_max=n_max) for c in configs]
    for c in resolved:
        validate(c)
    static = Static(
        env=first.env, family=ALGORITHMS[first.algorithm], episodes=first.episodes, steps_per_episode=first.steps_per_episode,
        eval_every=first.eval_every, eval_episodes=first.eval_episodes, warmup_steps=first.warmup_steps,
        train_every=first.train_every, chunk_episodes=first.chunk_episodes, hidden=tuple(first.hidden),
        discrete_actions=first.discrete_actions,
        slots=min(first.capacity, first.episodes * first.steps_per_episode),
        max_batch=max_batch, n_max=n_max, rover_agent=first.rover_agent, rover_backend=first.rover_backend,
        rover_substeps=first.rover_substeps, prioritized=any(c.replay != "expr" for c in configs),
        goal_input=any(c.hindsight != "none" for c in configs))
    return static, resolved


def group_configs(configs: list[Config]) -> list[tuple[Static, list[int], list[Config]]]:
    """Split agents into graphs: ``[(static, agent_indices, resolved_configs), ...]`` in first-seen order."""
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(group_key(c), []).append(i)
    out = []
    for indices in groups.values():
        static, resolved = resolve_group([configs[i] for i in indices])
        out.append((static, indices, resolved))
    return out


class HParams(NamedTuple):
    """The dynamic part of a config as arrays (one row per agent once stacked)."""

    seed: np.ndarray  # uint32
    lr: np.ndarray
    actor_lr: np.ndarray
    critic_lr: np.ndarray
    l2: np.ndarray
    gamma: np.ndarray
    tau: np.ndarray
    double: np.ndarray  # 1.0 for DDQN, 0.0 for DQN
    batch_size: np.ndarray  # int32
    exploration: np.ndarray  # int32 index into the learner kind's exploration names
    eps_start: np.ndarray
    eps_end: np.ndarray
    explore_steps: np.ndarray
    replay: np.ndarray  # int32 index into REPLAYS
    hindsight: np.ndarray  # int32 index into HINDSIGHT
    per_alpha: np.ndarray  # 0 for EXPR agents: EXPR is PPROP with alpha 0
    per_beta0: np.ndarray
    her_k: np.ndarray
    input_scale: np.ndarray
    input_shift: np.ndarray
    ou_theta: np.ndarray
    ou_mu: np.ndarray
    ou_sigma: np.ndarray
    reward: np.ndarray  # int32 index into the environment's REWARDS
    n: np.ndarray  # int32
    target_seed: np.ndarray  # uint32
    random_goal: np.ndarray  # bool
    rover_slip: np.ndarray
    max_torque: np.ndarray
    rover_curriculum: np.ndarray


def hparams(cfg: Config) -> HParams:
    """One config's dynamic values as typed scalars."""
    cfg = resolve_agent(cfg)
    f32 = np.float32
    return HParams(
        seed=np.uint32(cfg.seed), lr=f32(cfg.lr), actor_lr=f32(cfg.actor_lr), critic_lr=f32(cfg.critic_lr),
        l2=f32(cfg.l2), gamma=f32(cfg.gamma), tau=f32(cfg.tau), double=f32(cfg.algorithm == "ddqn"),
        batch_size=np.int32(cfg.batch_size),
        exploration=np.int32(explorations(cfg.algorithm).index(cfg.exploration)),
        eps_start=f32(cfg.eps_start), eps_end=f32(cfg.eps_end), explore_steps=f32(cfg.explore_steps),
        replay=np.int32(REPLAYS.index(cfg.replay)), hindsight=np.int32(HINDSIGHT.index(cfg.hindsight)),
        per_alpha=f32(0.0 if cfg.replay == "expr" else cfg.per_alpha), per_beta0=f32(cfg.per_beta0),
        her_k=f32(cfg.her_k), input_scale=f32(cfg.input_scale), input_shift=f32(cfg.input_shift),
        ou_theta=f32(cfg.ou_theta), ou_mu=f32(cfg.ou_mu), ou_sigma=f32(cfg.ou_sigma),
        reward=np.int32(list(envs_mjx.get(cfg.env).REWARDS).index(cfg.reward)),
        n=np.int32(cfg.n), target_seed=np.uint32(cfg.target_seed),
        random_goal=np.bool_(cfg.random_goal), rover_slip=f32(cfg.rover_slip), max_torque=f32(cfg.max_torque),
        rover_curriculum=f32(cfg.rover_curriculum))


def stack_hparams(configs: list[Config]) -> HParams:
    rows = [hparams(c) for c in configs]
    return HParams(*(np.stack(col) for col in zip(*rows)))
