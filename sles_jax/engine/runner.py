"""Running a sweep's graphs: compile them (fused as one executable, or apart side by side), place, train chunk by
chunk, checkpoint, resume."""
from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import jax
import numpy as np
from tqdm import tqdm

import envs_mjx
from sles_jax.engine import codegen, distributed, memory, warm
from sles_jax.engine.checkpoint import Checkpoints, Resume
from sles_jax.engine.config import Config, Static, stack_hparams
from sles_jax.engine.fuse import fuse
from sles_jax.engine.interrupt import Interrupted, Interrupts
from sles_jax.engine.placement import Placement, pad_agents
from sles_jax.engine.progress import ProgressLog
from sles_jax.engine.agent_state import Train
from sles_jax.engine.episodes import policy
from sles_jax.engine.train import make_train

POLICY = jax.jit(policy)  # what a run saves of each agent (its best test's with keep_best)


@dataclass
class Graph:
    """One graph of a sweep (a static config) and the agents it trains (padded to the placement)."""

    index: int
    static: Static
    agents: list  # indices into the sweep's agents
    configs: list  # resolved configs, padded to a multiple of the device count
    train: Train
    abstract_carry: object
    flops: float = 0.0  # XLA's count for one of its chunks: its share of a fused call's time


@dataclass
class Batch:
    """Graphs run together as one executable (``fuse.fuse``): on the CPU all of a sweep's, on a GPU one each
    (``sweep.fuse_by_default``)."""

    graphs: list
    chunk: object = None  # the compiled fused chunk
    after_warmup: object = None  # the compiled fused chunk for calls from switch_at on (fuse.Fused)
    switch_at: int = 0
    num_chunks: tuple = ()
    compile_s: float = 0.0
    xla_bytes: int = 0  # XLA's own plan for the fused chunk: arguments + temporaries + outputs - donated

    @property
    def indices(self) -> list:
        return [g.index for g in self.graphs]

    @property
    def calls(self) -> int:
        return max(g.static.num_chunks for g in self.graphs)


def prepare(index: int, static: Static, agents: list, configs: list[Config], placement: Placement) -> Graph:
    """Build the graph's functions and its state's shapes; nothing is compiled or allocated yet."""
    configs = pad_agents(configs, placement.padded(len(configs)))
    train = make_train(static, placement.mesh)
    hp = placement.abstract(stack_hparams(configs))
    keys = jax.ShapeDtypeStruct((len(configs), 2), np.uint32, sharding=placement.agents)
    abstract = placement.abstract(jax.eval_shape(train.init, hp, keys))
    return Graph(index, static, agents, configs, train, abstract)


def estimate(graph: Graph) -> memory.Estimate:
    env = envs_mjx.get(graph.static.env)
    return memory.estimate(graph.static, graph.abstract_carry, len(graph.configs), env.obs_size(graph.static))


def compile_batches(batches: list[Batch], placement: Placement, workers: int | None = None):
    """Compile each batch's graphs as one executable, yielding each batch, in order, once it is compiled; weigh
    each graph by XLA's flop count of its chunk.

    JAX traces and lowers the batches' programs one after another; XLA then compiles them side by side on
    ``workers`` threads (default: one per core this process may use, at most one per program; a compilation
    releases the GIL), so a grid run apart -- a GPU's default, one batch per graph
    (``sweep.fuse_by_default``) -- compiles in about the time of its slowest program rather than the sum
    (bitflip_shaped at the thesis's scale on an H100: 8 graphs, 16 programs, 182 s one after another).  A
    batch's ``compile_s`` runs from the first lowering to its own last program, so the largest is the
    compilation's wall time.  Closing the generator early (an interrupt) drops the compilations not started."""
    if not batches:
        return
    call = jax.ShapeDtypeStruct((), np.int32, sharding=placement.replicated)
    pool = ThreadPoolExecutor(max_workers=workers or min(2 * len(batches), codegen.usable_cores()))
    timed = lambda lowered: (lowered.compile(), time.perf_counter())
    start, pending = time.perf_counter(), []
    try:
        for batch in batches:
            hps = tuple(placement.abstract(stack_hparams(g.configs)) for g in batch.graphs)
            fused = fuse([g.train for g in batch.graphs], [g.static.num_chunks for g in batch.graphs])
            carries = tuple(g.abstract_carry for g in batch.graphs)
            programs = [fused.chunk] + ([] if fused.after_warmup is None else [fused.after_warmup])
            jobs = [pool.submit(timed, p.lower(carries, hps, call)) for p in programs]
            costs = [g.train.chunk.lower(g.abstract_carry, hp).cost_analysis() for g, hp in zip(batch.graphs, hps)]
            pending.append((batch, fused, jobs, costs))
        for batch, fused, jobs, costs in pending:
            (batch.chunk, done), *after = [job.result() for job in jobs]
            if after:
                (batch.after_warmup, done_after), = after
                batch.switch_at, done = fused.switch_at, max(done, done_after)
            batch.num_chunks, batch.compile_s = fused.num_chunks, done - start
            plans = [e.memory_analysis() for e in (batch.chunk, batch.after_warmup) if e is not None]
            if plans and None not in plans:
                batch.xla_bytes = max(p.argument_size_in_bytes + p.temp_size_in_bytes + p.output_size_in_bytes
                                      - p.alias_size_in_bytes for p in plans)
            for g, cost in zip(batch.graphs, costs):
                g.flops = float((cost or {}).get("flops", 0.0)) or float(
                    len(g.configs) * g.static.chunk_episodes * g.static.steps_per_episode)
            yield batch
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def device_peak_bytes(placement: Placement) -> int | None:
    """The accelerator's peak memory in use so far on this process's first device (None on the CPU, which does
    not report it; another process's devices cannot be asked)."""
    mine = [d for d in placement.devices if d.process_index == jax.process_index()]
    stats = mine[0].memory_stats() if mine else None
    return stats.get("peak_bytes_in_use") if stats else None


