"""Why the real rover does not learn to dock (issue 16): probes of reward, exploration and sensing.

    python -m benchmarks.rover_probes [reward] [explore] [length] [funnel] [observe] [clone] [--poses 2000]
                                      [--seed 0]

Kinematic backend, real rover, the thesis's start distribution (the rover's
reset, 4.4) unless a probe says otherwise; every draw from ``--seed``.

* ``reward``: how often the hybrid reward (eq. 4.2) is anything but -10 --
  the share of start poses that see the LED, of the floor from which a rover
  facing the LED sees it (fig. 4.19b), and the reward along the beam axis.
* ``explore``: how often table 4.1's OU noise (theta 0.3, sigma 0.3) docks on
  its own in 500 steps, from the thesis's start poses and from poses near
  the station's mouth; and how often the scripted expert
  (``envs_mjx/rover/expert.py``) still docks with that noise added.
* ``length``: whether 500 control steps (table 4.1) are enough: how many the
  scripted expert needs to dock from the thesis's start poses.
* ``funnel``: how precisely the rover must enter: driving straight in at half
  speed from 0.3 m in front of the opening with a lateral offset and a
  heading error, does it reach the pads?  Both backends (sticky walls in the
  kinematic one, sliding contacts in MJX).
* ``observe``: how well the sensed state (ranges, IR, compass) locates the
  rover in front of and inside the station: a 5-nearest-neighbour regression
  of its depth and lateral offset (station frame) from the sensors, on
  held-out poses, against always guessing the mean; and whether a wall just
  ahead can be told from the station (the IR value).
* ``clone``: can a policy of the sensed state alone (the learner's input) do
  what the expert does from the true pose?  An MLP (128/128, tanh output) is
  fitted (40 000 Adam steps) to the expert's actions on its own runs (200
  steps from half thesis, half curriculum starts), noiseless or driven
  through table 4.1's OU noise (DART, Laskey et al. 2017: the runs then show
  how the expert recovers), or to the executed, noisy actions; each clone
  drives greedily from the 200 held-out start poses of
  ``benchmarks/rover_docking.py`` for 500 steps.
"""
from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
import optax

import envs_mjx.rover as rover
from algorithms.networks import MLP
from benchmarks.rover_docking import POSE_SEED, rates, rollout, start_poses
from envs_mjx.rover import expert
from envs_mjx.rover import geometry as geo
from envs_mjx.rover import sensors

REAL = geo.BODIES["real"]
PARAMS = rover.default_params("real")
THETA, SIGMA = 0.3, 0.3  # table 4.1


def station_pose(depth, lateral, yaw_offset):
    xy = geo.STATION_OPENING + depth[:, None] * geo.STATION_IN + lateral[:, None] * geo.STATION_LEFT
    return jnp.asarray(np.concatenate([xy, (expert.YAW_IN + yaw_offset)[:, None]], 1), jnp.float32)


def near_mouth(n, rng, depth=(-0.6, -0.2), lateral=0.1, yaw=np.deg2rad(30)):
    """Poses in front of the station's opening, roughly facing in, clear of every wall."""
    poses = station_pose(rng.uniform(*depth, 4 * n), rng.uniform(-lateral, lateral, 4 * n),
                         rng.uniform(-yaw, yaw, 4 * n))
    ok = ~np.asarray(jax.vmap(lambda p: sensors.collides(p, REAL))(poses))
    return poses[np.flatnonzero(ok)[:n]]


def probe_reward(n, seed):
    poses = start_poses(n, seed)
    ir = np.asarray(jax.vmap(lambda p: sensors.ir_value(p, REAL))(poses))
    print(f"start poses seeing the LED (hybrid reward > -10): {np.mean(ir > 0):.3f} of {n}")
    cells = np.arange(0.05, geo.ARENA, 0.1)
    xs, ys = [a.ravel() for a in np.meshgrid(cells, cells)]
    facing = np.arctan2(geo.LED[1] - ys, geo.LED[0] - xs)
    grid = jnp.asarray(np.stack([xs, ys, facing], 1), jnp.float32)
    seen = np.asarray(jax.vmap(lambda p: sensors.ir_value(p, REAL))(grid)) > 0
    print(f"floor cells from which a rover facing the LED sees it: {seen.mean():.3f} of {len(xs)} (fig. 4.19b)")
    print("hybrid reward on the beam axis facing in, by depth of the rover's centre (m, station frame):")
    depths = np.array([-2.5, -2.0, -1.5, -1.0, -0.5, -0.25, 0.0, 0.04, 0.10, 0.16, 0.2])
    axis = station_pose(depths, np.zeros_like(depths), np.zeros_like(depths))
    obs = jax.vmap(lambda p: sensors.observe(p, jnp.zeros(2), REAL))(axis)
    r = jax.vmap(lambda o: rover.reward_hybrid(PARAMS, o, None, o, None))(obs)
    print("| depth | " + " | ".join(f"{d:+.2f}" for d in depths) + " |\n|---|" + "---:|" * len(depths))
    print("| reward | " + " | ".join(f"{v:.2f}" for v in np.asarray(r)) + " |")


