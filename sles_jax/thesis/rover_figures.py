"""The rover's figures: fig. 4.17 (learning curves of several runs), fig. 4.18 (greedy trajectories over the
arena) and fig. 4.19 (reward over positions)."""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.patches import Polygon

import envs_mjx.rover as rover
from envs_mjx.rover import geometry as geo
from envs_mjx.rover import sensors
from sles_jax.thesis.plots import BAND, seed_band, subplots


def draw_arena(ax) -> None:
    for centre, half, yaw in geo.wall_boxes():
        corners = np.array([[sx * half[0], sy * half[1]] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        c, s = np.cos(yaw), np.sin(yaw)
        ax.add_patch(Polygon(centre + corners @ np.array([[c, s], [-s, c]]), color="0.45"))
    for (d0, d1), (l0, l1), colour in ((geo.PAD_DEPTH, geo.PLUS_PAD, "red"), (geo.PAD_DEPTH, geo.MINUS_PAD, "blue")):
        pts = [geo.STATION_OPENING + d * geo.STATION_IN + lat * geo.STATION_LEFT
               for d, lat in ((d0, l0), (d1, l0), (d1, l1), (d0, l1))]
        ax.add_patch(Polygon(np.array(pts), color=colour, alpha=0.6))
    beam = np.array([geo.LED, geo.LED - 4.0 * geo.STATION_IN])
    ax.plot(beam[:, 0], beam[:, 1], "r--", lw=0.8)
    ax.set_xlim(-0.1, geo.ARENA + 0.1)
    ax.set_ylim(-0.1, geo.ARENA + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def reward_map(agent: str, towards: bool, cell: float = 0.1) -> np.ndarray:
    """Hybrid reward (eq. 4.2) at every cell centre, the rover at rest heading at the LED or away from it."""
    params = rover.default_params(agent)
    body = geo.BODIES[agent]
    centres = np.arange(cell / 2, geo.ARENA, cell)

    def at(x, y):
        yaw = jnp.arctan2(geo.LED[1] - y, geo.LED[0] - x) + (0.0 if towards else jnp.pi)
        obs = sensors.observe(jnp.stack([x, y, yaw]), jnp.zeros(2), body)
        return rover.reward_hybrid(params, obs, None, obs, None)

    xs, ys = np.meshgrid(centres, centres)
    return np.asarray(jax.jit(jax.vmap(at))(jnp.asarray(xs.ravel()), jnp.asarray(ys.ravel()))).reshape(xs.shape)


def ideal_reward_map(cell: float = 0.3) -> np.ndarray:
    """Fig. 4.19(c), the reward the thesis calls ideal: 100 at the station, else minus the distance to it in
    cells (the Chebyshev distance, as the thesis's table counts it), on cells of ``cell`` metres."""
    centres = np.arange(cell / 2, geo.ARENA, cell)
    xs, ys = np.meshgrid(centres, centres)
    station = geo.STATION_OPENING + 0.1 * geo.STATION_IN  # the pads' middle
    cells = np.maximum(np.abs(xs - station[0]), np.abs(ys - station[1])) / cell
    return np.where(cells < 0.5, 100.0, -np.maximum(1.0, np.round(cells)))


def draw_reward_maps(path: Path, agent: str = "simple") -> Path:
    """Fig. 4.19: the hybrid reward (eq. 4.2) over the arena pointing away from (a) and towards (b) the
    station, and (c) the distance-based reward the thesis calls ideal."""
    fig, axes = subplots(1, 3, figsize=(15, 4.8), layout="constrained")
    for ax, towards, letter in zip(axes, (False, True), "ab"):
        image = ax.imshow(reward_map(agent, towards), origin="lower", extent=(0, geo.ARENA, 0, geo.ARENA),
                          vmin=-10, vmax=0, cmap="viridis")
        draw_arena(ax)
        ax.set_title(f"({letter}) hybrid reward, {agent} rover at rest heading "
                     f"{'towards' if towards else 'away from'} the LED", fontsize=9)
    fig.colorbar(image, ax=axes[:2], label="reward per step (eq. 4.2; +100 on the pads)", shrink=0.85)
    ideal = ideal_reward_map()
    image = axes[2].imshow(np.where(ideal > 0, np.nan, ideal), origin="lower", extent=(0, geo.ARENA, 0, geo.ARENA),
                           cmap="viridis")
    draw_arena(axes[2])
    axes[2].set_title("(c) ideal: minus the distance to the station in 0.3 m cells, +100 there", fontsize=9)
    fig.colorbar(image, ax=axes[2], label="reward per step (+100 at the station)", shrink=0.85)
    fig.suptitle("fig 4.19: reward over the arena (0.1 m cells in (a), (b)); station in the top-right corner, "
                 "dashed: the LED's beam axis", fontsize=9)
    fig.savefig(path, dpi=110)
    return path


def greedy_trajectory(policy, agent: str, backend: str, steps: int, seed: int = 0, pose=None):
    """Poses, hybrid return and whether it charged, of one greedy episode of ``policy`` (a ``load_policy``
    callable) from the reset of ``seed`` or from ``pose``."""
    params = rover.default_params(agent, backend, slip=policy.config.rover_slip)
    state, obs = (jax.jit(lambda key: rover.reset(params, key))(jax.random.PRNGKey(seed)) if pose is None else
                  rover.reset_to(params, jnp.asarray(pose, jnp.float32)))  # jitted: the curriculum's draw is a loop

    @jax.jit
    def step(state, action):  # the reward and the charging flag inside: no op-by-op dispatch (and compile) per step
        state, obs, _ = rover.step(params, state, action, None)
        return state, obs, rover.reward_hybrid(params, None, None, obs, None), rover.charging_of(obs)

    poses, total, charged = [np.asarray(state.pose)], 0.0, False
    for _ in range(steps):
        state, obs, r, charging = step(state, jnp.asarray(policy(np.asarray(obs)), jnp.float32))
        total += float(r)
        charged |= bool(charging)
        poses.append(np.asarray(state.pose))
    return np.array(poses), total, charged


def draw_trajectories(path: Path, runs: list) -> Path:
    """Fig. 4.18: one greedy episode per (label, policy, agent, backend, steps) over the arena."""
    fig, axes = subplots(1, len(runs), figsize=(5 * len(runs), 4.8), squeeze=False, layout="constrained")
    for ax, (label, policy, agent, backend, steps) in zip(axes[0], runs):
        poses, total, _ = greedy_trajectory(policy, agent, backend, steps)
        draw_arena(ax)
        ax.plot(poses[:, 0], poses[:, 1], "-", lw=1.0)
        ax.plot(*poses[0, :2], "go", ms=5)
        ax.plot(*poses[-1, :2], "kx", ms=6)
        ax.set_title(f"{label}: return {total:.0f} over {steps} steps", fontsize=9)
    fig.suptitle("fig 4.18: one greedy episode from the reset pose of seed 0 (green: start, x: end)", fontsize=9)
    fig.savefig(path, dpi=110)
    return path


def draw_start_poses(path: Path, runs: list, poses, backend: str = "kinematic", steps: int = 500) -> Path:
    """Fig. 4.18 for several policies: one panel per ``(label, policy)``, greedy episodes from the same ``poses``."""
    fig, axes = subplots(1, len(runs), figsize=(5 * len(runs), 4.8), squeeze=False, layout="constrained")
    for ax, (label, policy) in zip(axes[0], runs):
        draw_arena(ax)
        docked = 0
        for k, pose in enumerate(poses):
            track, _, charged = greedy_trajectory(policy, policy.config.rover_agent, backend, steps, pose=pose)
            docked += charged
            line, = ax.plot(track[:, 0], track[:, 1], "-", lw=1.0, color=f"C{k}")
            ax.plot(*track[0, :2], "o", ms=5, color=line.get_color())
            ax.plot(*track[-1, :2], "x" if charged else "s", ms=6, color="k")
        ax.set_title(f"{label}: {docked} of {len(poses)} dock ({backend})", fontsize=9)
    fig.savefig(path, dpi=110)
    return path


def draw_learning_curves(path: Path, runs: list) -> Path:
    """Fig. 4.17 for several runs: mean greedy test return and share of test episodes that charge, each
    ``(label, run_dir, agent indices)``'s seeds averaged, with the report's interval of that mean as the band
    (:data:`plots.BAND`, said in the figure's title)."""
    fig, axes = subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    for label, run_dir, agents in runs:
        with np.load(Path(run_dir) / "curves.npz") as f:
            x, keep = f["eval_episode"][agents[0]], f["eval_episode"][agents[0]] > 0
            values = {"eval_return": f["eval_return"][agents][:, keep],
                      "eval_solved": f["eval_solved"][agents][:, keep].astype(np.float32)}
        for ax, (key, bounds) in zip(axes, (("eval_return", (-np.inf, np.inf)), ("eval_solved", (0.0, 1.0)))):
            mean, low, high = seed_band(values[key], bounds)
            ax.plot(x[keep], mean, label=f"{label} ({len(agents)} seeds)")
            ax.fill_between(x[keep], low, high, alpha=0.2)
    for ax, ylabel in zip(axes, ("greedy test return", "test episodes that charge")):
        ax.set_xlabel("episode")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.suptitle(f"band: {BAND}", fontsize=8)
    fig.savefig(path, dpi=110)
    return path
