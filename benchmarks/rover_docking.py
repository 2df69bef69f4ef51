"""Docking rate of a rover from the thesis's start distribution (issue 16), kinematic and MJX.

    python -m benchmarks.rover_docking --expert [--poses 200] [--backend kinematic mjx]
    python -m benchmarks.rover_docking RUN_DIR [RUN_DIR ...] [--agents 0 1 2] [--poses 200]

Start poses: ``--poses`` draws of the rover's own reset (uniform position and
heading, never inside the station, thesis 4.4) from ``--pose-seed`` (default
20 161, a key no training run uses: training resets come from each agent's
own seed stream).  Each start pose runs ``--steps`` (500, table 4.1) greedy
control steps; all poses are one vmapped ``lax.scan``.  *Docked*: both pads
on the station's pads (table 4.1's success, the charging flag) at some step;
*stays*: still charging at the last step.  ``--expert`` drives the scripted
controller of ``envs_mjx/rover/expert.py`` (true pose), else every agent of
every run directory drives its saved greedy policy (``load_policy``) from
its sensed state, real and simple rovers alike (``--agents`` picks; by
default every real-rover agent, or every agent of a run with none): each
from the start poses of its own rover's reset.  Prints one Markdown row per
(policy, backend).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

import envs_mjx.rover as rover
from envs_mjx.rover import expert
from sles_jax import configure
from sles_jax.engine.config import ConfigError
from sles_jax.engine.results import device_description

POSE_SEED = 20_161


def start_poses(n: int, seed: int = POSE_SEED, agent: str = "real"):
    """``n`` start poses of ``agent``'s reset distribution, from a key of their own."""
    params = rover.default_params(agent)
    states, _ = jax.vmap(lambda k: rover.reset(params, k))(jax.random.split(jax.random.PRNGKey(seed), n))
    return states.pose


def rollout(backend: str, poses, steps: int, act, slip: float = 0.8, agent: str = "real"):
    """Charging flags ``[steps, n]`` and final poses of ``act(obs, pose, memory) -> (action, memory)`` from
    ``poses`` (memory starts at 0: the expert's stage; a learned policy ignores it)."""
    params = rover.default_params(agent, backend, slip=slip)

    def one_step(carry, _):
        state, obs, memory = carry
        a, memory = jax.vmap(act)(obs, state.pose, memory)
        state, obs, _ = jax.vmap(lambda s, a: rover.step(params, s, a, None))(state, a)
        return (state, obs, memory), rover.charging_of(obs.T)

    @jax.jit
    def run(poses):  # the poses split over the devices (a CPU device per core: sles_jax.configure)
        state, obs = jax.vmap(lambda pose: rover.reset_to(params, pose))(poses)
        (state, _, _), charging = jax.lax.scan(one_step, (state, obs, jnp.zeros(len(poses), jnp.int32)), None,
                                               length=steps)
        return charging, state.pose

    devices = jax.devices()
    if len(poses) % len(devices) == 0:
        poses = jax.device_put(poses, NamedSharding(Mesh(np.array(devices), ("poses",)), PartitionSpec("poses")))
    return run(poses)


def rates(charging) -> tuple[float, float]:
    charging = np.asarray(charging)
    return float(charging.any(0).mean()), float(charging[-1].mean())


def policy_act(policy):
    """A traceable ``act`` for :func:`rollout` from a ``load_policy`` policy."""
    goal = jnp.asarray(policy.default_goal)
    return lambda obs, pose, memory: (policy.traced(obs, goal), memory)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="*", help="run directories with saved rover agents")
    p.add_argument("--expert", action="store_true", help="the scripted controller (true pose) instead")
    p.add_argument("--agents", type=int, nargs="+", help="agent indices (default: every real-rover agent)")
    p.add_argument("--poses", type=int, default=200)
    p.add_argument("--pose-seed", type=int, default=POSE_SEED)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--backend", nargs="+", default=["kinematic", "mjx"], choices=rover.BACKENDS)
    args = p.parse_args(argv)
    configure()  # a CPU device per core, before JAX starts
    try:
        if not args.expert and not args.runs:
            raise ConfigError("give run directories or --expert")
        if args.poses < 1 or args.steps < 1:
            raise ConfigError(f"invalid --poses {args.poses} / --steps {args.steps}: must be >= 1")
        drivers = [("expert", lambda o, pose, m: expert.action(pose, o, m), 0.8, "real")] if args.expert else []
        from sles_jax.engine import results
        from sles_jax.robot.policy import load_policy

        for run in args.runs:
            meta = results.read_config(Path(run))
            rovers = [i for i, a in enumerate(meta["agents"]) if a["env"] == "rover"]
            real = [i for i in rovers if meta["agents"][i]["rover_agent"] == "real"]
            for i in args.agents if args.agents is not None else (real or rovers):
                policy = load_policy(run, i)
                if policy.config.env != "rover":
                    raise ConfigError(f"invalid agent {i} of {run}: not a rover agent")
                drivers.append((f"{Path(run).name} agent {i} ({policy.config.rover_agent}, seed "
                                f"{policy.config.seed})", policy_act(policy), policy.config.rover_slip,
                                policy.config.rover_agent))
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    poses = {agent: start_poses(args.poses, args.pose_seed, agent) for agent in {d[3] for d in drivers}}
    print(f"{args.poses} start poses (seed {args.pose_seed}), {args.steps} steps; {device_description()}")
    print("| policy | backend | docked | stays charging | s |\n|---|---|---:|---:|---:|")
    for backend in args.backend:
        for name, act, slip, agent in drivers:
            start = time.perf_counter()
            charging, _ = rollout(backend, poses[agent], args.steps, act, slip, agent)
            docked, stays = rates(charging)
            print(f"| {name} | {backend} | {docked:.3f} | {stays:.3f} | {time.perf_counter() - start:.0f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
