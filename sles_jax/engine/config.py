"""Run configuration, built from the components' own declarations (``sles_jax.declare``).

A run is the thesis's 4-tuple ``(M, E, RM, RF)`` (eq. 3.3) plus schedule and
hyperparameters.  The engine declares the selectors of that tuple and the
schedule (:data:`CORE`); every registered component -- learners
(``algorithms.LEARNERS``), exploration, replay memories, environments
(``envs_mjx.ENVS``) -- declares its own fields next to the code that reads
them.  From those declarations this module builds, once:

* ``Config``: one flat, frozen dataclass per agent (``--set key=value`` sets any field);
* ``Static``: the shape-fixing part of a graph (static fields, 'auto' ones
  resolved over the graph's agents, and per-graph derived values);
* ``HParams``: the dynamic part as one array entry per agent (vmapped);

and validation, type coercion and the ``--help`` table.  ``None`` means
*auto*, resolved per agent (``explore_steps`` = episodes x steps, thesis 3.3)
or per graph (``max_batch`` = the largest ``batch_size``, ``n_max`` = the
largest ``n``).

Per-learner defaults: a learner module may declare ``DEFAULTS`` for fields
every learner shares (TD3 and SAC take their papers' ``tau``, learning rates,
exploration, warm-up, ...; DDPG and DQN keep the thesis's table 3.1, the
fields' own defaults).  A config that leaves such a field unset (or sets it to
``auto``) takes its learner's value as it is built, so ``Config(algorithm="td3").tau``
is TD3's and a run's ``config.json`` records the value it ran with.  A run
directory written before a field existed reads back with the field's own
(declared) default, the behaviour it ran with (:func:`from_record`).
"""
from __future__ import annotations

import dataclasses
import difflib
import importlib
import sys
from typing import NamedTuple

import numpy as np

import algorithms
import envs_mjx
from algorithms import actions, actor_critic, demonstrations, exploration, learner, networks, param_noise
from algorithms import replay as replay_lib
from algorithms.replay import adaptive, hindsight, nstep
from sles_jax.declare import Derived, Field, nonneg, positive
from sles_jax.engine import compose, presets


class ConfigError(ValueError):
    """Bad user input; the CLI prints it as one line and exits with status 2."""


def _family(cfg):
    return algorithms.get(algorithms.family_of(cfg.algorithm))


def explorations(cfg) -> tuple:
    """The exploration methods an agent's learner can use (it acts discretely or not)."""
    return exploration.for_learner(compose.acts_discretely(_family(cfg), cfg.env)).names


