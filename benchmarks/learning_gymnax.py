"""Learning check on adapted environments (issue 26), judged in Gymnasium's own environment of the same task.

    python benchmarks/learning_gymnax.py --task cartpole --set algorithm=ddqn [--seeds 5] [--first-seed 100]
        [--set KEY=VALUE ...] [--out DIR] [--rejax]

A task (``TASKS``) names the environment the engine trains on (``env=gymnax:NAME`` through
``envs_mjx/gymnax.py``; ``invertedpendulum`` is Brax's model of Gymnasium's MuJoCo InvertedPendulum,
``env=brax:inverted_pendulum``, its [-1, 1] action rescaled onto the control range in both), its budget
(episodes x steps per episode, every field the task sets is printed) and the Gymnasium environment that
judges it.  It trains exactly the settings it prints (``preset=none``: no
tuned preset underneath; ``benchmarks/presets.py`` judges those).  All seeds train in one graph; ``--first-seed`` picks training
seeds the task's settings were not tuned on (the settings were chosen on seeds 0..4, RESULTS.md).  Each
seed's final greedy policy, loaded with ``load_policy``, drives ``gymnasium.make(ID)`` for ``--episodes``
episodes on reset seeds 10 000.. (nothing in training draws from Gymnasium's generator; the observation
layouts of the two libraries are the same).  PASS if the mean over seeds of the per-seed means reaches the
task's ``require`` (CartPole-v1: 475, Gymnasium's own threshold; Acrobot-v1: -100, its threshold;
Pendulum-v1: -200; MountainCarContinuous-v0: 90 and InvertedPendulum-v5: 950, their thresholds).

``--rejax`` also trains rejax's algorithm of the same name on the very same gymnax environment object
(``gymnax.make``), one seed per training seed, vmapped, with the same budget and the shared
hyperparameters mapped onto rejax's fields, and judges it the same way: the two side by side, agent-steps
per second (with compilation) and the Gymnasium return.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from sles_jax import Grid, evaluate as evaluation, load_policy, run_sweep
from sles_jax.engine.config import ConfigError, parse_set
from sles_jax.engine.results import device_description, write_csv

REPLAY = {"chunk_episodes": 10, "eval_every": 10, "eval_episodes": 2}
DISCRETE = {"gamma": 0.99, "eps_end": 0.05, "explore_steps": 20_000}  # anneal over the first 20 000 steps
TASKS = {
    "cartpole": dict(env="gymnax:CartPole-v1", gym="CartPole-v1", require=475.0,
                     base={"steps_per_episode": 500, "episodes": 200, **DISCRETE, **REPLAY,
                           "capacity": 10_000, "lr": 1e-4, "tau": 0.005, "batch_size": 128}),  # sweeps/gymnax_cartpole
    "acrobot": dict(env="gymnax:Acrobot-v1", gym="Acrobot-v1", require=-100.0,
                    base={"steps_per_episode": 500, "episodes": 100, **DISCRETE, **REPLAY,
                          "capacity": 10_000, "lr": 1e-4, "tau": 0.005, "batch_size": 128}),  # cartpole's
    "cartpole-pg": dict(env="gymnax:CartPole-v1", gym="CartPole-v1", require=475.0,  # PPO/A2C: their defaults,
                        base={"steps_per_episode": 500, "episodes": 125, "chunk_episodes": 25, "eval_every": 25,
                              "eval_episodes": 2}),  # 500 000 steps at 8 actors
    "pendulum": dict(env="gymnax:Pendulum-v1", gym="Pendulum-v1", require=-200.0,
                     base={"steps_per_episode": 200, "episodes": 100, **REPLAY}),  # the learner's own defaults
    "mountaincar": dict(env="gymnax:MountainCarContinuous-v0", gym="MountainCarContinuous-v0", require=90.0,
                        base={"steps_per_episode": 999, "episodes": 50, "chunk_episodes": 5, "eval_every": 5,
                              "eval_episodes": 2}),
    "invertedpendulum": dict(env="brax:inverted_pendulum", gym="InvertedPendulum-v5", require=950.0,
                             base={"steps_per_episode": 1000, "episodes": 20, "chunk_episodes": 5, "eval_every": 5,
                                   "eval_episodes": 2}),  # Brax's model of Gymnasium's MuJoCo task
}


def gym_returns(policy, env_id: str, episodes: int = 100, first_seed: int = 0,
                trained_on: str | None = None) -> np.ndarray:
    """The returns of ``policy`` (a saved policy, or any observation -> action with an ``obs_size``) in
    ``gymnasium.make(env_id)`` (its actions rescaled where ``trained_on`` is a Brax model:
    ``sles_jax.evaluate.make_judge``), one episode per reset seed ``first_seed``, ``first_seed + 1``, ...
    (``sles_jax.evaluate.episodes``, what ``python -m sles_jax.evaluate`` runs)."""
    return evaluation.episodes(policy, evaluation.make_judge(env_id, trained_on), episodes, first_seed)[0]


def mean_interval(values: np.ndarray) -> str:
    """Mean and the 95 % t interval over seeds: a description of the seeds' spread, not a comparison (its
    coverage at 5 seeds of skewed returns is unchecked; issue 30 is where intervals get checked)."""
    if len(values) < 2:
        return f"{values.mean():.1f}"
    low, high = evaluation.interval(values)
    return f"{values.mean():.1f} [{low:.1f}, {high:.1f}]"


def train_rejax(task: dict, config, seeds: list[int]):
    """rejax's learner of the same name on the same gymnax environment object: (greedy policies, seconds)."""
    import gymnax
    import jax
    import rejax

    env, env_params = gymnax.make(task["env"].split(":", 1)[1])
    steps = config.episodes * config.steps_per_episode * config.actors
    shared = {"gamma": config.gamma, "batch_size": config.batch_size, "polyak": 1 - config.tau,
              "buffer_size": min(config.capacity, steps)}
    if config.algorithm == "ppo":  # rejax's PPO: the same rollout, epochs, minibatches and coefficients
        name = "ppo"
        shared = {"gamma": config.gamma, "num_envs": config.actors, "num_steps": config.rollout_steps,
                  "num_epochs": config.epochs, "num_minibatches": config.minibatches, "learning_rate": config.pg_lr,
                  "gae_lambda": config.gae_lambda, "clip_eps": config.clip_eps, "ent_coef": config.ent_coef,
                  "vf_coef": config.vf_coef, "max_grad_norm": config.max_grad_norm}
    elif config.algorithm in ("dqn", "ddqn"):  # rejax's networks are its own 64-64 (swish), not ``hidden``
        name = "dqn"
        shared |= {"learning_rate": config.lr, "ddqn": config.algorithm == "ddqn", "eps_end": config.eps_end,
                   "exploration_fraction": (config.explore_steps or steps) / steps}
    else:
        name = config.algorithm
        shared |= {"learning_rate": config.critic_lr}
    trainer = rejax.get_algo(name).create(env=env, env_params=env_params, total_timesteps=steps,
                                          eval_freq=steps, skip_initial_evaluation=True,
                                          **({} if name == "ppo" else
                                             {"fill_buffer": max(config.warmup_steps, config.batch_size)}), **shared)
    trainer = trainer.replace(eval_callback=lambda algo, ts, rng: ())
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    start = time.perf_counter()
    states, _ = jax.block_until_ready(jax.jit(jax.vmap(trainer.train))(keys))
    seconds = time.perf_counter() - start
    policies = []
    for i in range(len(seeds)):
        act = jax.jit(trainer.make_act(jax.tree.map(lambda x, i=i: x[i], states)))
        policies.append(lambda obs, act=act: _gym_action(np.asarray(act(np.asarray(obs, np.float32),
                                                                        jax.random.PRNGKey(0)))))
    print(f"rejax {name}: {len(seeds)} seeds x {steps:,} steps in {seconds:.1f} s (with compilation)")
    return policies, seconds


