"""sles-jax against two anchors on the pendulum, side by side in one run on one machine.

    pip install ".[anchors]"       # rejax, gymnax, Stable-Baselines3, torch (see the README)
    python benchmarks/anchors.py --algorithm td3 --agents 1 64 --steps 2000
    python benchmarks/anchors.py --algorithm ddpg --agents 1 64 1024
    python benchmarks/anchors.py --algorithm td3 --agents 1 --num-envs 64 --no-sb3 --pipeline 8 --repeat 5
    python benchmarks/anchors.py --algorithm td3 --agents 1 --num-envs 64 --no-sb3 --rejax-buffer 64000 --repeat 5

``--algorithm td3`` (like for like): sles-jax's TD3 and rejax's TD3 with the
same settings -- hidden 64/64 ReLU (rejax's fixed sizes), two critics, policy
delay 2, target noise 0.2 clipped to 0.5, Gaussian exploration noise 0.1, the
action at the critic's input, batch 64, Adam 1e-3, gamma 0.99, tau 0.005, one
env step and one critic update per agent-step.  (rejax also clips the
gradients' norm, scores its actor's loss with both critics and runs Pendulum-v1
from gymnax; we also run the NaN guard.)  SB3's TD3 likewise, one agent.

``--algorithm ddpg``: sles-jax's DDPG with the thesis's 64/128 networks against
rejax's TD3 configured as close to DDPG as it allows (policy delay 1, no
target noise) and SB3's DDPG on Gymnasium Pendulum-v1.

Each anchor runs in a process of its own that does not import sles-jax (whose
engine changes how JAX lowers random numbers and how many CPU devices it
makes), so every code runs as its own users get it; sles-jax runs as a sweep
places it (one CPU device per core; ``SLES_CPU_DEVICES=1`` for one).  Rates
are agent-steps per second, compilation and learning starts excluded, both JAX
codes timed alike: rejax by the difference between a fresh run of twice the
steps and one of the steps (so its fill of the memory without gradient steps is
left out as our warm-up is), ours by the difference between a chunk of twice
the steps and one of the steps (``throughput.measure_difference``), so what one
call costs whatever its length drops out of both; the column "sles ms/chunk
call" gives that cost for ours (its dispatch, the episode's start and end, the
metrics out), which a run pays once per chunk.  (Before 2026-12-25 ours was the
whole chunk's rate, that cost included.)  SB3 is one agent per process, one
torch thread.  A column is '-' where its
library is not installed.

rejax TD3 draws each minibatch without replacement over its whole memory
(O(memory size)); ours draws with replacement (O(batch)).  Its memory is its
default (131 072 transitions) unless ``--rejax-buffer N``; ours is sized by the
benchmark's episodes (64 000 slots at 64 actors; ``benchmarks/replay_size.py``
shows our rate against that size).

``--pipeline K`` adds our pipelined graph (``engine/pipeline.py``: the actors
on one device, the learner on the other, exchanging every K steps) as a column
of its own; ``--rejax-unrolled`` adds rejax with the unrolled Threefry lowering
our engine gives the CPU (``engine/codegen.py``: a code-generation choice, not
work left out); ``--repeat N`` measures every cell N times, interleaved (one
process per measurement), and prints each cell's median with its range.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SETTINGS = {
    "td3": dict(hidden=(64, 64), policy_delay=2, target_noise=0.2, noise_clip=0.5, noise=0.1, gamma=0.99,
                tau=0.005),
    "ddpg": dict(hidden=(64, 128), policy_delay=1, target_noise=0.0, noise_clip=0.0, noise=0.2, gamma=0.98,
                 tau=0.001),
    # PPO's defaults on both sides (algorithms/ppo.py): T 128 per environment, 4 epochs of 4 minibatches,
    # 64-64 networks, on gymnax's CartPole-v1 object; num_envs = our actors
    "ppo": dict(rollout=128, epochs=4, minibatches=4),
}
REJAX = {"td3": "TD3", "ddpg": "TD3", "ppo": "PPO"}  # what rejax runs against each of ours


def sb3_rate(algorithm: str, steps: int) -> float:
    import gymnasium
    import numpy as np
    import torch
    from stable_baselines3 import DDPG, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    s = SETTINGS[algorithm]
    torch.set_num_threads(1)
    extra = dict(policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5) if algorithm == "td3" else {}
    model = (TD3 if algorithm == "td3" else DDPG)(
        "MlpPolicy", gymnasium.make("Pendulum-v1"), batch_size=64, learning_starts=100, train_freq=1,
        gradient_steps=1, learning_rate=1e-3, gamma=s["gamma"], tau=s["tau"],
        action_noise=NormalActionNoise(np.zeros(1), s["noise"] * 2.0 * np.ones(1)),  # torque range +-2
        policy_kwargs={"net_arch": list(s["hidden"])}, device="cpu", seed=0, **extra)
    model.learn(200)  # fills learning_starts, builds everything
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def rejax_rate(algorithm: str, agents: int, steps: int, profile: bool = False, num_envs: int = 1,
               unrolled: bool = False, buffer: int | None = None):
    """rejax's env-steps/s (all agents, ``num_envs`` environments each, one critic update per vector step);
    ``unrolled``: with the unrolled Threefry lowering our engine gives the CPU (``engine/codegen.py``);
    ``buffer``: TD3's replay size (None: rejax's default, 131 072)."""
    if unrolled:
        from sles_jax.engine.codegen import unroll_threefry

        unroll_threefry()
    from rejax import PPO, TD3

    s = SETTINGS[algorithm]
    if algorithm == "ppo":
        import gymnax

        env, env_params = gymnax.make("CartPole-v1")
        steps = max(steps, 2 * s["rollout"] * num_envs)  # at least two rollouts

        def make(total):
            return PPO.create(env=env, env_params=env_params, num_envs=num_envs, num_steps=s["rollout"],
                              num_epochs=s["epochs"], num_minibatches=s["minibatches"], total_timesteps=total,
                              eval_freq=total, skip_initial_evaluation=True, learning_rate=2.5e-4, gamma=0.99,
                              gae_lambda=0.95, clip_eps=0.2, ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5)
        return _timed(make, agents, steps, profile, num_envs)
    steps = max(steps, 200 * num_envs)  # at least as many vector steps as our timed chunk

    size = {} if buffer is None else {"buffer_size": buffer}  # the same in both runs: its sampling is O(size)

    def make(total):
        return TD3.create(env="Pendulum-v1", policy_delay=s["policy_delay"], target_noise=s["target_noise"],
                          target_noise_clip=s["noise_clip"], exploration_noise=s["noise"], batch_size=64,
                          num_envs=num_envs, fill_buffer=64 * num_envs, **size, learning_rate=1e-3,
                          gamma=s["gamma"], polyak=1.0 - s["tau"], total_timesteps=total, eval_freq=total,
                          skip_initial_evaluation=True, actor_kwargs={"activation": "relu"},
                          critic_kwargs={"activation": "relu"})
    return _timed(make, agents, steps, profile, num_envs)


def _timed(make, agents: int, steps: int, profile: bool, num_envs: int, calls: int = 3):
    """A rejax program's env-steps/s (all agents), timed as ours is: over ``steps`` steps that all learn.

    ``make(total)`` is the algorithm for a run of ``total`` env steps.  A fresh ``train`` spends its first
    ``fill_buffer`` steps filling the memory with no gradient step (at 64 environments a third of a
    12 800-step run), so the rate is that of the difference between a fresh run of ``2 x steps`` and one of
    ``steps`` (each the median of ``calls`` calls, interleaved): both pay the start and the fill, the
    difference is ``steps`` steps that all learn, on the code path rejax's users run (a vmapped fresh
    ``train``; continuing a passed-in state would batch its step counter and turn its conds into selects)."""
    import jax

    keys = jax.random.split(jax.random.PRNGKey(0), agents)
    programs = [jax.jit(jax.vmap(make(n).replace(eval_callback=lambda algo, ts, rng: ()).train)).lower(keys)
                .compile() for n in (steps, 2 * steps)]
    times = [[], []]
    for program in programs:
        jax.block_until_ready(program(keys))  # warm
    for _ in range(calls):
        for program, seconds in zip(programs, times):
            start = time.perf_counter()
            jax.block_until_ready(program(keys))
            seconds.append(time.perf_counter() - start)
    extra = statistics.median(times[1]) - statistics.median(times[0])
    if extra <= 0:
        raise RuntimeError(f"rejax's run of {2 * steps} steps was not slower than its run of {steps}: "
                           "the machine too noisy to time it")
    rate = agents * steps / extra
    if not profile:
        return rate
    from benchmarks.breakdown import profile_ops

    (short_s, short_ops), (long_s, long_ops) = (profile_ops(program, keys) for program in programs)
    return [rate, (long_ops - short_ops) / (steps / num_envs), (long_s - short_s) / (agents * steps) * 1e6]


def our_settings(algorithm: str, actors: int, pipeline: int = 0) -> dict:
    """Our config overrides for ``algorithm`` (td3 or ddpg) with ``SETTINGS``' values, as compared here."""
    s = SETTINGS[algorithm]
    overrides = dict(hidden=s["hidden"], gamma=s["gamma"], tau=s["tau"], exploration="gauss", gauss_sigma=s["noise"],
                     actors=actors, pipeline=pipeline)
    if algorithm == "td3":
        overrides.update(policy_delay=s["policy_delay"], target_noise=s["target_noise"], noise_clip=s["noise_clip"],
                         critic_action_layer=0)  # rejax's critic takes the action with the observation
    return overrides


