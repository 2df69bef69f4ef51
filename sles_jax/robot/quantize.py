"""Int8 weights for the embedded policy (thesis 5.1): one scale per output unit, calibrated on inputs.

Rounding every weight to its column's grid (``W ~ q * s``, ``s`` = the
column's largest |w| / 127) moves the batch-size agents' Q-values by about
0.02, and on bit-flip many actions are near-tied -- flipping any wrong bit is
worth about the same, so the top two Q-values differ by less than 0.002 on
2 % of states -- so 6-14 % of greedy actions changed (almost always to
another wrong bit's flip: measured in ``benchmarks/export_int8.py``).  The
error, not the scales' granularity, is what to shrink, and it is the
*network outputs'* error on the inputs the policy sees that matters, not the
weights'.  So, given calibration inputs (observations drawn over the
environment's range), each layer in turn, fed what the already quantised
layers before it compute (``Z``), with the float network's pre-activations
``T`` as the target:

1. is refitted: the float kernel that maps ``Z`` best to ``T`` (least
   squares, ridge-pulled towards the trained kernel), so it makes up for the
   errors of the layers before it (for the first layer it is the kernel);
2. is rounded by GPTQ (Frantar et al., 2023): one input row at a time, the
   inputs with the largest second moment first, the rounding error pushed
   onto the rows not yet rounded so as to minimise ``||Z W - Z W_q||^2``
   (through the inverse of ``H = Z^T Z``, damped by 1 % of its mean
   diagonal), then polished by coordinate descent on that same error --
   for every candidate grid ``max|w| / m``, ``m`` in 64..127, keeping per
   output unit the grid with the smallest error (the first layer has only n
   inputs: a finer grid can fit them better than the largest one's);
3. takes per output unit the scale and bias that fit ``T`` best by least
   squares (so errors do not add up from layer to layer).

Everything stays weight-only int8: activations are float32, as in the C code.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

DAMP = 0.01
STEPS = np.arange(64, 128)  # candidate grids: a column's largest |w| is m steps of its scale
SWEEPS = 4
RIDGE = 1e-2  # of the refit towards the float kernel, relative to the inputs' mean second moment


class Int8Layer(NamedTuple):
    q: np.ndarray  # int8 [in, out]
    scale: np.ndarray  # float32 [out]: weight = q * scale
    bias: np.ndarray  # float32 [out]


def gptq(w: np.ndarray, h: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Integer weights ``q`` (|q| <= 127) for ``w`` [in, out] with per-column ``scale``, GPTQ-rounded for ``h``."""
    n = h.shape[0]
    order = np.argsort(-np.diag(h), kind="stable")  # the inputs that matter most first ("act order")
    h = h[np.ix_(order, order)]
    dead = np.diag(h) == 0  # inputs that are always 0: their weights do not matter
    h[dead, dead] = 1.0
    h += DAMP * np.mean(np.diag(h)) * np.eye(n)
    u = np.linalg.cholesky(np.linalg.inv(h)).T  # upper triangular, u^T u = h^-1
    w = w[order].astype(np.float64)
    q = np.zeros_like(w)
    for i in range(n):
        q[i] = np.clip(np.round(w[i] / scale), -127, 127)
        err = (w[i] - q[i] * scale) / u[i, i]
        w[i + 1:] -= np.outer(u[i, i + 1:], err)
    out = np.empty_like(q)
    out[order] = q
    return out


def refine(w: np.ndarray, q: np.ndarray, h: np.ndarray, scale: np.ndarray, sweeps: int = SWEEPS) -> np.ndarray:
    """Coordinate descent from GPTQ's ``q``: move each weight by the whole steps that lower
    ``(w - q s)^T h (w - q s)`` most with the others held, until no weight moves."""
    q = q.copy()
    g = h @ (w - q * scale)  # minus half the gradient of the error, per column
    for _ in range(sweeps):
        moved = False
        for i in np.flatnonzero(np.diag(h) > 0):
            step = np.clip(q[i] + np.round(g[i] / (scale * h[i, i])), -127, 127) - q[i]
            if step.any():
                q[i] += step
                g -= np.outer(h[:, i], step * scale)
                moved = True
        if not moved:
            break
    return q


def quantize_layer(w: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(q, scale)`` for kernel ``w`` [in, out] on inputs ``x`` [samples, in]: GPTQ with the best grid per column."""
    h = x.T.astype(np.float64) @ x
    top = np.abs(w).max(axis=0).astype(np.float64)
    top = np.where(top > 0, top, 1.0)
    scales = (top[None, :] / STEPS[:, None]).ravel()  # every candidate of every column, side by side
    tiled = np.tile(w, (1, len(STEPS))).astype(np.float64)
    q = refine(tiled, gptq(tiled, h, scales), h, scales)
    r = tiled - q * scales
    err = np.einsum("ij,ik,kj->j", r, h, r).reshape(len(STEPS), -1)
    best = np.argmin(err, axis=0)
    cols = best * w.shape[1] + np.arange(w.shape[1])
    return q[:, cols].astype(np.int8), scales[cols].astype(np.float32)


def calibrated(kernels: list, biases: list, x: np.ndarray) -> list[Int8Layer]:
    """Every layer quantised on calibration inputs ``x`` (network inputs), as the module docstring says."""
    exact, approx = np.asarray(x, np.float64), np.asarray(x, np.float64)
    out = []
    for i, (w, b) in enumerate(zip(kernels, biases)):
        target = exact @ w + b  # the float network's pre-activations
        a = approx.T @ approx
        ridge = RIDGE * np.mean(np.diag(a)) * np.eye(len(a))
        fitted = np.linalg.solve(a + ridge, approx.T @ (target - b) + ridge @ w)  # = w for the first layer
        q, scale = quantize_layer(fitted, approx)
        z = approx @ q.astype(np.float64)
        zc, tc = z - z.mean(0), target - target.mean(0)
        gain = (zc * tc).sum(0) / np.maximum((zc * zc).sum(0), 1e-30)
        scale = np.where(gain > 0, gain, scale)  # least squares per output unit: target ~ scale z + bias
        bias = target.mean(0) - scale * z.mean(0)
        out.append(Int8Layer(q, scale.astype(np.float32), bias.astype(np.float32)))
        exact, approx = target, z * out[-1].scale.astype(np.float64) + out[-1].bias
        if i < len(kernels) - 1:
            exact, approx = np.maximum(exact, 0), np.maximum(approx, 0)
    return out


def forward(layers: list[Int8Layer], x: np.ndarray) -> np.ndarray:
    """The int8 network's last-layer outputs in float32, as the C code computes them."""
    x = np.asarray(x, np.float32)
    for i, layer in enumerate(layers):
        x = (x @ layer.q.astype(np.float32)) * layer.scale + layer.bias
        if i < len(layers) - 1:
            x = np.maximum(x, 0)
    return x


def forward_float(kernels: list, biases: list, x: np.ndarray) -> np.ndarray:
    """The float32 network's last-layer outputs."""
    x = np.asarray(x, np.float32)
    for i, (w, b) in enumerate(zip(kernels, biases)):
        x = x @ w + b
        if i < len(kernels) - 1:
            x = np.maximum(x, 0)
    return x
