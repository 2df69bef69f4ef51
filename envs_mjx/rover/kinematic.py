"""The kinematic backend: the rover as a planar rigid body moved by its commands, for fast sweeps.

Per control step (0.1 s) in ``substeps`` Euler steps:

* simple agent: forward speed ``a0 * V_MAX``, turn rate ``a1 * W_MAX`` (forces
  "directly applied", 4.2.1, reaching their steady speed at once);
* real agent: wheel commands ``(a0, a1)`` (left, right; +1 full speed forward),
  ``v = V_MAX (a0 + a1) / 2``, ``w = V_MAX (a1 - a0) / TRACK``; the wheels are
  longitudinally offset, so a turn drags them sideways: with slip factor ``s``
  the turn keeps ``1 - s`` of its rate and the body slides sideways at
  ``-s * w * OFFSET`` (``s`` is calibrated against the MJX model, whose
  wheels slip by friction: ``tests/test_rover.py``, ``benchmarks/RESULTS.md``).

A substep whose new footprint would overlap a wall is not taken and the
rover stops there (no penetration; a rectangle can jam).  The sensed velocity
is the body-frame velocity actually achieved.
"""
from __future__ import annotations

import jax.numpy as jnp

from envs_mjx.rover import geometry as geo
from envs_mjx.rover import sensors

V_MAX = 0.5  # m/s
W_MAX = jnp.pi  # rad/s, simple agent
TRACK = 0.14  # m between the real agent's wheels
OFFSET = 0.02  # m, each wheel's longitudinal offset from the centre
DT = 0.1  # s per control step


def body_velocity(kind: str, action, slip):
    """Commanded body-frame velocity ``(vx, vy)`` and turn rate ``w``."""
    a = jnp.clip(action, -1.0, 1.0)
    if kind == "simple":
        return jnp.stack([a[0] * V_MAX, 0.0]), a[1] * W_MAX
    w = V_MAX * (a[1] - a[0]) / TRACK
    return jnp.stack([V_MAX * (a[0] + a[1]) / 2, -slip * w * OFFSET]), (1.0 - slip) * w


def step(pose, action, kind: str, slip, substeps: int):
    """New pose and achieved body-frame velocity after one control step."""
    body = geo.BODIES[kind]
    v_cmd, w = body_velocity(kind, action, slip)
    dt = DT / substeps
    start = pose
    for _ in range(substeps):
        moved = pose + dt * jnp.concatenate([sensors.rotate(v_cmd, pose[2]), w[None]])
        pose = jnp.where(sensors.collides(moved, body), pose, moved)
    world_velocity = (pose[:2] - start[:2]) / DT
    return pose, sensors.rotate(world_velocity, -pose[2])