CORE = (  # the method RL = (M, E, RM, RF), thesis eq. 3.3, and the schedule
    Field("env", "bitflip", f"environment: {', '.join(envs_mjx.ENVS)}, or another library's: "
          f"{', '.join(a + ':NAME' for a in envs_mjx.ADAPTERS)} (e.g. gymnax:CartPole-v1)", static=True,
          check=envs_mjx.known),
    Field("algorithm", "ddqn", "M: " + " | ".join(algorithms.algorithm_names())
          + " (one graph per learner family; DQN/DDQN share one, double is data)", dtype=None,
          choices=lambda cfg: algorithms.algorithm_names()),
    Field("exploration", None, "E: eg (DQN/DDQN); egc | ou | oua | gauss | none (actor-critic); param (both: "
          "parameter-space noise); 'auto': the "
          "learner's", type=str, dtype=np.int32, choices=explorations,
          data=lambda cfg: explorations(cfg).index(cfg.exploration), resolve=lambda cfg: explorations(cfg)[0]),
    Field("replay", "expr", "RM memory: " + " | ".join(replay_lib.names())
          + " (a sum tree if any agent prioritizes)", dtype=None, choices=lambda cfg: replay_lib.names()),
    Field("hindsight", "none", "RM relabelling: none | goal (goal input only) | her | hergd", dtype=np.int32,
          choices=lambda cfg: hindsight.MODES, data=lambda cfg: hindsight.MODES.index(cfg.hindsight)),
    Field("reward", "shaped", "RF: a reward function of the environment", dtype=np.int32,
          choices=lambda cfg: tuple(envs_mjx.get(cfg.env).REWARDS),
          data=lambda cfg: list(envs_mjx.get(cfg.env).REWARDS).index(cfg.reward)),
    Field("preset", "auto", "tuned settings of the agent's (env, learner) under the grid's (engine/presets.py, "
          "--list presets): auto (its own, if any) | none (the raw defaults) | a preset's name", dtype=None,
          choices=lambda cfg: presets.CHOICES),
    Field("episodes", 50, "training episodes", static=True, check=positive),
    Field("steps_per_episode", 200, "environment steps per episode", static=True, check=positive),
    Field("eval_every", 1, "greedy evaluation after every k-th episode", static=True, check=positive),
    Field("eval_episodes", 1, "greedy episodes per evaluation", static=True, check=positive),
    Field("keep_best", False, "the run's policy is the one of its best evaluation (the first with the highest "
          "mean test return), not its last: a policy chosen on its tests, as SB3's EvalCallback keeps best_model"),
    Field("warmup_steps", 128, "environment steps before the first gradient step", static=True, check=nonneg),
    Field("train_every", 1, "environment steps per gradient step (thesis: 1; HER paper: 20)", static=True,
          check=positive),
    Field("actors", 1, "environments each agent steps at once, all into its one replay memory (parallel actors: "
          "the thesis's A3C-style future work)", static=True, check=positive),
    Field("updates_per_step", 1, "gradient steps per learning step of the actors together (the replay ratio)",
          check=positive),
    Field("pipeline", 0, "0: an agent's whole step on one device; K >= 1: its actors on one device and its learner "
          "on another, concurrently, exchanging the transitions and the parameters every K steps (off-policy "
          "learners; the learner's minibatches miss the newest K steps, the actors act on parameters up to K "
          "learning steps old)", static=True, check=nonneg),
    Field("actor_noise_alpha", 0.0, "Ape-X's exploration ladder over the actors: actor i's epsilon and noise "
          "times 0.4^(alpha i / (actors - 1)) (Ape-X: 7; 0: all actors alike)", check=nonneg),
    Field("chunk_episodes", 1, "episodes per compiled chunk call (must divide episodes)", static=True,
          check=positive),
    Field("seed", 0, "random seed (grids add 0..seeds-1)", dtype=np.uint32, check=nonneg),
)
FAMILY = Derived("family", str, lambda configs: algorithms.family_of(configs[0].algorithm), group=True)
MAX_UPDATES = Derived("max_updates", int, lambda configs: max(c.updates_per_step for c in configs), group=True,
                      default=1)
KEEPS_BEST = Derived("keeps_best", bool, lambda configs: any(c.keep_best for c in configs), group=True)
LADDER = Derived("noise_ladder", bool, lambda configs: any(c.actor_noise_alpha > 0 and c.actors > 1
                                                              for c in configs), group=True)


def check(cfg):
    if cfg.eval_every > cfg.episodes:
        return f"invalid eval_every {cfg.eval_every}: must be <= episodes ({cfg.episodes})"
    if cfg.episodes % cfg.chunk_episodes:
        return f"invalid chunk_episodes {cfg.chunk_episodes}: must divide episodes ({cfg.episodes})"
    if cfg.pipeline:
        if getattr(algorithms.get(algorithms.family_of(cfg.algorithm)), "ROLLOUT", False):
            return (f"invalid pipeline {cfg.pipeline}: {cfg.algorithm} learns on-policy; "
                    "pipeline takes off-policy learners")
        if cfg.exploration == "param":
            return (f"invalid pipeline {cfg.pipeline}: parameter noise adapts on the learner's memory; "
                    "choose another exploration")
        if cfg.steps_per_episode % cfg.pipeline:
            return f"invalid pipeline {cfg.pipeline}: must divide steps_per_episode ({cfg.steps_per_episode})"
        if cfg.warmup_steps < cfg.pipeline:  # else the first learning steps would sample an empty memory
            return (f"invalid pipeline {cfg.pipeline}: the learner's memory lags K steps, so warmup_steps "
                    f"({cfg.warmup_steps}) must be >= K")
    return None


