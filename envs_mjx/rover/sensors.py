"""The rover's sensor models (thesis 4.2.2-4.2.6), as pure JAX functions of a planar pose.

A pose is ``(x, y, yaw)`` in the arena frame; body-frame points are rotated
and shifted by it.  Both backends use these, so the backends differ only in
how the pose moves (and the MJX backend casts its range-finder rays in MJX).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs_mjx.rover import geometry as geo

_BOXES = geo.wall_boxes()
BOX_CENTRES = np.array([c for c, _, _ in _BOXES], np.float32)
BOX_HALVES = np.array([h for _, h, _ in _BOXES], np.float32)
BOX_YAWS = np.array([y for _, _, y in _BOXES], np.float32)


def rotate(v, yaw):
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def to_world(pose, point):
    """A body-frame point in the arena frame."""
    return pose[:2] + rotate(jnp.asarray(point, jnp.float32), pose[2])


def ray_distance(origin, direction):
    """Distance from ``origin`` along unit ``direction`` to the nearest wall face, capped at ``RANGE_MAX`` (4.2.2)."""
    o = rotate(origin - BOX_CENTRES, -BOX_YAWS)  # [boxes, 2] in each box's frame
    d = rotate(jnp.broadcast_to(direction, BOX_CENTRES.shape), -BOX_YAWS)
    safe = jnp.where(jnp.abs(d) < 1e-9, 1e-9, d)
    t1, t2 = (-BOX_HALVES - o) / safe, (BOX_HALVES - o) / safe
    near = jnp.max(jnp.minimum(t1, t2), -1)
    far = jnp.min(jnp.maximum(t1, t2), -1)
    hit = (far >= jnp.maximum(near, 0.0))
    t = jnp.maximum(near, 0.0)  # the entry point; 0 if the sensor is inside a wall
    return jnp.minimum(jnp.min(jnp.where(hit, t, jnp.inf)), geo.RANGE_MAX)


def ranges(pose, body: geo.Body):
    """Every range finder's reading, front first."""
    return jnp.stack([ray_distance(to_world(pose, p), rotate(jnp.asarray(d, jnp.float32), pose[2]))
                      for p, d in body.rangers])


def ir_value(pose, body: geo.Body):
    """Eq. 4.1 for the receiver at the rover's front, clipped to [0, 1] as the reward uses it (4.3).

    angle: between the receiver's facing (the rover's heading) and the direction to the LED; 0 beyond
    70 degrees.  distance: receiver to LED.  displacement: the receiver's distance from the LED's beam
    axis.  Outside the LED's narrow emission cone (20 degrees half-angle, 4.2.3) nothing is received.
    """
    receiver = to_world(pose, body.receiver)
    to_led = jnp.asarray(geo.LED, jnp.float32) - receiver
    distance = jnp.linalg.norm(to_led)
    facing = jnp.stack([jnp.cos(pose[2]), jnp.sin(pose[2])])
    cos_angle = jnp.dot(facing, to_led) / jnp.maximum(distance, 1e-9)
    beam = -jnp.asarray(geo.STATION_IN, jnp.float32)
    along = jnp.dot(-to_led, beam)
    displacement = jnp.abs(jnp.dot(-to_led, jnp.asarray(geo.STATION_LEFT, jnp.float32)))
    in_cone = (along > 0) & (jnp.arctan2(displacement, along) <= geo.LED_HALF_ANGLE)
    value = cos_angle - 0.75 * displacement - distance / 10.0
    seen = in_cone & (cos_angle >= jnp.cos(geo.IR_CUTOFF))
    return jnp.where(seen, jnp.clip(value, 0.0, 1.0), 0.0)


def station_coords(point):
    """``(depth, lateral)`` of an arena point in the station frame (depth 0 = the opening)."""
    rel = point - jnp.asarray(geo.STATION_OPENING, jnp.float32)
    return jnp.dot(rel, jnp.asarray(geo.STATION_IN, jnp.float32)), jnp.dot(rel, jnp.asarray(geo.STATION_LEFT,
                                                                                          jnp.float32))


def _on_pad(point, lateral_range):
    depth, lateral = station_coords(point)
    return ((depth >= geo.PAD_DEPTH[0]) & (depth <= geo.PAD_DEPTH[1]) &
            (lateral >= lateral_range[0]) & (lateral <= lateral_range[1]))


def charging(pose, body: geo.Body):
    """Both pad pairs touch (4.2.6): the rover's left pad on the + pad and its right pad on the - pad."""
    left, right = (to_world(pose, p) for p in body.pads)
    return _on_pad(left, geo.PLUS_PAD) & _on_pad(right, geo.MINUS_PAD)


