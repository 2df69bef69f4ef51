"""Hyperparameter search inside the compiled graph: ``run_search(grid, space, Options(method=...))``.

Every hyperparameter of a space (``sles_jax.engine.space``) is per-agent data,
so a search is one graph of ``agents`` agents.  During a search the
per-agent hyperparameters are part of the carried state: one compiled
*search chunk* trains every agent ``interval`` episodes (``make_train``'s
chunk), scores each by its greedy tests of that interval, and -- at an
exchange -- runs PBT or a successive-halving rung across the agent axis
(``sles_jax.engine.exchange``), all inside the graph.  Static keys stay
fixed, so one compilation covers the whole search (two on an accelerator,
whose off-policy graphs have a program of their own for after the warm-up:
``make_train``), and searches that differ only in their seed reuse it within
a process.  ``random`` never exchanges:
random search in one graph.

Every draw (the first population, which agent copies whom, perturbations,
fresh samples, the final re-test) comes from ``PRNGKey(options.seed)``;
agent ``i``'s own key from its config seed ``base seed + seed * agents + i``.
Same seed, same search.

The run directory is a sweep's (``config.json``, ``summary.csv``,
``curves.npz``, ``params/``: ``load_policy`` reads it) plus ``lineage.csv``:
one row per agent at the start and per copy or fresh start (episode, agent,
event, source, lineage, scores, the hyperparameters it goes on with).
``curves.npz`` adds per chunk each agent's ``score``, ``lineage`` and
``point``.  The best agent (by its last interval's score) is re-tested on
held-out greedy episodes and printed as a ``python -m sles_jax.sweep --set``
line that trains its configuration in a plain sweep (for PBT: its final
hyperparameters from the start, not the schedule that produced it).
"""
from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from sles_jax.engine import codegen, exchange, memory, presets, results, runner
from sles_jax.engine.config import FIELDS, STATIC_FIELDS, ConfigError, HParams, coerce, resolve_group, stack_hparams
from sles_jax.engine.grid import Grid, expand
from sles_jax.engine.placement import Placement, stages_for
from sles_jax.engine.space import SCORES, Coder, Space, encode
from sles_jax.engine.sweep import agent_summary
from sles_jax.engine.train import branch_free_by_default
from sles_jax.engine.agent_state import Carry
from sles_jax.engine.episodes import as_saved

METHODS = ("random", "sha", "pbt")
# Compiled search chunks by everything that shapes them (static config, agents, space, options but the
# seed): searches that differ only in their seed -- data -- reuse one executable within a process.
_COMPILED: dict = {}
TRACE_COUNT = {"search": 0}  # how many times a search chunk was traced (= compiled)
FIRST_POINTS, EXCHANGES, RETEST = 1, 2, 3  # fold_in(PRNGKey(seed), .): the first population, exchanges, re-test


@dataclass(frozen=True)
class Options:
    method: str = "random"  # random | sha | pbt
    agents: int = 16
    budget: int | None = None  # environment steps per agent (a multiple of steps_per_episode); None: the grid's
    seed: int = 0
    interval: int | None = None  # episodes per search chunk = between exchanges; None: about a tenth of the run
    quantile: float = 0.25  # PBT: the bottom quantile copies from the top quantile
    resample: float = 0.25  # PBT: probability that a copied hyperparameter is redrawn instead of perturbed
    factors: tuple = (0.8, 1.2)  # PBT: a copied range value is multiplied by one of these
    eta: int = 2  # successive halving: the best 1/eta survive a rung
    rungs: int = 3  # successive halving: rungs at budget / eta^k, k = rungs .. 1
    replace: str = "copy"  # successive halving: dropped agents become copies of survivors, or fresh samples
    retests: int = 10  # held-out re-test of every agent at the end: rounds of eval_episodes greedy episodes


class SearchState(NamedTuple):
    carry: Carry
    hp: HParams  # per-agent hyperparameters, carried: exchanges rewrite them
    point: jax.Array  # float32[agents, D]: each agent's point in the space
    key: jax.Array  # the search's own key (exchanges)