def components() -> list[tuple[str, object]]:
    """``(where, module)`` of everything that declares fields, in ``--help`` order."""
    out = [("engine", sys.modules[__name__]), ("learners", learner), ("actor-critic learners", actor_critic),
           ("networks", networks), ("actions", actions)]
    out += [(f"learner {m.__name__.split('.')[-1]}", m) for m in algorithms.learners()]
    out += [("exploration", exploration), ("parameter noise", param_noise)]
    out += [(f"replay {name}", replay_lib.structure(name)) for name in replay_lib.STRUCTURES]
    out += [("adaptive replay", adaptive), ("hindsight", hindsight), ("n-step returns", nstep),
            ("demonstrations", demonstrations)]
    out += [(f"env {name}", envs_mjx.get(name)) for name in envs_mjx.ENVS]
    out += [(f"env {name}", importlib.import_module(f"envs_mjx.{module}")) for name, module in envs_mjx.ADAPTERS.items()]
    return out


def _declared():
    """Every field once (components may share a declaration), every derived value, every check."""
    fields, owner, derived, checks = {}, {}, [FAMILY, MAX_UPDATES, LADDER, KEEPS_BEST], []
    for where, module in components():
        for f in CORE if module.__name__ == __name__ else getattr(module, "FIELDS", ()):
            if f.name in fields and fields[f.name] != f:
                raise TypeError(f"config field {f.name!r} is declared differently by {owner[f.name]} and {where}")
            fields.setdefault(f.name, f)
            owner.setdefault(f.name, where)
        derived += [d for d in getattr(module, "DERIVED", ()) if d not in derived]
        if hasattr(module, "check"):
            checks.append((where, module))
    return fields, owner, derived, checks


def _learner_defaults(fields: dict) -> dict:
    """field -> {learner family: its default}, for every field some learner declares in ``DEFAULTS``."""
    out: dict = {}
    for m in algorithms.learners():
        family = m.__name__.split(".")[-1]
        for name, value in getattr(m, "DEFAULTS", {}).items():
            if name not in fields:
                raise TypeError(f"learner {family} declares a default for {name!r}, which is no config field")
            out.setdefault(name, {})[family] = coerce_declared(fields[name], value)
    return out


def coerce_declared(f: Field, value):
    return tuple(value) if f.value_type is tuple else f.value_type(value)


def _per_learner(fields: dict, defaults: dict) -> dict:
    """``fields`` with every field a learner has a default for made 'auto' (``--set tau=auto``): resolved, as a
    ``Config`` is built, from the agent's learner, else the field's own default (else its own resolution, as
    ``exploration``'s first method of the kind)."""
    out = dict(fields)
    for name, by_family in defaults.items():
        f = fields[name]

        def resolve(cfg, name=name, by_family=by_family, own=f.default, own_resolve=f.resolve):
            value = by_family.get(algorithms.family_of(cfg.algorithm), own)
            return own_resolve(cfg) if value is None and own_resolve else value

        out[name] = dataclasses.replace(f, default=None, type=f.value_type, resolve=resolve)
    return out


DECLARED, OWNER, DERIVED, _CHECKS = _declared()  # each field as its component declares it
LEARNER_DEFAULTS = _learner_defaults(DECLARED)
FIELDS = _per_learner(DECLARED, LEARNER_DEFAULTS)
STATIC_FIELDS = tuple(n for n, f in FIELDS.items() if f.static)


def _replace(self, **changes):
    """A copy with ``changes``.  The fields this config took from its learner's defaults take them again, from
    the new learner's where ``algorithm`` changes; values given explicitly stay as they are."""
    again = {name: None for name in self.from_learner if name not in changes}
    return dataclasses.replace(self, **again, **changes)