def inside_station(point, margin: float = 0.0):
    """Whether an arena point lies in the station's box (grown by ``margin``)."""
    depth, lateral = station_coords(point)
    return (depth >= -margin) & (depth <= geo.STATION_DEPTH + geo.STATION_WALL + margin) & \
        (jnp.abs(lateral) <= geo.STATION_WIDTH / 2 + geo.STATION_WALL + margin)


def collides(pose, body: geo.Body):
    """Whether the rover's footprint overlaps a wall (the kinematic backend's contact test)."""
    points = pose[:2] + rotate(jnp.asarray(body.outline, jnp.float32), pose[2])  # [k, 2]
    rel = rotate(points[:, None, :] - BOX_CENTRES[None], -BOX_YAWS[None])  # [k, boxes, 2]
    return jnp.any(jnp.all(jnp.abs(rel) <= BOX_HALVES[None], -1))


def compass(yaw):
    """The magnetometer's horizontal field in the rover's frame, for a field along the arena's +x (4.2.5)."""
    return jnp.stack([jnp.cos(yaw), -jnp.sin(yaw)])


def observe(pose, body_velocity, body: geo.Body):
    """The sensed state (thesis 4.3): ranges, IR, vx, vy, compass x, compass y, charging flag."""
    return jnp.concatenate([ranges(pose, body), ir_value(pose, body)[None], body_velocity, compass(pose[2]),
                            charging(pose, body).astype(jnp.float32)[None]]).astype(jnp.float32)


def noisy(obs, body: geo.Body, noise, key):
    """``obs`` with Gaussian sensor noise of std ``noise`` = (range finders in m, IR value, velocity in m/s):
    ranges kept in [0, RANGE_MAX], the IR value in [0, 1]; the compass and the charging flag exact."""
    n = len(body.rangers)
    eps = jax.random.normal(key, obs.shape)
    scale = jnp.concatenate([jnp.full((n,), noise[0]), noise[1:2], jnp.full((2,), noise[2]),
                             jnp.zeros(obs.shape[0] - n - 3)])
    out = obs + scale * eps
    out = out.at[:n].set(jnp.clip(out[:n], 0.0, geo.RANGE_MAX)).at[n].set(jnp.clip(out[n], 0.0, 1.0))
    return out.astype(obs.dtype)


def observe_parts(obs, body: geo.Body) -> dict:
    """Named entries of an observation vector."""
    k = len(body.rangers)
    return {"ranges": obs[:k], "ir": obs[k], "velocity": obs[k + 1:k + 3], "compass": obs[k + 3:k + 5],
            "charging": obs[k + 5]}


def _first_valid(poses, ok):
    fallback = jnp.array([geo.ARENA / 3, geo.ARENA / 3, 0.0])
    return jnp.where(jnp.any(ok), poses[jnp.argmax(ok)], fallback)


def random_pose(key, body: geo.Body, candidates: int = 16):
    """A uniform pose on the floor, clear of walls and never inside the station (first valid of candidates)."""
    k_xy, k_yaw = jax.random.split(key)
    margin = 0.15
    xy = jax.random.uniform(k_xy, (candidates, 2), minval=margin, maxval=geo.ARENA - margin)
    yaw = jax.random.uniform(k_yaw, (candidates,), minval=-jnp.pi, maxval=jnp.pi)
    poses = jnp.concatenate([xy, yaw[:, None]], 1)
    ok = jax.vmap(lambda p: ~inside_station(p[:2], margin=0.12) & ~collides(p, body))(poses)
    return _first_valid(poses, ok)


DOCKED_DEPTH = 0.10  # the rover's centre over the middle of the pads (0.04-0.16 m deep in the station)


def curriculum_pose(key, body: geo.Body, candidates: int = 16):
    """A training start between docked and a thesis start (issue 16; a reverse curriculum, Florensa et al. 2017,
    in one draw): difficulty ``u`` uniform in [0, 1], the pose ``u`` of the way from the rover docked (centred on
    the pads, facing in) to a pose of :func:`random_pose` (position on the straight line, heading turned by
    ``u`` times the difference); the first of ``candidates`` clear of walls."""
    k_u, k_far = jax.random.split(key)
    u = jax.random.uniform(k_u, (candidates, 1))
    far = jax.vmap(lambda k: random_pose(k, body))(jax.random.split(k_far, candidates))
    docked = jnp.asarray([*(geo.STATION_OPENING + DOCKED_DEPTH * geo.STATION_IN),
                          np.arctan2(geo.STATION_IN[1], geo.STATION_IN[0])], jnp.float32)
    turn = jnp.arctan2(jnp.sin(far[:, 2] - docked[2]), jnp.cos(far[:, 2] - docked[2]))
    poses = jnp.concatenate([docked[:2] + u * (far[:, :2] - docked[:2]), (docked[2] + u[:, 0] * turn)[:, None]], 1)
    return _first_valid(poses, ~jax.vmap(lambda p: collides(p, body))(poses))
