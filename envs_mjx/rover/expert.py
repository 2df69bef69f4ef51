"""A scripted docking controller for the real rover, from its true pose (a baseline, not a learner).

It answers "can *any* policy dock from the thesis's start distribution?"
(issue 16): the rover drives to a point on the LED's beam in front of the
station, then along the beam, steering against its lateral offset, and
stops once its centre is over the pads (depth 0.10 m of 0.04-0.16 m, 4.2.6);
when its sensed velocity says it is jammed against a wall it backs off for
a few steps.  The wheel commands are ``(v - w, v + w)`` scaled into [-1, 1].
It sees the pose, which the learner never does: a docking rate below 1 says
how often the kinematics (sliding turns, sticky walls) defeat even an
informed driver.

Memory (one int per rover, 0 at the start): ``stage + 8 * timer``; stages
0 start, 1 to the approach point, 2 along the beam, 3 stopped, 4 backing off.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from envs_mjx.rover import geometry as geo
from envs_mjx.rover import sensors

YAW_IN = float(np.arctan2(geo.STATION_IN[1], geo.STATION_IN[0]))
APPROACH_DEPTH = -0.45  # the point on the beam axis to reach first, m in front of the opening
STOP_DEPTH = 0.10  # the pads span 0.04-0.16
START, APPROACH, ALONG, STOPPED, BACK = range(5)
BACK_STEPS, GRACE_STEPS = 6, 4  # steps backing off; steps after a start or a back-off without the jam test


def _wrap(a):
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def _wheels(v, w):
    a = jnp.stack([v - w, v + w])
    return a / jnp.maximum(1.0, jnp.max(jnp.abs(a)))


def action(pose, obs, memory):
    """``(wheel commands, next memory)`` for the real rover at ``pose`` sensing ``obs``."""
    stage, timer = memory % 8, memory // 8
    depth, lateral = sensors.station_coords(pose[:2])
    target = jnp.asarray(geo.STATION_OPENING + APPROACH_DEPTH * geo.STATION_IN, jnp.float32)
    to_target = target - pose[:2]
    dist = jnp.linalg.norm(to_target)
    e0 = _wrap(jnp.arctan2(to_target[1], to_target[0]) - pose[2])
    approach = _wheels(0.7 * jnp.clip(jnp.cos(e0), 0.2, 1.0) ** 3 * jnp.minimum(1.0, dist / 0.25),
                       jnp.clip(1.5 * e0, -1.0, 1.0))
    e1 = _wrap(YAW_IN - jnp.clip(4.0 * lateral, -0.6, 0.6) - pose[2])
    turning = jnp.abs(e1) > 0.3
    along = _wheels(jnp.where(turning, 0.0, 0.35), jnp.clip(jnp.where(turning, 1.5, 3.0) * e1, -1.0, 1.0))
    jammed = (jnp.linalg.norm(obs[3:5]) < 0.01) & (timer == 0) & ((stage == APPROACH) | (stage == ALONG))
    stage = jnp.select([stage == START, jammed, (stage == BACK) & (timer == 0),
                        (stage == APPROACH) & (dist < 0.12), (stage == ALONG) & (depth >= STOP_DEPTH)],
                       [APPROACH, BACK, APPROACH, ALONG, STOPPED], stage)
    timer = jnp.select([memory % 8 == START, jammed, (memory % 8 == BACK) & (stage == APPROACH)],
                       [GRACE_STEPS, BACK_STEPS, GRACE_STEPS], jnp.maximum(timer - 1, 0))
    act = jnp.select([stage == APPROACH, stage == ALONG, stage == BACK],
                     [approach, along, jnp.array([-0.5, -0.5])], jnp.zeros(2))
    return act.astype(jnp.float32), (stage + 8 * timer).astype(jnp.int32)