def curves_of(static: Static, per_episode: dict) -> dict:
    """Per-episode metrics -> curves: training curves per episode, evaluation rows only where evaluated."""
    evaluated = np.arange(static.eval_every - 1, static.episodes, static.eval_every)
    out = {k: per_episode[k] for k in ("train_return", "loss", "replay_held")}
    for k in per_episode:
        if k.startswith("eval_"):  # the greedy tests' metrics, the env's test statistics among them
            out[k] = per_episode[k][:, evaluated]
    out["eval_episode"] = np.broadcast_to(evaluated + 1, out["eval_return"].shape[:2]).astype(np.int32)
    return out


def saved_policies(agents, placement: Placement, curves: dict, n: int):
    """What a finished graph saves of its first ``n`` agents: their policies' parameters (host arrays,
    returned), and in ``curves`` whether each acts on the discovered goal and where it diverged."""
    saved = POLICY(agents)
    final = placement.get({"discovered": saved.discovered, "diverged_at": agents.diverged_at, "params": saved.params})
    curves["goal_discovered"] = np.asarray(final["discovered"])[:n]
    curves["diverged_at"] = np.asarray(final["diverged_at"])[:n]
    return jax.tree.map(lambda x: np.asarray(x)[:n], final["params"])


@dataclass
class Session:
    """What the host loop shares across a sweep's batches: progress bar, checkpoints, signals, progress log."""

    run_dir: object
    bar: tqdm
    checkpoints: Checkpoints
    every_s: float | None  # seconds between checkpoints; None: only when interrupted
    offsets: list  # calls of the sweep before each batch
    total: int  # calls of the whole sweep
    interrupts: Interrupts
    log: ProgressLog
    start_params: object  # graph -> the trained parameters its agents start from, or None (engine/warm.py)