def ours(algorithm: str, agents: int, profile: bool = False, actors: int = 1, pipeline: int = 0):
    """``[env-steps/s, fixed ms a chunk call, *profile]``: our rate (all agents, ``actors`` environments each, one
    gradient step per vector step; ``pipeline`` K: actors and learner on two devices) timed as rejax's is, the
    difference between chunks of twice the steps and of the steps (``throughput.measure_difference``), and what
    a chunk call costs beyond its steps (its dispatch, the episode's start and end, the metrics out)."""
    import jax

    from benchmarks.throughput import difference_graphs, measure_difference
    from sles_jax.engine import codegen

    codegen.configure()  # as a sweep runs: one CPU device per core (SLES_CPU_DEVICES=1 for one), unrolled Threefry

    if algorithm == "ppo":  # its defaults; timed over two rollouts
        steps, overrides = 2 * SETTINGS[algorithm]["rollout"], dict(actors=actors)
    else:
        steps, overrides = 200, our_settings(algorithm, actors, pipeline)
    rate, fixed_s = measure_difference(algorithm, agents, steps=steps, repeats=3, overrides=overrides)
    if not profile:
        return [rate * actors, fixed_s * 1e3]
    from benchmarks.breakdown import profile_ops

    profiled = []  # as rejax's: the difference between the two chunk lengths
    for _, chunk, carry, hp, _ in difference_graphs(algorithm, agents, steps, 2, overrides):
        carry, m = chunk(carry, hp)
        jax.block_until_ready(m)
        profiled.append(profile_ops(chunk, carry, hp))
    (short_s, short_ops), (long_s, long_ops) = profiled
    return [rate * actors, fixed_s * 1e3, (long_ops - short_ops) / steps,
            (long_s - short_s) / (agents * steps * actors) * 1e6]