def curriculum_starts(n, seed):
    """``n`` draws of the curriculum's training starts (``rover_curriculum``, issue 16)."""
    keys = jax.random.split(jax.random.PRNGKey(seed + 1), n)
    return jax.vmap(lambda k: sensors.curriculum_pose(k, REAL))(keys)


def noisy_rollout(poses, key, driver, steps=500, sigma=SIGMA):
    """``driver(pose, obs, memory) -> (action, memory)`` plus OU noise (theta 0.3, ``sigma``: table 4.1's) from
    ``poses``: per step ``[steps, n, ...]`` the charging flags, observations, the driver's actions and the
    executed (noisy, clipped) ones."""
    n = len(poses)

    def step(carry, k):
        state, obs, memory, x = carry
        a, memory = jax.vmap(driver)(state.pose, obs, memory)
        x = x + THETA * (0.0 - x) + sigma * jax.random.normal(k, x.shape)
        driven = jnp.clip(a + x, -1, 1)
        state, obs2, _ = jax.vmap(lambda s, a: rover.step(PARAMS, s, a, None))(state, driven)
        return (state, obs2, memory, x), (rover.charging_of(obs2.T), obs, a, driven)

    @jax.jit
    def run(poses, key):
        state, obs = jax.vmap(lambda p: rover.reset_to(PARAMS, p))(poses)
        init = (state, obs, jnp.zeros(n, jnp.int32), jnp.zeros((n, 2)))
        return jax.lax.scan(step, init, jax.random.split(key, steps))[1]

    return run(poses, key)


def probe_explore(n, seed):
    rng = np.random.default_rng(seed)
    key = jax.random.PRNGKey(seed)
    still = lambda pose, obs, m: (jnp.zeros(2), m)  # noqa: E731
    expert_driver = lambda pose, obs, m: expert.action(pose, obs, m)  # noqa: E731
    cases = [("OU noise alone, thesis start poses", start_poses(n, seed), still),
             ("OU noise alone, 0.2-0.6 m in front of the mouth, facing in +-30 deg", near_mouth(n, rng), still),
             ("OU noise alone, the curriculum's training starts", curriculum_starts(n, seed), still),
             ("expert alone, thesis start poses", start_poses(n, seed), None),
             ("expert + OU noise, thesis start poses", start_poses(n, seed), expert_driver)]
    print("| driver | poses | docked | stays charging |\n|---|---:|---:|---:|")
    for name, poses, driver in cases:
        if driver is None:
            charging, _ = rollout("kinematic", poses, 500, lambda o, p, m: expert.action(p, o, m))
        else:
            charging = noisy_rollout(poses, key, driver)[0]
        docked, stays = rates(charging)
        print(f"| {name} | {len(poses)} | {docked:.3f} | {stays:.3f} |")


def probe_length(n, seed):
    charging, _ = rollout("kinematic", start_poses(n, seed), 500, lambda o, p, m: expert.action(p, o, m))
    charging = np.asarray(charging)
    first = np.where(charging.any(0), charging.argmax(0) + 1, -1)
    steps = first[first > 0]
    print(f"the expert docks from {len(steps)} of {n} thesis start poses; control steps to dock: median "
          f"{np.median(steps):.0f}, 90th percentile {np.percentile(steps, 90):.0f}, max {steps.max()} (of 500)")


def probe_funnel(n, seed):
    del n, seed  # a fixed grid
    laterals = np.round(np.arange(-0.08, 0.0801, 0.01), 2)
    yaws = np.arange(-20, 21, 5)
    lat, yaw = [a.ravel() for a in np.meshgrid(laterals, yaws)]
    poses = station_pose(np.full(lat.shape, -0.3), lat, np.deg2rad(yaw))
    for backend in rover.BACKENDS:
        charging, _ = rollout(backend, poses, 40, lambda o, p, m: (jnp.array([0.5, 0.5]), m))
        docked = np.asarray(charging).any(0).reshape(len(yaws), len(laterals))
        print(f"\n{backend}: docked (#) or not (.) driving straight in; rows: heading error (deg), "
              "columns: lateral offset (cm)")
        print("       " + " ".join(f"{100 * v:+3.0f}" for v in laterals))
        for y, row in zip(yaws, docked):
            print(f"{y:+4d}   " + " ".join("  #" if d else "  ." for d in row))


def knn_rmse(train_x, train_y, test_x, test_y, k=5):
    d = ((test_x[:, None, :] - train_x[None]) ** 2).sum(-1)
    nearest = np.argsort(d, 1)[:, :k]
    return np.sqrt(((train_y[nearest].mean(1) - test_y) ** 2).mean(0))


