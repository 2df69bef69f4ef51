"""``python -m sles_jax.evaluate RUN_DIR``: every saved policy of a run judged in the task's reference environment.

    python -m sles_jax.evaluate runs/pendulum --episodes 100            # every agent, reset seeds 10 000 ..
    python -m sles_jax.evaluate runs/pendulum --agents 0 3 --video videos/  # and an MP4 of each one's first episode
    python -m sles_jax.evaluate runs/cartpole --env CartPole-v1 --seed 0

Each agent's final (or kept best) greedy policy (``load_policy``) drives ``gymnasium.make(ENV)`` for
``--episodes`` episodes, one per reset seed ``--seed``, ``--seed + 1``, ... (default from 10 000: training
draws its resets from keys, never from these).  The environment is the reference implementation where one
exists -- Gymnasium's Pendulum-v1 for the pendulum at Gymnasium's torque (2 N m) and 200 steps, Gymnasium's
task of the same name for a gymnax one (CartPole-v1, Acrobot-v1, MountainCar-v0, ...), Gymnasium's MuJoCo
task for a Brax model of one (``brax:inverted_pendulum``: InvertedPendulum-v5) -- and otherwise the
thesis's task as a Gymnasium environment (``sles_jax/gym_envs.py``: bit-flip, the rover, the pendulum at the
thesis's torque 1 N m and 300 steps, or with the non-shaped reward); ``--env`` names another.  Printed per
agent: the mean return with its 95 % t interval over the episodes and the share of episodes that succeed
(where the environment reports ``is_success``); written to ``RUN_DIR/evaluation.csv`` (``--out`` elsewhere).
``--video DIR`` records each agent's first episode as ``DIR/agent_NNNNN.mp4`` (Gymnasium's ``rgb_array``
frames; needs ``pip install ".[video]"``: imageio with its own ffmpeg, and pygame, which Gymnasium's
classic-control tasks draw with).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from sles_jax.engine import cli, results
from sles_jax.engine.config import ConfigError

FIRST_SEED = 10_000  # evaluation resets: apart from anything training draws
# Brax's models of Gymnasium's MuJoCo tasks: the same model and observation; Brax's step maps its [-1, 1] action
# onto the actuator's control range, Gymnasium takes the control itself (:func:`make_judge` rescales)
MUJOCO_COUNTERPARTS = {"brax:inverted_pendulum": "InvertedPendulum-v5"}


def make_judge(name: str, trained_on: str | None = None, **kwargs):
    """``gymnasium.make(name, **kwargs)`` as a policy trained on ``trained_on`` acts in it: a policy of a Brax
    model (:data:`MUJOCO_COUNTERPARTS`) acts in [-1, 1], which ``RescaleAction`` maps onto the control range
    affinely, as Brax's own ``step`` does (InvertedPendulum: [-3, 3])."""
    import gymnasium

    env = gymnasium.make(name, **kwargs)
    return gymnasium.wrappers.RescaleAction(env, -1.0, 1.0) if trained_on in MUJOCO_COUNTERPARTS else env


def reference(config) -> tuple[str, dict]:
    """``(Gymnasium id, keyword arguments)`` of the environment a config's policy is judged in."""
    import sles_jax.gym_envs  # noqa: F401  (registers the thesis's tasks)

    env = config.env
    if env == "pendulum":
        if config.max_torque == 2.0 and config.steps_per_episode == 200 and config.reward == "shaped":
            return "Pendulum-v1", {}
        return "sles_jax/Pendulum-v0", {"max_torque": config.max_torque, "reward": config.reward}
    if env == "bitflip":
        return "sles_jax/BitFlip-v0", {"n": config.n, "reward": config.reward, "target_seed": config.target_seed,
                                       "random_goal": config.random_goal}
    if env == "rover":
        return "sles_jax/Rover-v0", {"agent": config.rover_agent, "backend": config.rover_backend,
                                     "reward": config.reward}
    if env in MUJOCO_COUNTERPARTS:
        return MUJOCO_COUNTERPARTS[env], {}
    import gymnasium

    name = env.split(":", 1)[-1]
    if ":" in env and name in gymnasium.registry:
        return name, {}
    raise ConfigError(f"invalid env {env!r} for evaluation: no reference environment is known for it; "
                      "give one with --env (a Gymnasium id)")


def _as_action(action: np.ndarray, space):
    """The policy's action as the Gymnasium space takes it: an int for ``Discrete``, a float32 array for a box."""
    import gymnasium

    if isinstance(space, gymnasium.spaces.Discrete):
        return int(action)
    return np.asarray(action, np.float32).reshape(space.shape)