def _take_learner_defaults(self):
    """Fill the fields left unset (None) that the agent's learner has a default for (``from_learner``)."""
    filled = []
    if self.algorithm in algorithms.algorithm_names():  # else validate() names the bad algorithm
        for name in LEARNER_DEFAULTS:
            if getattr(self, name) is None:
                object.__setattr__(self, name, FIELDS[name].resolve(self))
                filled.append(name)
    object.__setattr__(self, "from_learner", frozenset(filled))


def _to_dict(self) -> dict:
    return {f: (list(v) if isinstance(v := getattr(self, f), tuple) else v) for f in FIELDS}


Config = dataclasses.make_dataclass(
    "Config", [(n, object, dataclasses.field(default=f.default)) for n, f in FIELDS.items()], frozen=True,
    namespace={"replace": _replace, "to_dict": _to_dict, "__post_init__": _take_learner_defaults,
               "__doc__": "Everything one agent's run needs; ``--set key=value`` overrides any field (unset "
                          "ones take the learner's default where it declares one)."})
Config.__module__ = __name__


class _StaticProperties:
    @property
    def learner(self):
        """The learner module of this graph (``algorithms/<family>.py``)."""
        return algorithms.get(self.family)

    @property
    def discrete(self) -> bool:
        """Whether the learner acts discretely (DQN/DDQN; PPO on a discrete env) or continuously (DDPG, ...)."""
        return compose.acts_discretely(self.learner, self.env)

    @property
    def on_policy(self) -> bool:
        """Whether the learner learns from its own rollouts (PPO, A2C) instead of a replay memory."""
        return getattr(self.learner, "ROLLOUT", False)

    @property
    def memory_slots(self) -> int:
        """Transitions the agent's memory holds: a rollout's (``rollout_steps`` x actors) or the replay's."""
        return self.rollout_steps * self.actors if self.on_policy else self.slots

    @property
    def total_steps(self) -> int:
        return self.episodes * self.steps_per_episode

    @property
    def num_evals(self) -> int:
        return self.episodes // self.eval_every

    @property
    def num_chunks(self) -> int:
        return self.episodes // self.chunk_episodes


_GROUP_DERIVED = [d for d in DERIVED if d.group]
# Defaults let a run directory written before a field existed still load (``Static(**saved)``): the
# field's own declared default, the behaviour before it existed.
Static = dataclasses.make_dataclass(
    "Static", [(n, object, dataclasses.field(default=DECLARED[n].default)) for n in STATIC_FIELDS]
    + [(d.name, object, dataclasses.field(default=d.default if d.default is not None else
                                          False if d.dtype is bool else None)) for d in _GROUP_DERIVED],
    bases=(_StaticProperties,), frozen=True,
    namespace={"__doc__": "The shape-fixing part of a config: one compiled graph per distinct value."})
Static.__module__ = __name__

_AGENT_DATA = [(n, f.array_dtype) for n, f in FIELDS.items() if f.array_dtype is not None]
_AGENT_DATA += [(d.name, np.dtype(d.dtype)) for d in DERIVED if not d.group]
HParams = NamedTuple("HParams", [(n, np.ndarray) for n, _ in _AGENT_DATA])
HParams.__doc__ = "The dynamic part of a config as arrays (one row per agent once stacked)."
HParams.__module__ = __name__


def show(value) -> str:
    """A config value as ``--set`` takes it."""
    return "auto" if value is None else ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def describe_fields() -> str:
    """A table of every config field, where it is declared, its kind, default and meaning (for ``--help``);
    a field some learners set otherwise names their defaults."""
    rows = []
    for name, f in DECLARED.items():
        kind = "static" if f.static else "dynamic"
        others = "; ".join(f"{family} {show(v)}" for family, v in LEARNER_DEFAULTS.get(name, {}).items()
                           if v != f.default)
        rows.append(f"  {name:<19} {kind:<8} {show(f.default):<10} {f.help}  [{OWNER[name]}]"
                    + (f"  (learner defaults: {others})" if others else ""))
    return "\n".join(rows)


