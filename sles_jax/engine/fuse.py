"""One executable per sweep: every graph of a grid advanced by one of its own chunks per call.

A grid's agents split into graphs by their static config (``config.group_configs``), each with its
own ``make_train``.  :func:`fuse` compiles them into one jitted function over the tuple of their
carries: call ``c`` advances graph ``g`` by its chunk ``c`` while ``c < num_chunks[g]``.  The test
is a scalar per graph, so its ``lax.cond`` stays a real branch: a graph that has finished stops
costing compute, and graphs whose schedules differ (episodes, steps per episode, evaluation cadence,
chunk size) each follow their own.  The sweep ends with the last graph's last chunk.  On an accelerator
an off-policy graph with a warm-up has a second program for the chunks after it (``Train.after_warmup``):
then the host calls a second executable from the first call after every graph's warm-up.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

TRACE_COUNT = {"fused": 0}  # how many times a fused executable was traced (= compiled)
FILL = {np.dtype(np.float32): np.nan, np.dtype(np.int32): -1, np.dtype(np.bool_): False}


class Fused(NamedTuple):
    chunk: object  # jitted (carries, hparams, c) -> (carries, metrics per graph); carries donated
    num_chunks: tuple  # per graph
    after_warmup: object = None  # the same over each graph's ``Train.after_warmup`` where it has one
    switch_at: int = 0  # the first call ``after_warmup`` is right for (every graph's warm-up over)


def fuse(trains, num_chunks) -> Fused:
    """The graphs' ``Train.chunk`` s as one function of the call index ``c`` (an int32 scalar); where a graph
    has a program for after its warm-up (``Train.after_warmup``, an accelerator's), a second such function
    over those, for the host to call from ``switch_at`` on."""
    num_chunks = tuple(int(n) for n in num_chunks)

    def fused(chunks):
        def chunk(carries, hparams, c):
            TRACE_COUNT["fused"] += 1  # runs at trace time only
            out_carries, out_metrics = [], []
            for graph_chunk, carry, hp, n in zip(chunks, carries, hparams, num_chunks):
                shapes = jax.eval_shape(graph_chunk, carry, hp)[1]

                def idle(carry, hp, shapes=shapes):
                    return carry, jax.tree.map(lambda s: jnp.full(s.shape, FILL[np.dtype(s.dtype)], s.dtype), shapes)

                carry, metrics = jax.lax.cond(c < n, graph_chunk, idle, carry, hp)
                out_carries.append(carry)
                out_metrics.append(metrics)
            return tuple(out_carries), tuple(out_metrics)
        return jax.jit(chunk, donate_argnums=0)

    afters = [t for t in trains if t.after_warmup is not None]
    if not afters:
        return Fused(fused([t.chunk for t in trains]), num_chunks)
    return Fused(fused([t.chunk for t in trains]), num_chunks,
                 fused([t.chunk if t.after_warmup is None else t.after_warmup for t in trains]),
                 max(t.warmup_chunks for t in afters))
