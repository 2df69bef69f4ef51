"""Tuned settings per (environment, learner), as RL-Zoo ships them: what a run takes when it names only the
environment and the learner (issue 46).

A preset sits under the grid.  Precedence, lowest first: the config's defaults (the learner's own,
``algorithms/<learner>.py: DEFAULTS``), the environment's ``default_config()``, the preset of the agent's
``(env, algorithm)``, the grid's ``base``, its axes, then ``--set``; so ``--grid defaults --set
env=gymnax:CartPole-v1 --set algorithm=ddqn`` trains :data:`PRESETS`' ``cartpole_ddqn`` and anything set
by hand wins over it (a run that sets its own ``episodes`` keeps the default chunks and tests:
:func:`settings_for`).  ``--set preset=none`` gives the raw defaults, ``--set preset=NAME`` asks for a row by
name (it must be the agent's env and learner).  Every agent's ``config.json`` entry names its preset
(``none`` where none applied) and the run's ``presets`` section holds the values each one set.

The thesis's own tasks (``bitflip``, ``pendulum``, ``rover``) have no preset: table 3.1 stays their default.
Each row says how it was chosen (``tuned``) and what it reached (``result``): the mean over 8 training
seeds (100-107, none tuned on) of each seed's greedy policy in Gymnasium's environment of the task, 100
episodes on reset seeds 10 000-10 099, with the 95 % t interval over seeds, from ``python
benchmarks/presets.py`` (``benchmarks/RESULTS.md``).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Preset:
    name: str
    env: str
    algorithm: str
    settings: dict  # config fields; never env, algorithm or seed
    tuned: str  # how the settings were chosen
    result: str  # what they reached, judged as the module docstring says


REPLAY = {"chunk_episodes": 10, "eval_every": 20, "eval_episodes": 10}
DQN_CLASSIC = {"episodes": 200, "gamma": 0.99, "eps_end": 0.05, "explore_steps": 20_000, "batch_size": 128,
               "capacity": 10_000, "lr": 1e-4, "tau": 0.005, **REPLAY,  # sweeps/gymnax_cartpole's choice
               "keep_best": True}  # the policy of the best greedy test, as RL-Zoo keeps EvalCallback's best model
ROLLOUTS = {"chunk_episodes": 25, "eval_every": 25, "eval_episodes": 2}
PENDULUM = {"episodes": 100, "chunk_episodes": 10, "eval_every": 10, "eval_episodes": 2}  # 20 000 steps

PRESETS = (
    Preset("cartpole_ddqn", "gymnax:CartPole-v1", "ddqn", DQN_CLASSIC,
           "python -m sles_jax.sweep --grid gymnax_cartpole (seeds 0-4): capacity 10k, lr 1e-4, tau 0.005",
           "8 seeds x 100,000 steps, in CartPole-v1: 491.0 [480.2, 501.9], PASS (bar 475)"),
    Preset("cartpole_dqn", "gymnax:CartPole-v1", "dqn", DQN_CLASSIC,
           "cartpole_ddqn's settings", "8 seeds x 100,000 steps, in CartPole-v1: 498.5 [496.3, 500.7], PASS (bar 475)"),
    Preset("cartpole_ppo", "gymnax:CartPole-v1", "ppo", {"actors": 4, "episodes": 250, **ROLLOUTS},
           "benchmarks/learning_gymnax.py --task cartpole-pg, actors 4 against 8 on seeds 0-7 (RESULTS.md, PPO)",
           "8 seeds x 500,000 steps, in CartPole-v1: 500.0 [500.0, 500.0], PASS (bar 475)"),
    Preset("cartpole_a2c", "gymnax:CartPole-v1", "a2c", {"episodes": 125, **ROLLOUTS},
           "A2C's defaults (16 actors, T 5), 1 000 000 steps",
           "8 seeds x 1,000,000 steps, in CartPole-v1: 500.0 [500.0, 500.0], PASS (bar 475)"),
    Preset("acrobot_ddqn", "gymnax:Acrobot-v1", "ddqn", {**DQN_CLASSIC, "episodes": 100},
           "cartpole_ddqn's settings, 50 000 steps",
           "8 seeds x 50,000 steps, in Acrobot-v1: -86.8 [-92.8, -80.7], PASS (bar -100)"),
    Preset("acrobot_dqn", "gymnax:Acrobot-v1", "dqn", {**DQN_CLASSIC, "episodes": 100},
           "cartpole_ddqn's settings, 50 000 steps",
           "8 seeds x 50,000 steps, in Acrobot-v1: -98.9 [-113.3, -84.5], PASS (bar -100)"),
    Preset("acrobot_ppo", "gymnax:Acrobot-v1", "ppo", {"actors": 4, "episodes": 250, **ROLLOUTS},
           "cartpole_ppo's settings", "8 seeds x 500,000 steps, in Acrobot-v1: -84.1 [-85.7, -82.4], PASS (bar -100)"),
    Preset("acrobot_a2c", "gymnax:Acrobot-v1", "a2c", {"episodes": 125, **ROLLOUTS},
           "cartpole_a2c's settings",
           "8 seeds x 1,000,000 steps, in Acrobot-v1: -83.4 [-84.8, -82.0], PASS (bar -100)"),
    Preset("pendulum_ddpg", "gymnax:Pendulum-v1", "ddpg", PENDULUM, "DDPG's defaults (table 3.1), 20 000 steps",
           "8 seeds x 20,000 steps, in Pendulum-v1: -140.7 [-142.8, -138.6], PASS (bar -200)"),
    Preset("pendulum_td3", "gymnax:Pendulum-v1", "td3", PENDULUM, "TD3's defaults (its paper's), 20 000 steps",
           "8 seeds x 20,000 steps, in Pendulum-v1: -136.2 [-138.8, -133.6], PASS (bar -200)"),
    Preset("pendulum_sac", "gymnax:Pendulum-v1", "sac", PENDULUM, "SAC's defaults (its paper's), 20 000 steps",
           "8 seeds x 20,000 steps, in Pendulum-v1: -132.4 [-133.0, -131.7], PASS (bar -200)"),
    Preset("pendulum_ppo", "gymnax:Pendulum-v1", "ppo",
           {"norm_obs": True, "episodes": 1250, "chunk_episodes": 50, "eval_every": 50, "eval_episodes": 2},
           "benchmarks/learning_gymnax.py --task pendulum, norm_obs and 800k against 2M steps (RESULTS.md, PPO)",
           "8 seeds x 2,000,000 steps, in Pendulum-v1: -195.7 [-247.5, -143.8], PASS (bar -200)"),
    Preset("inverted_pendulum_sac", "brax:inverted_pendulum", "sac",
           {"episodes": 20, "chunk_episodes": 5, "eval_every": 5, "eval_episodes": 2},
           "SAC's defaults, 20 episodes of 1 000 steps",
           "8 seeds x 20,000 steps, in InvertedPendulum-v5: 1000.0 [1000.0, 1000.0], PASS (bar 950)"),
)
BY_NAME = {p.name: p for p in PRESETS}
SCHEDULE = ("chunk_episodes", "eval_every")  # fitted to a preset's episodes
CHOICES = ("auto", "none", *BY_NAME)


def of(env: str, algorithm: str) -> Preset | None:
    """The preset of ``(env, algorithm)``, if it has one."""
    return next((p for p in PRESETS if (p.env, p.algorithm) == (env, algorithm)), None)


def chosen(env: str, algorithm: str, asked: str) -> Preset | None:
    """The preset an agent asks for: ``asked`` is ``auto`` (its own, if any), ``none`` or a row's name (which
    :func:`mismatch` checks against the agent)."""
    if asked == "none":
        return None
    return of(env, algorithm) if asked == "auto" else BY_NAME[asked]


def mismatch(preset: Preset, env: str, algorithm: str) -> str | None:
    """Why ``preset`` cannot apply to an agent of ``env`` and ``algorithm``, or None."""
    if (preset.env, preset.algorithm) != (env, algorithm):
        return f"it is for {preset.algorithm} on {preset.env}, not {algorithm} on {env} (--list presets)"
    return None


def settings_for(preset: Preset, chosen: dict) -> dict:
    """The settings ``preset`` gives an agent whose grid point and ``--set`` choose ``chosen``: where those set
    ``episodes``, the preset's chunking and test schedule (:data:`SCHEDULE`, fitted to its own episodes) is
    left to the defaults."""
    return {k: v for k, v in preset.settings.items() if "episodes" not in chosen or k not in SCHEDULE}


def used(configs) -> dict:
    """``{name: the values its agents took from it}`` for the presets ``configs`` took (a run's
    ``config.json``; a value that a grid or ``--set`` replaced in any of its agents is left out)."""
    names = dict.fromkeys(c.preset for c in configs if c.preset in BY_NAME)
    return {name: {k: v for k, v in BY_NAME[name].settings.items()
                   if all(getattr(c, k) == v for c in configs if c.preset == name)} for name in names}


def lines(configs) -> list[str]:
    """A line per preset ``configs`` took, with the values it set (printed as a sweep starts)."""
    return [f"preset {name}: " + ", ".join(f"{k}={v}" for k, v in values.items())
            + " (tuned for its env and learner; --set preset=none for the raw defaults)"
            for name, values in used(configs).items()]


def describe() -> str:
    """The table for ``--list presets``."""
    lines = []
    for p in PRESETS:
        lines.append(f"{p.name:<22} {p.algorithm:<5} {p.env:<24} " + ", ".join(f"{k}={v}" for k, v in p.settings.items()))
        lines.append(f"{'':<22} tuned: {p.tuned}; result: {p.result}")
    return "\n".join(lines)