def _gym_action(action: np.ndarray):
    """A rejax action as Gymnasium takes it: an int for a discrete space, an array for a box."""
    return int(action) if action.ndim == 0 and np.issubdtype(action.dtype, np.integer) else np.atleast_1d(action)


def judge(label: str, policies, task: dict, episodes: int) -> np.ndarray:
    """Every policy's mean Gymnasium return over ``episodes`` held-out reset seeds, each printed."""
    means = []
    for i, policy in enumerate(policies):
        returns = gym_returns(policy, task["gym"], episodes, first_seed=10_000, trained_on=task["env"])
        means.append(returns.mean())
        print(f"{label} seed {i}: {task['gym']} return over {episodes} episodes {returns.mean():8.1f} "
              f"+- {returns.std():5.1f}")
    return np.array(means)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True, choices=sorted(TASKS))
    p.add_argument("--out", default=None)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=100, help="the first training seed (tuning used 0..4)")
    p.add_argument("--episodes", type=int, default=100, help="Gymnasium episodes per seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    p.add_argument("--rejax", action="store_true", help="also train rejax's learner on the same gymnax env")
    args = p.parse_args()
    task = TASKS[args.task]
    try:
        overrides = dict(parse_set(item) for item in args.set)
        if "algorithm" not in overrides:
            raise ConfigError("give the learner: --set algorithm=dqn | ddqn | ddpg | td3 | sac")
        if args.rejax and not task["env"].startswith("gymnax:"):
            raise ConfigError(f"--rejax trains on gymnax tasks only; {args.task} is {task['env']}")
        grid = Grid(name=f"gymnax_{args.task}", description=f"{task['env']}, judged in {task['gym']}",
                    base={"env": task["env"], "preset": "none", **task["base"]}, seeds=args.seeds)
        seeds = list(range(args.first_seed, args.first_seed + args.seeds))
        start = time.perf_counter()
        res = run_sweep(grid, out=args.out, seeds=args.seeds, overrides={**overrides, "seed": seeds[0]},
                        progress=False)
        train_s = time.perf_counter() - start
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    config = res.configs[0]
    steps = config.episodes * config.steps_per_episode * config.actors  # environment steps per agent
    print(f"task {args.task}: {task['env']} with {', '.join(f'{k}={v}' for k, v in {**task['base'], **overrides}.items())}; "
          f"seeds {[c.seed for c in res.configs]}; {steps:,} steps per seed")
    ours = judge("sles-jax", [load_policy(res.run_dir, i) for i in range(len(res.configs))], task, args.episodes)
    rows = [{"library": "sles-jax", "seed": c.seed, "gym_mean": m, "in_graph_final": res.summary[i]["final_return"]}
            for i, (c, m) in enumerate(zip(res.configs, ours))]
    lines = [f"sles-jax {config.algorithm}: mean over {len(ours)} seeds {mean_interval(ours)}; "
             f"{len(ours) * steps / train_s:,.0f} agent-steps/s ({train_s:.0f} s with compilation)"]
    if args.rejax:
        policies, rejax_s = train_rejax(task, config, [c.seed for c in res.configs])
        theirs = judge("rejax", policies, task, args.episodes)
        rows += [{"library": "rejax", "seed": c.seed, "gym_mean": m, "in_graph_final": ""}
                 for c, m in zip(res.configs, theirs)]
        lines.append(f"rejax    {config.algorithm}: mean over {len(theirs)} seeds {mean_interval(theirs)}; "
                     f"{len(theirs) * steps / rejax_s:,.0f} agent-steps/s ({rejax_s:.0f} s with compilation)")
    write_csv(Path(res.run_dir) / "gym_eval.csv", rows)
    verdict = "PASS" if ours.mean() >= task["require"] else "FAIL"
    for line in lines:
        print(line)
    print(f"{verdict}: {config.algorithm} on {task['env']} judged in {task['gym']}: {ours.mean():.1f} "
          f"(>= {task['require']:g} required) after {steps:,} steps on {device_description()}")


if __name__ == "__main__":
    main()