def probe_observe(n, seed):
    rng = np.random.default_rng(seed)
    print("5-NN regression of the station-frame position from ranges, IR and compass (held-out RMSE, m; "
          "in brackets: guessing the mean):")
    print("| region | poses | depth RMSE | lateral RMSE |\n|---|---:|---:|---:|")
    for name, depth in (("in front of the mouth (depth -0.6..0)", (-0.6, 0.0)),
                        ("inside the station (depth 0..0.16)", (0.0, 0.16))):
        poses = near_mouth(5 * n, rng, depth=depth, lateral=0.12 if depth[0] < 0 else 0.07, yaw=np.deg2rad(40))
        obs = np.asarray(jax.vmap(lambda p: sensors.observe(p, jnp.zeros(2), REAL))(poses))
        x = obs[:, [0, 1, 2, 5, 6]]
        x = (x - x.mean(0)) / x.std(0)
        dl = np.asarray(jax.vmap(lambda p: jnp.stack(sensors.station_coords(p[:2])))(poses))
        split = len(x) * 4 // 5
        rmse = knn_rmse(x[:split], dl[:split], x[split:], dl[split:])
        base = dl[split:].std(0)
        print(f"| {name} | {len(x)} | {rmse[0]:.3f} ({base[0]:.3f}) | {rmse[1]:.3f} ({base[1]:.3f}) |")
    walls = start_poses(20 * n, seed)
    walls = np.asarray(jax.vmap(lambda p: sensors.observe(p, jnp.zeros(2), REAL))(walls))
    walls = walls[walls[:, 0] < 0.25]
    mouth = near_mouth(5 * n, rng, depth=(-0.15, 0.16), lateral=0.07, yaw=np.deg2rad(40))
    mouth = np.asarray(jax.vmap(lambda p: sensors.observe(p, jnp.zeros(2), REAL))(mouth))
    mouth = mouth[mouth[:, 0] < 0.25]
    print(f"\na wall < 0.25 m ahead: the IR value is > 0.5 for {(mouth[:, 2] > 0.5).mean():.3f} of {len(mouth)} poses "
          f"in the station's mouth facing in (+-40 deg) and for {(walls[:, 2] > 0.5).mean():.3f} of {len(walls)} "
          "thesis start poses (arena walls, the station's outside)")


def clone(obs, actions, key, iters=40_000, batch=256):
    """An MLP (128/128, tanh) fitted to ``actions`` from ``obs`` by Adam (lr 1e-3) on the squared error."""
    net = MLP(hidden=(128, 128), out=2, tanh_output=True)
    k_init, k_fit = jax.random.split(key)
    params = net.init(k_init, obs[0])
    opt = optax.adam(1e-3)

    @jax.jit
    def fit(params, key):
        def update(carry, k):
            params, state = carry
            i = jax.random.randint(k, (batch,), 0, len(obs))
            grads = jax.grad(lambda p: jnp.mean((net.apply(p, obs[i]) - actions[i]) ** 2))(params)
            updates, state = opt.update(grads, state)
            return (optax.apply_updates(params, updates), state), None

        return jax.lax.scan(update, (params, opt.init(params)), jax.random.split(key, iters))[0][0]

    return net, fit(params, k_fit)


def probe_clone(n, seed):
    key = jax.random.PRNGKey(seed)
    poses = jnp.concatenate([start_poses(n - n // 2, seed), curriculum_starts(n // 2, seed)])
    held_out = start_poses(200, POSE_SEED)
    print("| expert's runs | fitted to | samples | docked (200 held-out starts) | stays charging |\n"
          "|---|---|---:|---:|---:|")
    for runs, sigma, target in (("noiseless", 0.0, "its actions"), ("OU noise (table 4.1)", SIGMA, "its actions"),
                                ("OU noise (table 4.1)", SIGMA, "the executed actions")):
        _, obs, own, executed = noisy_rollout(poses, jax.random.fold_in(key, 1),
                                              lambda p, o, m: expert.action(p, o, m), 200, sigma)
        flat = lambda x: x.reshape(-1, x.shape[-1])  # noqa: E731
        obs = flat(obs)
        net, params = clone(obs, flat(own if target == "its actions" else executed), jax.random.fold_in(key, 2))
        charging, _ = rollout("kinematic", held_out, 500, lambda o, p, m: (net.apply(params, o), m))
        docked, stays = rates(charging)
        print(f"| {runs} | {target} | {len(obs)} | {docked:.3f} | {stays:.3f} |")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("probes", nargs="*", help="reward, explore, length, funnel, observe, clone (default: all)")
    p.add_argument("--poses", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    probes = {"reward": probe_reward, "explore": probe_explore, "length": probe_length, "funnel": probe_funnel,
              "observe": probe_observe, "clone": probe_clone}
    for name in args.probes or probes:
        if name not in probes:
            p.exit(2, f"error: unknown probe {name!r}: allowed are {', '.join(probes)}\n")
        print(f"\n## {name} (kinematic backend, real rover, {args.poses} poses, seed {args.seed})")
        probes[name](args.poses, args.seed)


if __name__ == "__main__":
    main()