def in_process(what: str, algorithm: str, *args) -> float | None:
    """``what``'s rate from a fresh process of this script; None where its library is missing."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    out = subprocess.run([sys.executable, __file__, "--algorithm", algorithm, "--only", json.dumps([what, *args])],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    if out.returncode == 3:
        return None
    if out.returncode:
        raise RuntimeError(f"{what} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algorithm", choices=sorted(SETTINGS), default="td3")
    p.add_argument("--agents", type=int, nargs="+", default=[1, 64])
    p.add_argument("--steps", type=int, default=2000, help="env steps per agent for rejax and SB3")
    p.add_argument("--no-sb3", action="store_true")
    p.add_argument("--num-envs", type=int, nargs="+", default=[1],
                   help="environments per agent: rejax's num_envs, our actors (one gradient step per vector step)")
    p.add_argument("--profile", action="store_true",
                   help="also profile one call of each JAX program: ops (kernels on a GPU) per step, op time")
    p.add_argument("--pipeline", type=int, default=0, metavar="K",
                   help="also our pipelined graph, exchanging every K steps (a column of its own)")
    p.add_argument("--rejax-unrolled", action="store_true",
                   help="also rejax with the unrolled Threefry lowering our engine gives the CPU (a column of its own)")
    p.add_argument("--rejax-buffer", type=int, metavar="N",
                   help="rejax TD3's replay size (default: its own, 131 072; it samples without replacement over "
                        "the whole memory, O(N) per minibatch -- ours samples O(batch))")
    p.add_argument("--repeat", type=int, default=1, metavar="N",
                   help="measure every cell N times, interleaved; print medians (ranges) and each round's ratios")
    p.add_argument("--only", help=argparse.SUPPRESS)  # one measurement, in the process this script starts
    args = p.parse_args()
    if args.only:
        what, *rest = json.loads(args.only)
        try:
            rate = {"sb3": sb3_rate, "rejax": rejax_rate, "ours": ours}[what](args.algorithm, *rest)
        except ImportError as e:
            print(e, file=sys.stderr)
            sys.exit(3)
        print(json.dumps(rate))
        return
    if args.profile and args.repeat > 1:
        p.error("--profile measures once: leave out --repeat")
    if args.rejax_buffer is not None and args.rejax_buffer < 64:
        p.error(f"invalid --rejax-buffer {args.rejax_buffer}: must hold a batch (>= 64)")
    from sles_jax.engine import codegen
    from sles_jax.engine.results import device_description

    a = args.algorithm
    sb3 = None if args.no_sb3 or a == "ppo" else in_process("sb3", a, args.steps)
    memory = "" if a == "ppo" else f"; rejax's replay size {args.rejax_buffer or 131_072:,}" + (
        "" if args.rejax_buffer else " (its default)")
    print(f"{a}; device: {device_description()}{memory}")
    given = os.environ.get("XLA_FLAGS", "")  # each side's process starts from it; ours adds determinism
    ours_flags = given if "xla_gpu_deterministic_ops" in given else f"{given} {codegen.DETERMINISTIC_FLAG}".strip()
    print(f"XLA_FLAGS (a GPU's mode): sles-jax {ours_flags!r} (its default: deterministic ops), "
          f"rejax {given!r} (XLA's default: not deterministic)\n")
    piped = [f"sles-jax {a} pipeline {args.pipeline}", "pipelined/rejax"] if args.pipeline else []
    unrolled = [f"rejax {REJAX[a]}, unrolled Threefry", "sles/rejax unrolled"] if args.rejax_unrolled else []
    extra = ["ops/step sles", "ops/step rejax", "op us/env-step sles", "op us/env-step rejax"] if args.profile else []
    cadence = ("one update of 4 epochs x 4 minibatches per 128-step rollout" if a == "ppo" else
               "one gradient step per vector step")
    print(f"Rates: environment steps per second, all agents together ({cadence} of num_envs environments)"
          + (f"; each cell the median (range) of {args.repeat} interleaved rounds, a ratio the median of the "
             "rounds' own ratios" if args.repeat > 1 else "") + ".\n")
    columns = ["agents", "num_envs", f"sles-jax {a}", f"rejax {REJAX[a]}", f"SB3 {a.upper()} (1 thread, 1 agent)",
               "sles/rejax", "sles/SB3", "sles ms/chunk call", *piped, *unrolled, *extra]
    print("| " + " | ".join(columns) + " |\n|" + "---:|" * len(columns))
    for agents, envs in ((n, e) for n in args.agents for e in args.num_envs):
        rounds, fixed, mine_ops, their_ops = [], [], [], []
        for _ in range(args.repeat):
            mine, call_ms, *mine_ops = in_process("ours", a, agents, args.profile, envs)
            fixed.append(call_ms)
            pipe = in_process("ours", a, agents, False, envs, args.pipeline)[0] if args.pipeline else None
            theirs = in_process("rejax", a, agents, args.steps, args.profile, envs, False, args.rejax_buffer) or 0
            fast = ((in_process("rejax", a, agents, args.steps, False, envs, True, args.rejax_buffer) or 0)
                    if args.rejax_unrolled else None)
            theirs, *their_ops = theirs if isinstance(theirs, list) else [theirs]
            rounds.append((mine, pipe, theirs, fast))
        mine, theirs = (_median([r[i] for r in rounds]) for i in (0, 2))
        cells = [_cell(mine), _cell(theirs) if theirs[0] else "-", f"{sb3:,.0f}" if sb3 else "-",
                 _ratio(rounds, 0) if theirs[0] else "-", f"{mine[0] / sb3:,.0f}x" if sb3 else "-",
                 f"{statistics.median(fixed):.2f}"]
        if args.pipeline:
            cells += [_cell(_median([r[1] for r in rounds])), _ratio(rounds, 1) if theirs[0] else "-"]
        if args.rejax_unrolled:
            fast = _median([r[3] for r in rounds])
            cells += [_cell(fast) if fast[0] else "-", _ratio(rounds, 0, over=3) if fast[0] else "-"]
        if args.profile:
            cells += [f"{mine_ops[0]:.0f}", f"{their_ops[0]:.0f}" if their_ops else "-", f"{mine_ops[1]:.3f}",
                      f"{their_ops[1]:.3f}" if their_ops else "-"]
        print(f"| {agents} | {envs} | " + " | ".join(cells) + " |", flush=True)
        if args.repeat > 1:
            print("  rounds (ours, " + ("pipelined, " if args.pipeline else "") + "rejax"
                  + (", rejax unrolled" if args.rejax_unrolled else "") + "): "
                  + "; ".join(", ".join(f"{x:,.0f}" for x in r if x is not None) for r in rounds), flush=True)


def _median(values: list) -> tuple:
    """``(median, low, high)`` of ``values``."""
    return statistics.median(values), min(values), max(values)


def _cell(rate: tuple) -> str:
    """A median rate, with its range where the rounds differ."""
    median, low, high = rate
    return f"{median:,.0f}" if low == high else f"{median:,.0f} ({low:,.0f}-{high:,.0f})"


def _ratio(rounds: list, which: int, over: int = 2) -> str:
    """Ours (``which`` 0) or pipelined (1) over rejax (``over`` 2; 3: rejax unrolled): the median of the
    rounds' ratios, with their range."""
    ratios = [r[which] / r[over] for r in rounds]
    if len(ratios) == 1:
        return f"{ratios[0]:.2f}x"
    median, low, high = _median(ratios)
    return f"{median:.2f}x ({low:.2f}-{high:.2f})"


if __name__ == "__main__":
    main()
