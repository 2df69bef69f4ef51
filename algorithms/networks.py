"""Multilayer perceptrons used by every learner (thesis 3.3, table 3.1).

Hidden layers are ReLU; weights start Glorot-uniform with zero biases, Keras's
defaults, which the thesis's Keras models used.
"""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp

from sles_jax.declare import Field

FIELDS = (  # the map every network input goes through (obs || goal)
    Field("input_scale", 1.0, "network input x -> input_scale * x + input_shift (bits as +-1: 2, -1)"),
    Field("input_shift", 0.0, "see input_scale"),
)


def input_map(x, hp):
    """``input_scale * x + input_shift``: the HER paper normalises inputs by running mean and std; for
    uniformly random bits that converges to ``2 x - 1``, which this fixed, exportable map gives exactly."""
    return hp.input_scale * x.astype(jnp.float32) + hp.input_shift


def dense(size: int) -> nn.Dense:
    """A Keras-initialised dense layer."""
    return nn.Dense(size, kernel_init=nn.initializers.glorot_uniform())


class MLP(nn.Module):
    """``hidden`` ReLU layers, then a linear (or tanh) output of size ``out``."""

    hidden: Sequence[int]
    out: int
    tanh_output: bool = False

    @nn.compact
    def __call__(self, x):
        x = x.astype(jnp.float32)
        for size in self.hidden:
            x = nn.relu(dense(size)(x))
        x = dense(self.out)(x)
        return jnp.tanh(x) if self.tanh_output else x
