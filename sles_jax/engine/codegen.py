"""How the training graph is lowered for the CPU (issue 19).

JAX lowers the Threefry-2x32 hash behind every ``jax.random`` draw to a
five-trip ``while`` loop on the CPU (its other backends get the unrolled
rounds).  A training step draws a dozen times per agent, so at small agent
counts those tiny loops -- each trip a few dispatched kernels -- are a sizable
share of the step (``benchmarks/breakdown.py``).  ``unroll_threefry()`` gives
the CPU the unrolled lowering: the same 20 rounds on the same integers, so
every draw is bit-identical and only the kernel count changes.  It uses a JAX
internal and does nothing where that internal has moved.
"""
from __future__ import annotations


def unroll_threefry() -> bool:
    """Register JAX's unrolled Threefry lowering for the CPU; returns whether it could."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32
        rule, primitive = threefry2x32._threefry2x32_lowering_rule, threefry2x32.threefry2x32_p
    except (ImportError, AttributeError):
        return False
    mlir.register_lowering(primitive, rule, platform="cpu")
    return True
