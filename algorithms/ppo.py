"""PPO (Schulman et al. 2017, "Proximal Policy Optimization Algorithms", algorithm 1): E actors collect T
steps each, then ``epochs`` passes of minibatch Adam steps on the clipped surrogate, the value loss and an
entropy bonus (``algorithms/policy_gradient.py`` holds the pieces).

Defaults (:data:`DEFAULTS`) are the paper's Atari settings (table 5) where they carry over -- 8 actors, T 128,
Adam 2.5e-4 annealed linearly to 0, gamma 0.99, GAE lambda 0.95, entropy 0.01 -- with the clip range 0.2 of
its continuous-control experiments (sec. 6.1, table 3), 4 epochs of 4 minibatches, value coefficient 0.5 and
gradients clipped to norm 0.5 as the reference implementations (OpenAI baselines' ppo2, CleanRL) use for
classic control, and 64-64 networks (sec. 6.1).
"""
from algorithms import policy_gradient as pg

ALGORITHMS = ("ppo",)
ROLLOUT, DISCRETE, PASSES, FIELDS, DERIVED = pg.ROLLOUT, pg.DISCRETE, pg.PASSES, pg.FIELDS, pg.DERIVED
DEFAULTS = {"exploration": "none", "gamma": 0.99, "hidden": (64, 64), "warmup_steps": 0, "actors": 8}
make, acting_network = pg.make, pg.acting_network


def check(cfg):
    return pg.check(cfg) if cfg.algorithm in ALGORITHMS else None
