"""Wall-clock time to a solved pendulum, for E parallel actors per agent (issue 25, the thesis's chapter 5).

    python -m benchmarks.time_to_solve --algorithm td3 --actors 1 4 16 64 [--seeds 5] [--budget-s 600]
        [--max-episodes 200] [--set KEY=VALUE ...] [--set-for E KEY=VALUE ...]

The task: Gymnasium's Pendulum-v1 (torque +-2 N*m, 200-step episodes, its reward = our shaped reward).  For
each actor count E, ``--seeds`` agents of ``--algorithm`` with its own defaults (``--set`` / ``--set-for E``
change them) train in one graph, placed as a sweep places them, one training episode (200 vector steps of
E environments each) per compiled chunk call.  After every chunk each unsolved seed's greedy policy is
judged in Gymnasium's own Pendulum-v1 on ``--eval-episodes`` held-out reset seeds (``HELD_OUT`` ...): it is
solved at the first chunk whose mean return is >= ``--threshold`` (-200).  Its time to threshold is the
graph's training wall time up to that chunk (compilation and the Gymnasium judging excluded; the graph trains
all seeds at once, so a seed's time is the wall time of training all of them that far).  A seed unsolved
within ``--max-episodes`` or ``--budget-s`` is censored there.

Printed per E: each seed's time, env steps and learner steps to threshold; the mean time with a t interval
over the seeds that solved (and how many did); env-steps/s and learner-steps/s per agent while training;
compile seconds; the device.  ``--json FILE`` keeps every number.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from sles_jax.engine import codegen
from sles_jax.engine.config import Config, ConfigError, group_configs, parse_set, stack_hparams
from sles_jax.engine.placement import Placement, pad_agents, stages_for
from sles_jax.engine.results import device_description
from sles_jax.engine.agent_state import features
from sles_jax.engine.train import loop_of, make_train

HELD_OUT = 10_000  # Gymnasium reset seeds HELD_OUT, HELD_OUT + 1, ...: nothing in training draws from them
TASK = {"env": "pendulum", "reward": "shaped", "max_torque": 2.0, "steps_per_episode": 200, "chunk_episodes": 1}


class Judge:
    """Gymnasium's own Pendulum-v1, ``episodes`` held-out episodes for each of ``agents`` policies at once."""

    def __init__(self, agents: int, episodes: int):
        self.agents, self.episodes = agents, episodes
        self.envs = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("Pendulum-v1")] * (agents * episodes))

    def __call__(self, policy, params) -> np.ndarray:
        """Every agent's mean return over the held-out episodes (reset seeds HELD_OUT ...)."""
        obs, _ = self.envs.reset(seed=[HELD_OUT + k for _ in range(self.agents) for k in range(self.episodes)])
        total = np.zeros(self.agents * self.episodes)
        for _ in range(200):
            actions = policy(params, jnp.asarray(obs.reshape(self.agents, self.episodes, -1), jnp.float32))
            obs, reward, *_ = self.envs.step(np.asarray(actions).reshape(self.agents * self.episodes, -1))
            total += reward
        return total.reshape(self.agents, self.episodes).mean(axis=1)


def greedy_policy(static, hp_one):
    """``(params [agents, ...], obs [agents, episodes, 3]) -> torques``: each agent's greedy policy, compiled."""
    loop = loop_of(static)
    env_params = loop.env.params_from(static, hp_one)
    mask = loop.actions.mask(env_params)

    def one(p, o):
        return loop.actions.to_env(loop.learner.greedy(p, features(loop, o, None, hp_one, False), mask), env_params)

    return jax.jit(jax.vmap(jax.vmap(one, in_axes=(None, 0))))


