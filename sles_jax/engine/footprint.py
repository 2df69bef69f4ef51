"""A whole learner's footprint: what the robot would hold to learn on board (thesis 5.1's future work).

Chapter 5: "the memory of the selected method should be drastically reduced,
with the aim of fitting on a small memory of a resource-limited system" -- the
network's size, "the bit length of the weights and biases", "the minimum number
of transitions to be stored in the replay memory".  Per agent, exactly from
the shapes of its graph's state (``jax.eval_shape`` of ``init``), in bytes:

* ``acting``: the acting network the robot runs (the learner's
  ``acting_network``, with PPO's input bounds; what ``sles_jax.export`` writes);
* ``networks``: every network the learner keeps (online and target: the
  learner state's ``params`` and ``target``);
* ``optimizer``: every other field of the learner state -- optimizer states
  (the ``*opt`` fields), counters, SAC's learned log-temperature -- as stored
  at every precision (training needs them);
* ``replay``: the replay memory as allocated -- slots x one stored
  transition, with PPROP/PRANK's priorities and sum trees.

Per precision of the weights (``PRECISIONS``): float32 (4 B a weight);
int8 (1 B a kernel entry and one float32 scale per output unit, biases
float32: ``robot/quantize.py``'s layout); int4 (two kernel entries a byte,
the same scales).  ``total_<precision>`` = networks at that precision +
optimizer + replay; ``acting_<precision>`` alone is what the exported policy
needs.
"""
from __future__ import annotations

import math

import jax
import numpy as np

PRECISIONS = ("float32", "int8", "int4")
KERNEL_BITS = {"float32": 32, "int8": 8, "int4": 4}
NETWORK_FIELDS = ("params", "target")


def leaf_bytes(x) -> int:
    return int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize


def weight_bytes(tree, precision: str) -> int:
    """Bytes of a network's weights at ``precision``: a flax ``kernel`` ``[in, out]`` as ``in x out`` entries of
    its bits (rounded up to a byte) plus float32 scales per output unit where quantised; everything else (biases,
    PPO's log-std and observation statistics) as it is.  A stack of kernels (TD3's and SAC's twin critics,
    ``[2, in, out]``) counts as that many kernels."""
    total = 0
    for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]:
        if precision != "float32" and getattr(path[-1], "key", None) == "kernel":
            kernels = int(np.prod(x.shape[:-2]))
            entries = x.shape[-2] * x.shape[-1]
            total += kernels * (math.ceil(entries * KERNEL_BITS[precision] / 8) + 4 * x.shape[-1])
        else:
            total += leaf_bytes(x)
    return total


def of_learner(learner_module, learner_state) -> dict[str, int]:
    """One agent's learner state (abstract or concrete, no agent axis): acting network and networks per
    precision, optimizer bytes."""
    fields = learner_state._asdict()
    networks = {k: v for k, v in fields.items() if k in NETWORK_FIELDS}
    rest = [v for k, v in fields.items() if k not in NETWORK_FIELDS]
    acting = jax.eval_shape(learner_module.acting_network, learner_state.params)  # PPO's: with its input bounds
    out = {"optimizer": sum(leaf_bytes(x) for x in jax.tree.leaves(rest))}
    for p in PRECISIONS:
        out[f"acting_{p}"] = weight_bytes(acting, p)
        out[f"networks_{p}"] = weight_bytes(networks, p)
    return out


def of_graph(static, abstract_carry) -> dict[str, int]:
    """Every column of one agent of the graph (all its agents have the same shapes)."""
    per_agent = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), abstract_carry.agents)
    out = of_learner(static.learner, per_agent.learner)
    out["replay"] = sum(leaf_bytes(x) for x in jax.tree.leaves(per_agent.replay))
    for p in PRECISIONS:
        out[f"total_{p}"] = out[f"networks_{p}"] + out["optimizer"] + out["replay"]
    return {f"bytes_{k}": v for k, v in out.items()}