@dataclass
class SearchResult:
    run_dir: Path
    configs: list  # each agent's final config
    summary: list  # summary.csv rows
    curves: dict
    lineage: list  # lineage.csv rows
    compile_count: int
    best: int
    set_line: str
    compile_s: float
    train_s: float


def _check_options(o: Options) -> None:
    bad = lambda what, allowed: ConfigError(f"invalid {what}: {allowed}")
    if o.method not in METHODS:
        raise bad(f"--method {o.method!r}", f"allowed are {', '.join(METHODS)}")
    if isinstance(o.agents, bool) or not isinstance(o.agents, int) or o.agents < 2:
        raise bad(f"--agents {o.agents!r}", "a search needs >= 2 agents")
    if not 0 < o.quantile <= 0.5:
        raise bad(f"--quantile {o.quantile!r}", "must be in (0, 0.5]")
    if not 0 <= o.resample <= 1:
        raise bad(f"--resample {o.resample!r}", "must be in [0, 1]")
    if o.eta < 2 or o.rungs < 1:
        raise bad(f"--eta {o.eta} / --rungs {o.rungs}", "eta must be >= 2 and rungs >= 1")
    if o.replace not in ("fresh", "copy"):
        raise bad(f"--replace {o.replace!r}", "allowed are fresh, copy")
    if o.retests < 1 or o.seed < 0:
        raise bad(f"--retests {o.retests} / --seed {o.seed}", "retests must be >= 1 and seed >= 0")