def episodes(policy, env, count: int, first_seed: int, frames: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(returns, successes)`` of ``policy`` (observation -> action; a saved ``Policy`` or another's) over
    ``count`` episodes of ``env`` on reset seeds ``first_seed``, ...;
    the first episode's frames appended to ``frames`` where given.  An observation shorter than the policy's
    input (bit-flip's n below the graph's padding n_max) is padded with zeros, as the graph pads it."""
    returns, successes = [], []
    for k in range(count):
        obs, _ = env.reset(seed=first_seed + k)
        total, done, success = 0.0, False, np.nan
        while not done:
            if frames is not None and k == 0:
                frames.append(env.render())
            x, size = np.asarray(obs), getattr(policy, "obs_size", 0)
            if x.shape[-1] < size:
                x = np.pad(x, (0, size - x.shape[-1]))
            obs, reward, terminated, truncated, info = env.step(_as_action(policy(x), env.action_space))
            total += float(reward)
            done = terminated or truncated
            if "is_success" in info:
                success = float(info["is_success"]) if np.isnan(success) else max(success, float(info["is_success"]))
        returns.append(total)
        successes.append(success)
    return np.array(returns), np.array(successes)


def interval(values: np.ndarray) -> tuple[float, float]:
    """The 95 % t interval of the mean of ``values`` (Student's: the report's interval of a mean)."""
    from sles_jax.thesis import stats

    half = float(stats.t_half_width(values.std(ddof=1) if len(values) > 1 else 0.0, len(values)))
    return float(values.mean() - half), float(values.mean() + half)


def write_video(path: Path, frames: list, fps: int) -> Path:
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise ConfigError("--video needs imageio with ffmpeg: pip install \".[video]\"") from None
    imageio.mimwrite(path, [np.asarray(f) for f in frames], fps=fps, macro_block_size=1)
    return path


def evaluate(run_dir: Path, agents: list[int] | None, count: int, first_seed: int, env_id: str | None = None,
             video: Path | None = None) -> list[dict]:
    """Every chosen agent's row (module docstring)."""
    import gymnasium

    from sles_jax.robot.policy import load_policy

    meta = results.read_config(run_dir)
    configs = results.agent_configs(meta)
    chosen = range(len(configs)) if not agents else agents
    for i in chosen:
        if not 0 <= i < len(configs):
            raise ConfigError(f"invalid agent index {i}: {run_dir} has agents 0..{len(configs) - 1}")
    if video is not None:
        video.mkdir(parents=True, exist_ok=True)
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")  # pygame draws Gymnasium's frames: no sound, no display
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    rows = []
    for i in chosen:
        name, kwargs = (env_id, {}) if env_id else reference(configs[i])
        try:
            env = make_judge(name, configs[i].env, render_mode="rgb_array" if video is not None else None, **kwargs)
        except gymnasium.error.Error as e:
            raise ConfigError(f"invalid env {name!r}: {e}") from None
        policy = load_policy(run_dir, i)
        frames = [] if video is not None else None
        try:
            returns, successes = episodes(policy, env, count, first_seed, frames)
        except ValueError as e:  # a policy that needs a goal the environment does not give, or another shape
            raise ConfigError(f"agent {i} cannot act in {name}: {e}") from None
        except gymnasium.error.DependencyNotInstalled as e:  # Gymnasium's classic-control frames need pygame
            raise ConfigError(f"--video: {name} cannot draw its frames ({e}): pip install \".[video]\"") from None
        low, high = interval(returns)
        row = {"agent": i, **{k: getattr(configs[i], k, "") for k in meta.get("varied", []) if k not in ("agent", "env")},
               "env": name, "episodes": count, "first_seed": first_seed, "mean_return": float(returns.mean()),
               "low": low, "high": high,
               "success_rate": float(np.nanmean(successes)) if np.isfinite(successes).any() else ""}
        if video is not None:
            row["video"] = str(write_video(video / f"agent_{i:05d}.mp4", frames, env.metadata.get("render_fps", 30)))
        rows.append(row)
        env.close()
    return rows


def _main(argv) -> int:
    p = cli.Parser(prog="python -m sles_jax.evaluate", description=__doc__.split("\n")[0])
    p.add_argument("run_dir", help="a finished run directory (a sweep's or a search's)")
    p.add_argument("--agents", nargs="+", type=cli.AGENT, default=None, help="agent indices (default: all)")
    p.add_argument("--episodes", type=cli.checked(int, lambda v: v >= 1, "an integer >= 1"), default=100)
    p.add_argument("--seed", type=cli.checked(int, lambda v: v >= 0, "an integer >= 0"), default=FIRST_SEED,
                   help=f"the first reset seed (default {FIRST_SEED:,})")
    p.add_argument("--env", default=None, help="a Gymnasium id to judge in instead of the task's reference")
    p.add_argument("--video", type=cli.out_dir, default=None, help="write each agent's first episode as an MP4 here")
    p.add_argument("--out", default=None, help="the CSV to write (default: RUN_DIR/evaluation.csv)")
    args = p.parse_args(argv)
    run_dir = Path(args.run_dir)
    if not (run_dir / "config.json").is_file():
        raise ConfigError(f"invalid run directory {str(run_dir)!r}: no config.json (a finished sweep's directory)")
    rows = evaluate(run_dir, args.agents, args.episodes, args.seed, args.env,
                    Path(args.video) if args.video else None)
    out = Path(args.out) if args.out else run_dir / "evaluation.csv"
    results.write_csv(out, rows)
    print(f"| agent | env | episodes | mean return [95 % interval] | success |")
    print("|---:|---|---:|---|---:|")
    for r in rows:
        success = f"{r['success_rate']:.2f}" if r["success_rate"] != "" else "-"
        print(f"| {r['agent']} | {r['env']} | {r['episodes']} | {r['mean_return']:.1f} [{r['low']:.1f}, "
              f"{r['high']:.1f}] | {success} |")
    print(f"written to {out}")
    return 0


def main(argv=None) -> int:
    return cli.run(lambda: _main(argv))


if __name__ == "__main__":
    sys.exit(main())
