"""The MuJoCo MJX backend: the rover's MJCF (``simple.xml`` / ``real.xml``) stepped by MJX's JAX implementation.

The control step is ``substeps`` physics steps of 0.02 s with the action as
actuator controls (simple: forward force and turn; real: two wheel torques).
The pose is read from the planar joints, the body-frame velocity from their
velocities, and the range finders cast MJX rays (``mjx.ray``) against the
walls (geom group 0, the rover itself excluded); the IR receiver and the
charging flag use the same pose-based models as the kinematic backend
(``sensors.py``).  Only spheres, boxes and planes are used: in MJX's JAX
implementation cylinders neither collide with boxes nor are seen by rays.
"""
from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from envs_mjx.rover import geometry as geo
from envs_mjx.rover import sensors

HERE = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=None)
def model(kind: str):
    """``(mujoco.MjModel, mjx.Model, rest mjx.Data)`` for a rover kind, loaded once."""
    import mujoco
    from mujoco import mjx

    m = mujoco.MjModel.from_xml_path(str(HERE / f"{kind}.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with jax.ensure_compile_time_eval():  # concrete arrays even when first asked for inside a trace
        return m, mjx.put_model(m, impl="jax"), mjx.put_data(m, d, impl="jax")


def joint_indices(kind: str) -> dict:
    m = model(kind)[0]
    return {name: int(m.joint(name).qposadr[0]) for name in ("x", "y", "yaw")} | \
           {f"v_{name}": int(m.joint(name).dofadr[0]) for name in ("x", "y", "yaw")}


def pose_of(kind: str, qpos):
    j = joint_indices(kind)
    return jnp.stack([qpos[j["x"]], qpos[j["y"]], qpos[j["yaw"]]])


def reset(kind: str, pose):
    """Rest state with the rover at ``pose`` (its planar joints set, everything else at rest)."""
    _, _, rest = model(kind)
    j = joint_indices(kind)
    qpos = rest.qpos.at[j["x"]].set(pose[0]).at[j["y"]].set(pose[1]).at[j["yaw"]].set(pose[2])
    return rest.replace(qpos=qpos, qvel=jnp.zeros_like(rest.qvel), ctrl=jnp.zeros_like(rest.ctrl))


def step(kind: str, data, action, substeps: int):
    """``substeps`` physics steps with ``action`` as controls; returns data, pose and body-frame velocity."""
    from mujoco import mjx

    _, mx, _ = model(kind)
    data = data.replace(ctrl=jnp.clip(action, -1.0, 1.0))
    data = jax.lax.fori_loop(0, substeps, lambda _, d: mjx.step(mx, d), data)
    j = joint_indices(kind)
    pose = pose_of(kind, data.qpos)
    world_velocity = jnp.stack([data.qvel[j["v_x"]], data.qvel[j["v_y"]]])
    return data, pose, sensors.rotate(world_velocity, -pose[2])


def ranges(kind: str, pose):
    """Range finders by MJX ray casting against the walls (static geoms of group 0), capped at RANGE_MAX."""
    from mujoco import mjx

    m, mx, rest = model(kind)
    body = geo.BODIES[kind]
    rover = m.body("rover").id
    height = 0.05

    def one(point, direction):
        origin = jnp.concatenate([sensors.to_world(pose, point), jnp.array([height])])
        d = sensors.rotate(jnp.asarray(direction, jnp.float32), pose[2])
        dist, _ = mjx.ray(mx, rest, origin, jnp.concatenate([d, jnp.zeros(1)]), geomgroup=(1, 0, 0, 0, 0, 0),
                          flg_static=True, bodyexclude=rover)
        return jnp.where(dist < 0, geo.RANGE_MAX, jnp.minimum(dist, geo.RANGE_MAX))

    return jnp.stack([one(p, d) for p, d in body.rangers])


def wall_geoms(kind: str) -> dict:
    """``name: (centre xy, half sizes xy, yaw)`` of the MJCF's walls, for checking against ``geometry.py``."""
    m = model(kind)[0]
    import mujoco

    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    out = {}
    for g in range(m.ngeom):
        name = m.geom(g).name
        if name.startswith(("wall_", "station_")):
            xmat = d.geom_xmat[g].reshape(3, 3)
            out[name] = (d.geom_xpos[g][:2].copy(), m.geom_size[g][:2].copy(), float(np.arctan2(xmat[1, 0], xmat[0, 0])))
    return out