def run(algorithm: str, actors: int, seeds: int, overrides: dict, max_episodes: int, budget_s: float,
        eval_episodes: int, threshold: float) -> dict:
    cfg = Config(**{**TASK, "algorithm": algorithm, "episodes": max_episodes, "eval_every": max_episodes,
                    "actors": actors, **overrides})
    [(static, _, configs)] = group_configs([cfg.replace(seed=cfg.seed + s) for s in range(seeds)])
    placement = Placement(graphs=[seeds], stages=stages_for([static]))  # as a sweep places them
    t = make_train(static, placement.mesh)
    padded = pad_agents(configs, placement.padded(seeds))
    hp = placement.put(stack_hparams(padded))
    keys = placement.put(np.asarray(jax.vmap(jax.random.PRNGKey)(np.asarray([c.seed for c in padded], np.uint32))))
    carry = placement.place(t.init(hp, keys))
    start = time.perf_counter()
    chunk = t.chunk.lower(carry, hp).compile()
    compile_s = time.perf_counter() - start
    policy = greedy_policy(static, jax.tree.map(lambda x: jnp.asarray(x)[0], stack_hparams(configs[:1])))
    judge = Judge(seeds, eval_episodes)
    solved = {}  # seed index -> (seconds, episodes)
    train_s, episodes = 0.0, 0
    while episodes < max_episodes and train_s < budget_s and len(solved) < seeds:
        begin = time.perf_counter()
        carry, metrics = chunk(carry, hp)
        jax.block_until_ready(metrics)
        train_s += time.perf_counter() - begin
        episodes += 1
        params = placement.get(carry.agents.learner.params)
        scores = judge(policy, jax.tree.map(lambda x: np.asarray(x)[:seeds], params))
        for s in range(seeds):
            if s not in solved and scores[s] >= threshold:
                solved[s] = (train_s, episodes)
    steps = static.steps_per_episode
    learning = lambda e: max(0, -(-(e * steps - static.warmup_steps) // static.train_every))  # noqa: E731
    per_seed = []
    for s, c in enumerate(configs):
        seconds, eps = solved.get(s, (None, episodes))
        per_seed.append({"seed": c.seed, "solved": s in solved, "seconds": seconds, "episodes": eps,
                         "env_steps": eps * steps * actors, "learner_steps": learning(eps) * c.updates_per_step})
    times = [r["seconds"] for r in per_seed if r["solved"]]
    mean, low, high = t_interval(times)
    return {"algorithm": algorithm, "actors": actors, "overrides": {k: str(v) for k, v in overrides.items()},
            "seeds": per_seed, "solved": len(times), "mean_s": mean, "ci95": [low, high], "compile_s": compile_s,
            "trained_s": train_s, "episodes_run": episodes,
            "env_steps_per_s": episodes * steps * actors / train_s, "learner_steps_per_s":
                learning(episodes) * configs[0].updates_per_step / train_s, "device": device_description()}


def t_interval(values: list) -> tuple:
    """Mean and 95 % Student-t interval of ``values`` (over seeds); NaN where fewer than two."""
    if len(values) < 2:
        return (values[0] if values else math.nan), math.nan, math.nan
    x = np.asarray(values, np.float64)
    half = scipy.stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return x.mean(), x.mean() - half, x.mean() + half


def main() -> int:
    codegen.configure()
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algorithm", default="td3", choices=["ddpg", "td3", "sac"])
    p.add_argument("--actors", type=int, nargs="+", default=[1, 4, 16, 64])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--max-episodes", type=int, default=200)
    p.add_argument("--budget-s", type=float, default=600.0, help="training seconds per actor count at most")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--threshold", type=float, default=-200.0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--set-for", action="append", nargs=2, default=[], metavar=("E", "KEY=VALUE"),
                   help="a setting for one actor count only")
    p.add_argument("--json", help="write every number to this file")
    args = p.parse_args()
    try:
        common = dict(parse_set(s) for s in args.set)
        special = {}
        for e, item in args.set_for:
            special.setdefault(int(e), {}).update([parse_set(item)])
    except (ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{args.algorithm} on Pendulum-v1 (2 N*m), threshold {args.threshold:g} over {args.eval_episodes} held-out "
          f"episodes, {args.seeds} seeds; {device_description()}")
    print("| actors E | solved | time to threshold s (mean, 95 % t interval) | per seed s | env steps to threshold "
          "(median) | learner steps (median) | env-steps/s per agent | learner-steps/s per agent | compile s |")
    print("|---:|---:|---|---|---:|---:|---:|---:|---:|")
    out = []
    for e in args.actors:
        r = run(args.algorithm, e, args.seeds, {**common, **special.get(e, {})}, args.max_episodes, args.budget_s,
                args.eval_episodes, args.threshold)
        out.append(r)
        done = [s for s in r["seeds"] if s["solved"]]
        cells = [f"{e}", f"{r['solved']}/{args.seeds}",
                 f"{r['mean_s']:.1f} [{r['ci95'][0]:.1f}, {r['ci95'][1]:.1f}]" if done else "-",
                 ", ".join(f"{s['seconds']:.1f}" if s["solved"] else f">{r['trained_s']:.0f}" for s in r["seeds"]),
                 f"{np.median([s['env_steps'] for s in done]):,.0f}" if done else "-",
                 f"{np.median([s['learner_steps'] for s in done]):,.0f}" if done else "-",
                 f"{r['env_steps_per_s']:,.0f}", f"{r['learner_steps_per_s']:,.0f}", f"{r['compile_s']:.1f}"]
        print("| " + " | ".join(cells) + " |", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