def train_batch(batch: Batch, b: int, placement: Placement, session: Session, start: Resume, finished):
    """Train a batch's graphs to their ends, from ``start`` (a checkpoint of this batch) or from the beginning
    (the agents' networks from ``session.start_params``: a sweep's ``--init-from``).

    Call ``c`` of the fused executable advances every graph that has chunks left by one of its chunks.
    ``finished(graph, curves, params, train_s)`` is called as each graph ends.  A graph's seconds are the
    calls' wall time split by the graphs' shares of XLA's flop count, among the graphs each call ran.  A
    signal (``session.interrupts``) lets the call in flight finish, saves a checkpoint and raises
    ``Interrupted``.
    """
    graphs, offset = batch.graphs, int(session.offsets[b])
    hps = tuple(placement.put(stack_hparams(g.configs)) for g in graphs)
    if start.info is not None:
        carries, done = tuple(start.carry[str(g.index)] for g in graphs), start.info["chunks_done"]
        train_s = {g.index: start.info["train_s"][str(g.index)] for g in graphs}
        chunks = {g.index: [{k[len(f"{g.index}/"):]: v for k, v in start.history.items()
                             if k.startswith(f"{g.index}/")}] for g in graphs}
    else:
        carries = []
        for g, hp in zip(graphs, hps):
            seeds = np.array([c.seed for c in g.configs], np.uint32)
            shardings = jax.tree.map(lambda x: x.sharding, g.abstract_carry)
            carry = jax.jit(g.train.init, out_shardings=shardings)(
                hp, placement.put(np.asarray(jax.vmap(jax.random.PRNGKey)(seeds))))
            params = session.start_params(g)
            if params is not None:
                carry = jax.jit(warm.started, out_shardings=shardings, donate_argnums=0)(carry, placement.put(params))
            carries.append(carry)
        carries, done = tuple(carries), 0
        train_s, chunks = {g.index: 0.0 for g in graphs}, {g.index: [] for g in graphs}
    bar, pending, last_save, last_t = session.bar, None, time.perf_counter(), time.perf_counter()
    steps = [len(g.configs) * g.static.chunk_episodes * g.static.steps_per_episode for g in graphs]

    def active(c):
        return [j for j, g in enumerate(graphs) if c < g.static.num_chunks]

    def collect(c, metrics, seconds):
        running = active(c)
        weight = sum(graphs[j].flops for j in running)
        for j in running:
            g = graphs[j]
            chunks[g.index].append({k: np.asarray(v) for k, v in placement.get(metrics[j]).items()})
            train_s[g.index] += seconds * g.flops / weight
            session.log.chunk(g, offset + c + 1, c * g.static.chunk_episodes + 1, chunks[g.index][-1])
        status = ", ".join(f"graph {g.index}: " + (f"{min(c + 1, g.static.num_chunks)}/{g.static.num_chunks}"
                                                   if c + 1 < g.static.num_chunks else "done") for g in graphs)
        diverged = sum(int(chunks[g.index][-1]["diverged"][-1][:len(g.agents)].sum()) for g in graphs)
        bar.set_description(f"{sum(steps[j] for j in running) / max(seconds, 1e-9):.3g} env steps/s", refresh=False)
        bar.set_postfix_str(f"{status}; diverged {diverged}" if len(graphs) > 1 else
                            f"agents {len(graphs[0].agents)}, diverged {diverged}", refresh=False)
        bar.update(1)

    def finish(j, carry):
        g, n = graphs[j], len(graphs[j].agents)
        per_episode = {k: np.concatenate([ch[k] for ch in chunks[g.index]]).swapaxes(0, 1)[:n]
                       for k in chunks[g.index][0]}
        curves = curves_of(g.static, per_episode)
        finished(g, curves, saved_policies(carry.agents, placement, curves, n), train_s[g.index])

    for c in range(done, batch.calls):
        executable = batch.chunk if batch.after_warmup is None or c < batch.switch_at else batch.after_warmup
        carries, metrics = executable(carries, hps, np.int32(c))  # dispatched asynchronously
        carries = placement.place(carries)  # the executable returns empty arrays (MJX's) replicated: as it takes them
        if pending is not None:
            collect(*pending)
        now = time.perf_counter()
        pending, last_t = (c, metrics, now - last_t), now
        ending = [j for j in active(c) if c + 1 == graphs[j].static.num_chunks]
        stop, due = distributed.agree(session.interrupts.requested is not None,
                                      session.every_s is not None and now - last_save >= session.every_s)
        if ending or ((stop or due) and c + 1 < batch.calls):
            jax.block_until_ready(carries)
            pending = (c, metrics, pending[2] + time.perf_counter() - now)
            collect(*pending)
            pending, last_t = None, time.perf_counter()
        for j in ending:
            finish(j, carries[j])
        if (stop or due) and c + 1 < batch.calls:
            so_far = {f"{g.index}/{k}": np.concatenate([ch[k] for ch in chunks[g.index]])
                      for g in graphs for k in chunks[g.index][0]}
            size = session.checkpoints.save(offset + c + 1, {str(g.index): x for g, x in zip(graphs, carries)}, so_far,
                                            {"graphs": batch.indices, "chunks_done": c + 1,
                                             "train_s": {str(k): v for k, v in train_s.items()}})
            if stop or c + 1 - done == 1 or c + 1 == batch.calls - 1:
                bar.write(f"checkpoint: chunk {offset + c + 1}/{session.total}, {size / 2**20:.1f} MiB in "
                          f"{session.checkpoints.dir}", file=sys.stderr)
            if stop:
                raise Interrupted(offset + c + 1, session.total, session.run_dir)
            last_save = last_t = time.perf_counter()
