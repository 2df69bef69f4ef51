"""Running one graph of a sweep: compile, place, train chunk by chunk, checkpoint, resume."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import jax
import numpy as np
from tqdm import tqdm

from sles_jax.engine import memory
from sles_jax.engine.checkpoint import Checkpoints, Resume
from sles_jax.engine.config import Config, Static, stack_hparams
from sles_jax.engine.interrupt import Interrupted, Interrupts
from sles_jax.engine.placement import Placement, pad_agents
from sles_jax.engine.progress import ProgressLog
from sles_jax.engine.train import Train, components, make_train


@dataclass
class Graph:
    """One compiled graph and the agents it trains (padded to the placement)."""

    index: int
    static: Static
    agents: list  # indices into the sweep's agents
    configs: list  # resolved configs, padded to a multiple of the device count
    train: Train
    chunk: object  # the compiled chunk
    abstract_carry: object
    compile_s: float
    xla_bytes: int = 0  # XLA's own plan for the chunk: arguments + temporaries + outputs - donated


def prepare(index: int, static: Static, agents: list, configs: list[Config], placement: Placement) -> Graph:
    """Build the graph's functions and its state's shapes; nothing is compiled or allocated yet."""
    configs = pad_agents(configs, placement.padded(len(configs)))
    train = make_train(static)
    hp = placement.abstract(stack_hparams(configs))
    keys = jax.ShapeDtypeStruct((len(configs), 2), np.uint32, sharding=placement.agents)
    abstract = placement.abstract(jax.eval_shape(train.init, hp, keys))
    return Graph(index, static, agents, configs, train, None, abstract, 0.0)


def estimate(graph: Graph) -> memory.Estimate:
    env = components(graph.static).env
    return memory.estimate(graph.static, graph.abstract_carry, len(graph.configs), env.obs_size(graph.static))


def compile_graph(graph: Graph, placement: Placement) -> Graph:
    start = time.perf_counter()
    hp = placement.abstract(stack_hparams(graph.configs))
    graph.chunk = graph.train.chunk.lower(graph.abstract_carry, hp).compile()
    graph.compile_s = time.perf_counter() - start
    plan = graph.chunk.memory_analysis()
    if plan is not None:
        graph.xla_bytes = (plan.argument_size_in_bytes + plan.temp_size_in_bytes + plan.output_size_in_bytes
                           - plan.alias_size_in_bytes)
    return graph


def device_peak_bytes(placement: Placement) -> int | None:
    """The accelerator's peak memory in use so far (None on the CPU, which does not report it)."""
    stats = placement.devices[0].memory_stats()
    return stats.get("peak_bytes_in_use") if stats else None


def curves_of(static: Static, per_episode: dict) -> dict:
    """Per-episode metrics -> curves: training curves per episode, evaluation rows only where evaluated."""
    evaluated = np.arange(static.eval_every - 1, static.episodes, static.eval_every)
    out = {"train_return": per_episode["train_return"], "loss": per_episode["loss"]}
    for k in ("eval_return", "eval_steps_to_success", "eval_solved"):
        out[k] = per_episode[k][:, evaluated]
    out["eval_episode"] = np.broadcast_to(evaluated + 1, out["eval_return"].shape[:2]).astype(np.int32)
    return out


@dataclass
class Session:
    """What the host loop shares across a sweep's graphs: progress bar, checkpoints, signals, progress log."""

    run_dir: object
    bar: tqdm
    checkpoints: Checkpoints
    every_s: float | None  # seconds between checkpoints; None: only when interrupted
    offsets: list  # chunks of the sweep before each graph
    total: int  # chunks of the whole sweep
    interrupts: Interrupts
    log: ProgressLog


def train(graph: Graph, placement: Placement, session: Session, start: Resume):
    """Train a graph to the end, from ``start`` (a checkpoint of this graph) or from its beginning.

    A signal (``session.interrupts``) lets the chunk in flight finish, saves a checkpoint and raises
    ``Interrupted``.  Returns the real agents' curves, final parameters and training seconds (all sessions).
    """
    static, n = graph.static, len(graph.agents)
    offset = int(session.offsets[graph.index])
    hp = placement.put(stack_hparams(graph.configs))
    if start.info is not None:
        carry, done, train_s, chunks = start.carry, start.info["chunks_done"], start.info["train_s"], [start.history]
    else:
        seeds = np.array([c.seed for c in graph.configs], np.uint32)
        init = jax.jit(graph.train.init, out_shardings=jax.tree.map(lambda x: x.sharding, graph.abstract_carry))
        carry = init(hp, placement.put(np.asarray(jax.vmap(jax.random.PRNGKey)(seeds))))
        done, train_s, chunks = 0, 0.0, []
    start_t = last_save = time.perf_counter()
    steps_per_chunk = len(graph.configs) * static.chunk_episodes * static.steps_per_episode
    bar, pending = session.bar, None

    def collect(c, metrics):
        chunks.append({k: np.asarray(v) for k, v in placement.get(metrics).items()})
        session.log.chunk(graph, offset + c + 1, c * static.chunk_episodes + 1, chunks[-1])
        rate = (c + 1 - done) * steps_per_chunk / max(time.perf_counter() - start_t, 1e-9)
        diverged = int(chunks[-1]["diverged"][-1][:n].sum())
        evals = chunks[-1]["eval_return"][:, :n]
        postfix = f"agents {n}, diverged {diverged}"
        if np.isfinite(evals).any():
            postfix += f", eval return {np.nanmean(evals):.3g}"
        bar.set_description(f"{rate:.3g} env steps/s", refresh=False)
        bar.set_postfix_str(postfix, refresh=False)
        bar.update(1)

    for c in range(done, static.num_chunks):
        carry, metrics = graph.chunk(carry, hp)  # dispatched asynchronously
        if pending is not None:
            collect(*pending)
        pending = (c, metrics)
        stop = session.interrupts.requested is not None
        due = session.every_s is not None and time.perf_counter() - last_save >= session.every_s
        if (stop or due) and c + 1 < static.num_chunks:
            collect(*pending)
            pending = None
            so_far = {k: np.concatenate([ch[k] for ch in chunks]) for k in chunks[0]}
            elapsed = train_s + time.perf_counter() - start_t
            size = session.checkpoints.save(offset + c + 1, carry, so_far,
                                            {"graph": graph.index, "chunks_done": c + 1, "train_s": elapsed})
            if stop or c + 1 - done == 1 or c + 1 == static.num_chunks - 1:
                bar.write(f"checkpoint: graph {graph.index}, chunk {offset + c + 1}/{session.total}, "
                          f"{size / 2**20:.1f} MiB in {session.checkpoints.dir}", file=sys.stderr)
            if stop:
                raise Interrupted(offset + c + 1, session.total, session.run_dir)
            last_save = time.perf_counter()
    if pending is not None:
        collect(*pending)
    train_s += time.perf_counter() - start_t
    per_episode = {k: np.concatenate([ch[k] for ch in chunks]).swapaxes(0, 1)[:n] for k in chunks[0]}
    curves = curves_of(static, per_episode)
    final = placement.get({"discovered": carry.agents.discovered, "diverged_at": carry.agents.diverged_at,
                           "params": carry.agents.learner.params})
    curves["goal_discovered"] = np.asarray(final["discovered"])[:n]
    curves["diverged_at"] = np.asarray(final["diverged_at"])[:n]
    params = jax.tree.map(lambda x: np.asarray(x)[:n], final["params"])
    return curves, params, train_s