def plan(grid: Grid, space: Space, options: Options, overrides: dict | None = None):
    """The search's base config and schedule: ``(base, space, interval, exchange episodes)``.

    The base is the grid's (its axes are not searched: give them as choices);
    an override of a searched key pins it, as it pins a grid axis in a sweep.
    """
    _check_options(options)
    if grid.axes:
        raise ConfigError(f"grid {grid.name!r} has axes ({', '.join(grid.axes)}): a search starts from one base "
                          "config; give those values as choices of the space instead")
    overrides = {k: coerce(k, v) for k, v in (overrides or {}).items()}
    space = Space({k: d for k, d in space.dims.items() if k not in overrides}, space.score)
    base = expand(grid, overrides, seeds=1)[0]
    steps = base.steps_per_episode
    if options.budget is not None:
        if options.budget < steps or options.budget % steps:
            raise ConfigError(f"invalid --budget {options.budget}: must be a positive multiple of "
                              f"steps_per_episode ({steps})")
        base = base.replace(episodes=options.budget // steps)
    episodes, every = base.episodes, base.eval_every
    if episodes % every:
        raise ConfigError(f"invalid eval_every {every}: a search needs it to divide episodes ({episodes})")
    interval = options.interval or min(k for k in range(every, episodes + 1, every)
                                       if episodes % k == 0 and k * 10 >= episodes)
    if interval < 1 or episodes % interval or interval % every:
        raise ConfigError(f"invalid --interval {interval}: must divide episodes ({episodes}) and be a multiple "
                          f"of eval_every ({every}), so that every interval has a greedy test")
    base = base.replace(chunk_episodes=interval)
    if options.method == "pbt":
        at = list(range(interval, episodes, interval))
    elif options.method == "sha":
        at = sorted({interval * max(1, round(episodes / options.eta**k / interval))
                     for k in range(options.rungs, 0, -1)} - {episodes})
    else:
        at = []
    if options.method != "random" and not at:
        raise ConfigError(f"the {options.method} search has no exchange before the end: {episodes} episodes "
                          f"in intervals of {interval}; lengthen the run or shorten --interval")
    return base, space, interval, at


def interval_score(metrics: dict, name: str, eval_every: int) -> jax.Array:
    """float32[agents]: the mean of an interval's greedy tests (``metrics[name]``: [episodes, agents, tests])."""
    tested = metrics[name][eval_every - 1::eval_every]
    return jnp.mean(tested.astype(jnp.float32), axis=(0, 2))


def make_step(train, coder: Coder, options: Options, static, score: str, exchange_at: list, after_warmup=False):
    """The search chunk: ``step(state) -> (state, outputs)``, to be compiled once; ``after_warmup``: over
    ``train.after_warmup`` (an off-policy graph's program for the chunks after its warm-up, an accelerator's:
    ``make_train``), else over ``train.chunk``."""
    chunk = train.after_warmup if after_warmup else train.chunk
    at = jnp.asarray(exchange_at or [-1], jnp.int32)
    n = options.agents

    def exchanged(key, score_now, inherited, hp, point):
        k_ex, k_init = jax.random.split(key)
        if options.method == "pbt":
            ex = exchange.pbt(k_ex, score_now, point, coder, options.quantile, options.resample, options.factors)
        else:
            ex = exchange.halving(k_ex, score_now, point, coder, options.eta, options.replace == "fresh")
        hp = coder.write(hp, ex.point)
        fresh = None
        if options.method == "sha" and options.replace == "fresh":
            fresh = exchange.Inherited.of(train.init(hp, jax.random.split(k_init, n)).agents)
        return exchange.apply(ex, inherited, fresh), hp, ex

    def kept(key, score_now, inherited, hp, point):
        return inherited, hp, exchange.nothing(point)

    def step(state: SearchState):
        TRACE_COUNT["search"] += 1  # runs at trace time only
        carry, metrics = chunk(state.carry, state.hp)
        score_now = interval_score(metrics, SCORES[score], static.eval_every)
        key, k_step = jax.random.split(state.key)
        now = jnp.isin(carry.episode, at) & (options.method != "random")
        # Only the inherited state passes through the cond: its branches never hold a replay memory.
        operands = (k_step, score_now, exchange.Inherited.of(carry.agents), state.hp, state.point)
        inherited, hp, ex = kept(*operands) if options.method == "random" else \
            jax.lax.cond(now, exchanged, kept, *operands)
        carry = carry._replace(agents=carry.agents._replace(**inherited._asdict()))
        out = {"metrics": metrics, "score": score_now, "exchanged": now, "source": ex.source, "fresh": ex.fresh,
               "point": ex.point}
        return SearchState(carry, hp, ex.point, key), out

    return jax.jit(step, donate_argnums=0)


def _fmt(key: str, value) -> str:
    if isinstance(value, (tuple, list)):
        return ",".join(map(str, value))
    if isinstance(value, float):
        return str(np.float32(value)) if FIELDS[key].array_dtype == np.float32 else repr(value)
    return str(value)


def set_line(grid: Grid, settings: dict) -> str:
    """The plain-sweep command that trains one agent with ``settings`` (``--set`` after ``--set``)."""
    return (f"python -m sles_jax.sweep --grid {grid.name} --seeds 1 "
            + " ".join(f"--set {k}={_fmt(k, v)}" for k, v in settings.items()))


def lineage_of(outs: list, first_point, coder: Coder, interval: int):
    """``lineage.csv`` rows and the lineage id of every agent during every chunk (int32[agents, chunks]).

    An agent's lineage is the agent its learner descends from: its own index at
    the start, its source's lineage after a copy, a new id after a fresh start.
    """
    n = len(first_point)
    origin, next_id = list(range(n)), n
    rows = [{"episode": 0, "agent": i, "event": "start", "source": "", "lineage": i, "score": "",
             "source_score": "", **coder.values(first_point[i])} for i in range(n)]
    ids = np.zeros((n, len(outs)), np.int32)
    for c, out in enumerate(outs):
        ids[:, c] = origin
        if not out["exchanged"]:
            continue
        new = list(origin)
        for i in range(n):
            src, score = int(out["source"][i]), out["score"]
            if out["fresh"][i]:
                event, new[i], next_id, src = "fresh", next_id, next_id + 1, ""
            elif src != i:
                event, new[i] = "copy", origin[src]
            else:
                continue
            rows.append({"episode": (c + 1) * interval, "agent": i, "event": event, "source": src,
                         "lineage": new[i], "score": float(score[i]),
                         "source_score": "" if src == "" else float(score[src]), **coder.values(out["point"][i])})
        origin = new
    return rows, ids


def run_search(grid: Grid, space: Space, options: Options = Options(), *, overrides: dict | None = None,
               out: str | Path | None = None, progress: bool = True, root: str | Path = "runs") -> SearchResult:
    """Search ``space`` around ``grid``'s base config; write the run directory; return what was written."""
    codegen.configure()
    base, space, interval, exchange_at = plan(grid, space, options, overrides)
    coder, extremes = encode(space, base)
    n = options.agents
    key = jax.random.PRNGKey(options.seed)
    first_point = np.asarray(jax.jit(coder.sample, static_argnums=1)(jax.random.fold_in(key, FIRST_POINTS), n))
    agents = [base.replace(seed=base.seed + options.seed * n + i, **coder.values(first_point[i])) for i in range(n)]
    static, resolved = resolve_group(agents + [agents[0].replace(**{k: v}) for k, v in extremes])
    configs = resolved[:n]
    placement = Placement.dividing(n, stages_for([static]))
    if n % placement.count:
        raise ConfigError(f"invalid --agents {n}: must be a multiple of the devices (pairs with pipeline) used "
                          f"({placement.count}), "
                          "since exchanges run across the whole agent axis")
    signature = (static, n, placement.count, coder.signature(), space.score, tuple(exchange_at),
                 dataclasses.replace(options, seed=0, retests=0), branch_free_by_default(placement.mesh))
    compiled = _COMPILED.get(signature)
    graph = runner.prepare(0, static, list(range(n)), configs, placement) if compiled is None else compiled[0]
    _, memory_line = memory.plan([runner.estimate(graph)], placement.devices, n, static.memory_slots)
    run_dir = results.make_run_dir(Path(out) if out else
                                   Path(root) / f"{grid.name}-{options.method}-{datetime.now():%Y%m%d-%H%M%S}")
    meta = {"grid": grid.name, "description": grid.description, "task": "search",
            "search": {**asdict(options), "space": space.describe(), "score": space.score, "interval": interval,
                       "exchange_episodes": exchange_at},
            "varied": [*space.dims, "seed"], "overrides": {k: str(v) for k, v in (overrides or {}).items()},
            "command": sys.argv if progress else None, "started": datetime.now().isoformat(timespec="seconds"),
            "device": results.device_description(), "determinism": codegen.mode(), "versions": results.versions(),
            "graphs": [{"static": vars(static), "agents": list(range(n))}], "presets": presets.used(configs),
            "agents": [c.to_dict() for c in configs]}
    results.write_json(run_dir / "config.json", meta)
    print(f"{grid.name}: {options.method} search, {n} agents x {base.episodes} episodes, exchanges after episodes "
          f"{exchange_at or 'none'}, on {meta['device']} -> {run_dir}\n{memory_line}", file=sys.stderr)

    hp = placement.put(stack_hparams(configs))
    seeds = np.array([c.seed for c in configs], np.uint32)
    carry = placement.place(graph.train.init(hp, placement.put(np.asarray(jax.vmap(jax.random.PRNGKey)(seeds)))))
    state = SearchState(carry, hp, placement.put(first_point), jax.random.fold_in(key, EXCHANGES))
    traces, start = TRACE_COUNT["search"], time.perf_counter()
    if compiled is None:  # the search chunk, and where the graph has one its program after the warm-up
        compiled = _COMPILED[signature] = (graph, [
            make_step(graph.train, coder, options, static, space.score, exchange_at, after).lower(state).compile()
            for after in (False, True)[:1 + (graph.train.after_warmup is not None)]])
    steps = compiled[1]
    compile_s, compile_count = time.perf_counter() - start, TRACE_COUNT["search"] - traces
    start, outs = time.perf_counter(), []
    with tqdm(total=static.num_chunks, unit="chunk", disable=not progress, file=sys.stderr) as bar:
        for c in range(static.num_chunks):
            step = steps[-1] if c >= graph.train.warmup_chunks else steps[0]  # one program: both the same
            state, o = step(state)
            state = state._replace(carry=placement.place(state.carry))  # MJX's empty arrays come back replicated
            outs.append(jax.tree.map(np.asarray, placement.get(o)))
            bar.set_postfix_str(f"best interval score {np.nanmax(outs[-1]['score']):.3g}", refresh=False)
            bar.update(1)
    retest = _retest(graph.train, state, jax.random.fold_in(key, RETEST), options.retests, space.score, placement)
    train_s = time.perf_counter() - start
    return _write(run_dir, meta, grid, base, static, coder, configs, outs, first_point, state, retest,
                  interval, overrides or {}, compile_count, compile_s, train_s, placement)


def _retest(train, state: SearchState, key, rounds: int, score: str, placement) -> np.ndarray:
    """Every agent's saved policy's mean over ``rounds`` x eval_episodes greedy episodes from held-out keys
    (gathered from every process's devices)."""
    agents, n = as_saved(state.carry.agents), state.point.shape[0]
    tests = []
    for r in range(rounds):
        tested = train.evaluate(agents._replace(key=jax.random.split(jax.random.fold_in(key, r), n)), state.hp)
        tests.append(np.asarray(placement.get(tested[SCORES[score]]), np.float64).mean(axis=-1))
    return np.mean(tests, axis=0)


def _write(run_dir, meta, grid, base, static, coder, configs, outs, first_point, state, retest, interval,
           overrides, compile_count, compile_s, train_s, placement) -> SearchResult:
    n = len(configs)
    final_point = np.asarray(placement.get(state.point))
    configs = [c.replace(**coder.values(final_point[i])) for i, c in enumerate(configs)]
    per_episode = {k: np.concatenate([o["metrics"][k] for o in outs]).swapaxes(0, 1) for k in outs[0]["metrics"]}
    curves = runner.curves_of(static, per_episode)
    params = runner.saved_policies(state.carry.agents, placement, curves, n)
    lineage, ids = lineage_of(outs, first_point, coder, interval)
    curves["score"] = np.stack([o["score"] for o in outs], axis=1)
    curves["lineage"] = ids
    curves["point"] = np.stack([o["point"] for o in outs], axis=1)
    curves["score_episode"] = np.broadcast_to((np.arange(len(outs)) + 1) * interval, ids.shape).astype(np.int32)
    score = np.where(np.isnan(curves["score"][:, -1]), -np.inf, curves["score"][:, -1])
    best = int(np.argmax(score))
    rows = [{"agent": i, "lineage": int(ids[i, -1]), **coder.values(final_point[i]), "seed": configs[i].seed,
             "score": float(curves["score"][i, -1]), "retest": float(retest[i]),
             **agent_summary(curves, i, static.episodes)} for i in range(n)]
    for i in range(n):
        results.save_params(run_dir, i, jax.tree.map(lambda x: x[i], params))
    results.write_npz(run_dir / "curves.npz", curves)
    results.write_csv(run_dir / "lineage.csv", lineage)
    unresolved = {k: None for k in STATIC_FIELDS if getattr(base, k) is None}
    alone, _ = resolve_group([configs[best].replace(**unresolved)])  # what a plain sweep of it alone resolves
    auto = {k: getattr(static, k) for k in STATIC_FIELDS if getattr(static, k) != getattr(alone, k)}
    settings = {**overrides, "episodes": base.episodes, "chunk_episodes": interval, **auto,
                **coder.values(final_point[best]), "seed": configs[best].seed}
    line = set_line(grid, settings)
    meta.update(finished=datetime.now().isoformat(timespec="seconds"), compile_count=compile_count,
                compile_s=round(compile_s, 3), train_s=round(train_s, 3), best=best, set_line=line,
                agents=[c.to_dict() for c in configs])
    results.write_json(run_dir / "config.json", meta)
    results.write_csv(run_dir / "summary.csv", rows)  # last: its presence marks the run complete
    print(f"{meta['search']['method']} search: compiled {compile_count} time(s) ({compile_s:.1f} s), trained "
          f"{train_s:.1f} s; best agent {best} (lineage {rows[best]['lineage']}): last-interval score "
          f"{rows[best]['score']:.4g}, held-out re-test {rows[best]['retest']:.4g}; results in {run_dir}\n"
          f"its configuration in a plain sweep:\n  {line}")
    return SearchResult(run_dir, configs, rows, curves, lineage, compile_count, best, line, compile_s, train_s)
