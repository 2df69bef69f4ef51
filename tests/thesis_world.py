"""Hand-built run directories whose answers are known, for the claims' tests.

``build(root, world)`` writes every run the claims read (OU study, timing,
bit-flip protocol with both rewards, pendulum with both rewards, rover) from
hand-chosen numbers: in the ``"thesis"`` world every finding of the thesis
holds by construction (bit-flip: an attempt at n solves iff n <= the cell's
capacity below; pendulum: a fixed test return per method plus seed noise of
+-4; ...), in the ``"null"`` world every arm is the same up to seed noise that cancels
between arms.
Nothing here runs the code under test.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sles_jax.engine import results

SEEDS = 5
SCALE = 2  # bit-flip: each k below counts SCALE attempts, so SCALE * SEEDS attempts per n (the report's protocol
ATTEMPTS = SCALE * SEEDS  # intervals draw the arms' joint outcomes, smoothed: a contrast needs that many, issue 45)
N = 16
# bit-flip, per (reward, algorithm): memory -> (cap, k) at the large batch: attempts (seeds) 0 .. SCALE k - 1 solve every
# n <= cap and no attempt solves a larger n; non-shaped at the large batch, every attempt solves n = 1 (so that each method
# on its own is seen to find larger n harder).  k is what the success rate sees ("solves more consistently": DDQN's
# k is DQN's + 1 at the same caps), cap what the largest solved n sees.  Non-shaped, at the small batch, every
# memory but EXPR solves with half the attempts ("larger batch sizes ... with HER, HERGD or PPROP really help");
# shaped, both batches alike.  (The report's protocol intervals redraw outcomes from smoothed rates, so
# contrasts of a single n or a single consistent attempt are not decided: these are wide on purpose.)
CAPS = {
    ("nonshaped", "ddqn"): {"EXPR": (5, 2), "PPROP": (5, 2), "HER": (10, 5), "HERGD": (8, 3), "HERGD(PPROP)": (11, 5)},
    ("nonshaped", "dqn"): {"EXPR": (5, 1), "PPROP": (5, 1), "HER": (10, 4), "HERGD": (8, 2), "HERGD(PPROP)": (11, 4)},
    ("nonshaped", "ddpg"): {"EXPR": (3, 2), "PPROP": (3, 2), "HER": (5, 3), "HERGD": (4, 2), "HERGD(PPROP)": (6, 5)},
    ("shaped", "ddqn"): {"EXPR": (12, 4), "PPROP": (14, 5), "HER": (11, 3), "HERGD": (11, 3), "HERGD(PPROP)": (11, 3)},
    ("shaped", "dqn"): {"EXPR": (12, 3), "PPROP": (14, 4), "HER": (11, 2), "HERGD": (11, 2), "HERGD(PPROP)": (11, 2)},
    # DDPG gains nothing from shaping on average ("not much better"): +3, +2, -2, -1, -2 in largest n (large batch)
    ("shaped", "ddpg"): {"EXPR": (6, 4), "PPROP": (5, 3), "HER": (3, 2), "HERGD": (3, 2), "HERGD(PPROP)": (4, 2)},
}
MEMORY = {"EXPR": ("expr", "none"), "PPROP": ("pprop", "none"), "HER": ("expr", "her"), "HERGD": ("expr", "hergd"),
          "HERGD(PPROP)": ("pprop", "hergd")}
BATCHES = (16, 128)
# pendulum test return per (algorithm, exploration, memory); large batch +15, small -15 (non-HERGD, non-shaped);
# shaped PPROP loses 40 more at the small batch
PEND = {
    "shaped": {("ddpg", "egc", "EXPR"): -200, ("ddpg", "egc", "PPROP"): -230, ("ddpg", "ou", "EXPR"): -260,
               ("ddpg", "ou", "PPROP"): -290, ("ddqn", "eg", "EXPR"): -500, ("ddqn", "eg", "PPROP"): -530,
               ("dqn", "eg", "EXPR"): -700, ("dqn", "eg", "PPROP"): -730,
               # HER and HERGD "performed poorly" with the shaped reward (3.4.3)
               **{(a, e, m): v - 150 for (a, e), v in ((("ddpg", "egc"), -200), (("ddpg", "ou"), -260),
                                                         (("ddqn", "eg"), -500), (("dqn", "eg"), -700))
                  for m in ("HER", "HERGD")}},
    "nonshaped": {("ddpg", "egc", "EXPR"): -40, ("ddpg", "egc", "PPROP"): -140, ("ddpg", "ou", "EXPR"): -120,
                  ("ddpg", "ou", "PPROP"): -180, ("ddqn", "eg", "EXPR"): -50, ("ddqn", "eg", "PPROP"): -150,
                  ("dqn", "eg", "EXPR"): -250, ("dqn", "eg", "PPROP"): -260, ("ddpg", "egc", "HERGD"): -290,
                  ("ddpg", "ou", "HERGD"): -290, ("ddqn", "eg", "HERGD"): -290, ("dqn", "eg", "HERGD"): -290,
                  # HER "quite the same result as HERGD" (3.4.3)
                  ("ddpg", "egc", "HER"): -285, ("ddpg", "ou", "HER"): -285, ("ddqn", "eg", "HER"): -285,
                  ("dqn", "eg", "HER"): -285},
}


def _write(run_dir: Path, meta: dict, summary: list[dict], curves: dict | None = None) -> Path:
    run_dir.mkdir(parents=True)
    meta = {"graphs": [{"static": {}, "agents": list(range(len(meta["agents"])))}], **meta}
    (run_dir / "config.json").write_text(json.dumps(meta))
    if curves is not None:
        results.write_npz(run_dir / "curves.npz", curves)
    results.write_csv(run_dir / "summary.csv", summary)
    return run_dir


def _agent(**kw) -> dict:
    return {"exploration": None, "replay": "expr", "hindsight": "none", "batch_size": 64, "n": 8, "n_max": N,
            "episodes": 50, "steps_per_episode": 200, "eval_episodes": 1, "eval_every": 1, "seed": 0, **kw}


def bitflip(root: Path, reward: str, world: str) -> Path:
    agents, summary = [], []
    for algorithm in ("dqn", "ddqn", "ddpg"):
        for memory, (replay, hindsight) in MEMORY.items():
            for b, batch in enumerate(BATCHES):
                cap, k = CAPS[(reward, algorithm)][memory] if world == "thesis" else (6, SEEDS)
                solving = SCALE * k  # attempts 0 .. solving - 1 solve
                if reward == "nonshaped" and memory != "EXPR" and batch == BATCHES[0]:
                    solving = SCALE * k // 2
                for n in range(1, N + 1):
                    for seed in range(ATTEMPTS):
                        agents.append(_agent(env="bitflip", algorithm=algorithm, replay=replay, hindsight=hindsight,
                                             reward=reward, batch_size=batch, n=n, seed=seed,
                                             exploration="eg" if algorithm != "ddpg" else "egc"))
                        easy = n <= 2 and reward == "nonshaped" and batch == BATCHES[-1]  # every attempt solves it
                        solved = (easy or n <= cap and seed < solving if world == "thesis"
                                  else (n <= cap or (n + seed) % 3 == 0))
                        first = 3 + seed % 2 + (algorithm == "ddqn" and world == "thesis")  # DDQN needs longer
                        summary.append({"agent": len(summary), "solved_episode": first if solved else ""})
    return _write(root / f"bitflip_{reward}", {"grid": f"bitflip_{reward}", "task": "bitflip_protocol",
                                               "agents": agents}, summary)


def pendulum(root: Path, reward: str, world: str) -> Path:
    rng = np.random.default_rng(1)
    agents, returns, reached, upright = [], [], [], []
    for (algorithm, exploration, memory), value in PEND[reward].items():
        replay, hindsight = MEMORY[memory]
        for batch in BATCHES:
            for seed in range(SEEDS):
                agents.append(_agent(env="pendulum", algorithm=algorithm, exploration=exploration, replay=replay,
                                     hindsight=hindsight, reward=reward, batch_size=batch, seed=seed, episodes=100,
                                     steps_per_episode=300, eval_episodes=4, eval_every=10, max_torque=1.0))
                v = value if world == "thesis" else -300.0
                if world == "thesis" and memory != "HERGD":
                    v += 15 if batch == BATCHES[1] else -15
                    if reward == "shaped" and memory == "PPROP" and batch == BATCHES[0]:
                        v -= 40
                if world == "thesis":
                    returns.append(v + rng.uniform(-4, 4, size=(10, 4)))
                else:  # seeds spread by +-100, in opposite directions for alternate agents: no arm differs
                    returns.append(np.full((10, 4), v + (seed - 2) * 50.0 * (-1) ** len(agents)))
                share = ((0.9 if algorithm == "ddpg" else 0.3) if reward == "shaped" else 0.1) if world == "thesis" \
                    else 0.5
                reached.append(np.arange(40).reshape(10, 4) % 10 < share * 10)
                # the share of test steps upright: DDPG holds the top in 70 % of its shaped steps, the value
                # learners in 30 %, every learner in 10 % of its non-shaped ones (null world: 50 %)
                held = ((0.7 if algorithm == "ddpg" else 0.3) if reward == "shaped" else 0.1) if world == "thesis" \
                    else 0.5
                upright.append(held + rng.uniform(-0.02, 0.02, size=(10, 4)))
    episodes = np.broadcast_to(np.arange(10, 101, 10, dtype=np.int32), (len(agents), 10)).copy()
    curves = {"eval_episode": episodes, "eval_return": np.array(returns, np.float32),
              "eval_solved": np.array(reached), "eval_upright": np.array(upright, np.float32)}
    return _write(root / f"pendulum_{reward}", {"grid": f"pendulum_{reward}", "task": "train", "agents": agents},
                  [{"agent": i} for i in range(len(agents))], curves)


ROVER_SEEDS = 20  # 5 seeds that never charge cannot show a rate below 10 % (stats.jeffreys_floor); 20 can


def rover(root: Path, world: str, last_episode: int = 1500) -> Path:
    episodes = np.arange(50, last_episode + 1, 50)
    agents, returns, charged, turn, away = [], [], [], [], []
    for kind in ("simple", "real"):
        for seed in range(ROVER_SEEDS):
            agents.append(_agent(env="rover", algorithm="ddpg", exploration="ou", reward="hybrid", rover_agent=kind,
                                 seed=seed, episodes=1500, steps_per_episode=500, eval_every=50, eval_episodes=2))
            if kind == "simple" and world == "thesis":
                curve = np.minimum(-5000 + 30.0 * episodes, 25000) + 100 * seed
            else:
                curve = np.full(len(episodes), -4000.0 + 100 * seed)
            returns.append(np.repeat(curve[:, None], 2, axis=1))
            docked = np.repeat((curve > 0)[:, None], 2, axis=1)
            docked[-1, 1] &= seed != 0  # one missed test episode: the docking shares are not all 1
            if kind == "real" and world == "thesis" and seed < ROVER_SEEDS // 2:
                docked[len(episodes) // 2, 0] = True  # charged once mid-run, not repeated ("will not learn to repeat")
            charged.append(docked)
            # the real agent spins in place (0.1 rad a step one way, 0.1 m from its start) in 3 of every 4 test episodes
            # (thesis world), the simple one drives (0.005 rad a step, 1 m off); null world: both spin in half
            spins = np.arange(2 * len(episodes)).reshape(-1, 2) % 4 < (3 if kind == "real" and world == "thesis"
                                                                      else 0 if world == "thesis" else 2)
            turn.append(np.where(spins, 0.1, 0.005).astype(np.float32))
            away.append(np.where(spins, 0.1, 1.0).astype(np.float32))
    curves = {"eval_episode": np.broadcast_to(episodes.astype(np.int32), (len(agents), len(episodes))).copy(),
              "eval_return": np.array(returns, np.float32), "eval_solved": np.array(charged),
              "eval_turn": np.array(turn), "eval_away": np.array(away),
              "eval_steps": np.full(np.shape(turn), 500, np.int32)}
    return _write(root / "rover", {"grid": "rover", "task": "train", "agents": agents},
                  [{"agent": i} for i in range(len(agents))], curves)


def ou(root: Path, world: str) -> Path:
    rng = np.random.default_rng(2)
    runs, windows = 50, 20
    rows = []  # (process, theta, sigma, near_zero, near_bounds, window curve)
    for theta, sigma, zero, bounds in ((0.15, 0.3, 0.15, 0.2), (0.3, 0.2, 0.4, 0.001), (0.3, 0.3, 0.25, 0.12)):
        rows.append(("ou", theta, sigma, zero, bounds, np.full(windows, 0.4)))
    t = np.arange(windows) / (windows - 1)
    fall = 0.6 * (1 - t)
    rise = np.where(t < 0.7, 0.6 - 0.7 * t, 0.11 + 0.8 * (t - 0.7))  # falls to 0.11, rises to 0.35
    for theta, sigma in ((0.3, 0.3), (1.0, 0.5), (0.5, 1.0)):
        for process in ("oua", "oua_feedback", "oua_overrun"):
            rows.append((process, theta, sigma, 0.3, 0.05, rise if world == "thesis" else fall))
    noise = lambda shape: rng.uniform(-0.002, 0.002, size=shape)  # noqa: E731
    arrays = {"exploration": np.array([r[0] for r in rows]), "theta": np.array([r[1] for r in rows]),
              "sigma": np.array([r[2] for r in rows]),
              "near_zero_runs": np.array([r[3] + noise(runs) for r in rows]),
              "at_bounds_runs": np.array([r[4] + noise(runs) for r in rows]),
              "window_abs": np.array([r[5] + noise((runs, windows)) for r in rows])}
    run_dir = root / "ou_params"
    agents = [{"env": "pendulum", "exploration": r[0], "ou_theta": r[1], "ou_sigma": r[2]} for r in rows]
    _write(run_dir, {"grid": "ou_params", "task": "ou_study", "agents": agents}, [{"row": 0}])
    results.write_npz(run_dir / "ou.npz", arrays)
    return run_dir


def timing(root: Path, world: str) -> Path:
    rng = np.random.default_rng(3)
    rows = []
    cost = {"expr": 1.0, "pprop": 1.6, "her": 1.1, "hergd_pprop": 1.7}
    for env, reward, memories, batches in (("bitflip", "nonshaped", tuple(cost), BATCHES),
                                           ("bitflip", "shaped", ("expr",), BATCHES),
                                           ("pendulum", "shaped", ("expr", "pprop", "her"), (64,))):
        for family, base in (("dqn", 0.01), ("ddpg", 0.02)):
            for memory in memories:
                for batch in batches:
                    for r in range(5):
                        s = base * cost[memory] * (1.5 if batch == 128 else 1.0) if world == "thesis" else 0.01
                        rows.append({"graph": f"{env}-{reward}/{family}/{memory}/{batch}", "env": env,
                                     "reward": reward, "family": family,
                                     "memory": memory, "batch_size": batch, "session": r, "repeat": 0,
                                     "seconds_per_episode": s * rng.uniform(0.97, 1.03), "device": "hand-built"})
    run_dir = root / "timing"
    agents = [{k: r[k] for k in ("env", "reward", "family", "memory", "batch_size")} for r in rows
              if r["repeat"] == 0]
    _write(run_dir, {"grid": "timing", "task": "timing", "agents": agents}, rows)
    results.write_csv(run_dir / "timing.csv", rows)
    return run_dir


def build(root: Path, world: str = "thesis") -> dict[str, Path]:
    """Every run the claims read, as ``{run name: directory}``."""
    root = Path(root) / world
    return {"ou_params": ou(root, world), "timing": timing(root, world),
            "bitflip_nonshaped": bitflip(root, "nonshaped", world), "bitflip_shaped": bitflip(root, "shaped", world),
            "pendulum_shaped": pendulum(root, "shaped", world), "pendulum_nonshaped": pendulum(root, "nonshaped", world),
            "rover": rover(root, world)}