def learner_defaults(family: str) -> dict:
    """The fields learner ``family`` sets otherwise than their own defaults, with its values."""
    return {name: v for name, by_family in LEARNER_DEFAULTS.items()
            if (v := by_family.get(family, DECLARED[name].default)) != DECLARED[name].default}


def describe_components() -> str:
    """The registered components of each kind (for ``--list``), with each learner's own defaults."""
    learners = ", ".join(f"{m.__name__.split('.')[-1]} ({'/'.join(m.ALGORITHMS)})" for m in algorithms.learners())
    own = [f"  {family:<17} " + ", ".join(f"{k}={show(v)}" for k, v in learner_defaults(family).items())
           for family in algorithms.LEARNERS if learner_defaults(family)]
    return "\n".join([f"learners (M)        {learners}",
                      "learner defaults    (where a learner differs from the field's own, --help)", *own,
                      f"exploration (E)     {', '.join(dict.fromkeys(m.name for m in exploration.METHODS))}",
                      f"replay (RM)         {', '.join(replay_lib.names())}; hindsight {', '.join(hindsight.MODES)}",
                      "environments (RF)   " + "; ".join(f"{e} ({', '.join(envs_mjx.get(e).REWARDS)})"
                                                          for e in envs_mjx.ENVS)])


def _type_name(f: Field) -> str:
    name = {int: "an integer", float: "a number", str: "a string", bool: "true or false",
            tuple: "a comma-separated list of integers"}[f.value_type]
    return name + (" or 'auto'" if f.auto else "") + (" or nan (its own)" if _nan_default(f) else "")


def _nan_default(f: Field) -> bool:
    """Whether NaN is the field's default, meaning 'the environment's own value' (an adapter's fields)."""
    return isinstance(f.default, float) and np.isnan(f.default)


def coerce(key: str, value):
    """``value`` (a CLI string or a Python object) as the type of field ``key``."""
    if key not in FIELDS:
        near = difflib.get_close_matches(key, FIELDS, n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        raise ConfigError(f"unknown config key '{key}'{hint}; see --help for the list of keys")
    f = FIELDS[key]
    base = f.value_type
    bad = ConfigError(f"invalid value {value!r} for {key}: expected {_type_name(f)}")
    if f.auto and (value is None or (isinstance(value, str) and value.strip().lower() in ("auto", "none"))):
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
            if not np.isfinite(out) and not (np.isnan(out) and _nan_default(f)):
                raise ValueError
            return out
        if not isinstance(value, str):
            raise ValueError
        return value
    except (TypeError, ValueError, OverflowError):
        raise bad from None


def parse_set(item: str) -> tuple[str, object]:
    """``'key=value'`` from ``--set`` as a typed pair."""
    if "=" not in item:
        raise ConfigError(f"--set expects key=value, got {item!r}")
    key, value = item.split("=", 1)
    key = key.strip()
    return key, coerce(key, value)


def _range_error(f: Field, value) -> str | None:
    """Why ``value`` does not fit the field's per-agent array (uint32 seeds, int32 counts), or None."""
    dtype = f.array_dtype
    if value is None or dtype is None or f.data is not None:
        return None
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        if not info.min <= value <= info.max:
            return f"must be in [{info.min}, {info.max:,}] (stored as {dtype.name})"
    elif dtype.kind == "f" and abs(value) > float(np.finfo(dtype).max):
        return f"must be within +-{float(np.finfo(dtype).max):.3g} (stored as {dtype.name})"
    return None


def validate(cfg) -> None:
    """Raise ``ConfigError`` naming the first out-of-range value and what is allowed."""
    for name, f in FIELDS.items():
        value = getattr(cfg, name)
        if f.choices is not None and value is not None and value not in (allowed := f.choices(cfg)):
            scope = f" for {cfg.algorithm}" if name == "exploration" else ""
            hint = ""
            if name in LEARNER_DEFAULTS and cfg.algorithm in algorithms.algorithm_names():
                hint = f" (--set {name}=auto takes {cfg.algorithm}'s own: {FIELDS[name].resolve(cfg)})"
            raise ConfigError(f"invalid {name} {value!r}{scope}: allowed are {', '.join(allowed)}{hint}")
        if value is not None and ((f.check and (msg := f.check(value))) or (msg := _range_error(f, value))):
            raise ConfigError(f"invalid {name} {value!r}: {msg}")
    env, learner_module = envs_mjx.get(cfg.env), _family(cfg)
    for where, module in _CHECKS:
        applies = (not where.startswith(("learner ", "env ")) or module in (learner_module, env))
        if applies and (msg := module.check(cfg)):
            raise ConfigError(msg)
    if msg := compose.check(cfg):
        raise ConfigError(msg)


def from_record(record: dict):
    """The ``Config`` a run directory recorded (``config.json``'s agent entry).  A field it lacks was added
    after the run: it takes the field's own declared default, the behaviour the run had, not a learner's."""
    values = {k: coerce(k, v) for k, v in record.items()}
    missing = {n: DECLARED[n].default for n in FIELDS if n not in values and n in LEARNER_DEFAULTS}
    return Config(**{**missing, **values})


def group_key(cfg) -> tuple:
    """Configs with equal keys share a graph: their static fields and learner family agree."""
    return (algorithms.family_of(cfg.algorithm),) + tuple(getattr(cfg, k) for k in STATIC_FIELDS)


def resolve_agent(cfg):
    """Fill the per-agent 'auto' fields (the annealing horizon, the exploration method)."""
    return cfg.replace(**{n: f.resolve(cfg) for n, f in FIELDS.items() if f.resolve and getattr(cfg, n) is None})


def resolve_group(configs: list) -> tuple:
    """Fill the 'auto' fields of configs that share a graph; return its ``Static`` and the resolved configs."""
    shared = {n: f.resolve_group(configs) for n, f in FIELDS.items()
              if f.resolve_group and getattr(configs[0], n) is None}
    resolved = [resolve_agent(c).replace(**shared) for c in configs]
    for c in resolved:
        validate(c)
    first = resolved[0]
    values = {n: (tuple(v) if isinstance(v := getattr(first, n), list) else v) for n in STATIC_FIELDS}
    return Static(**values, **{d.name: d.of(resolved) for d in _GROUP_DERIVED}), resolved


def static_of(graph: dict) -> "Static":
    """A graph's ``Static`` as ``config.json`` records it (fields it predates take their defaults)."""
    return Static(**{k: tuple(v) if isinstance(v, list) else v for k, v in graph["static"].items()
                     if k in Static.__dataclass_fields__})


def group_configs(configs: list) -> list[tuple]:
    """Split agents into graphs: ``[(static, agent_indices, resolved_configs), ...]`` in first-seen order."""
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(group_key(c), []).append(i)
    out = []
    for indices in groups.values():
        static, resolved = resolve_group([configs[i] for i in indices])
        out.append((static, indices, resolved))
    return out


def hparams(cfg) -> HParams:
    """One config's dynamic values as typed scalars."""
    cfg = resolve_agent(cfg)
    derived = {d.name: d.of for d in DERIVED if not d.group}
    values = []
    for name, dtype in _AGENT_DATA:
        if name in derived:
            value = derived[name](cfg)
        else:
            f = FIELDS[name]
            value = f.data(cfg) if f.data else getattr(cfg, name)
        values.append(np.asarray(value, dtype)[()])
    return HParams(*values)


def stack_hparams(configs: list) -> HParams:
    rows = [hparams(c) for c in configs]
    return HParams(*(np.stack(col) for col in zip(*rows)))
