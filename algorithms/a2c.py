"""A2C: the synchronous form of A3C (Mnih et al. 2016, "Asynchronous Methods for Deep Reinforcement
Learning", algorithm S3): E actors step T = 5 steps each, then one gradient step of the policy gradient with
n-step returns (GAE lambda 1: each step's return bootstrapped at the rollout's end), the value loss and an
entropy bonus; one epoch of one minibatch of ``algorithms/policy_gradient.py``, so PPO's ratio is 1 and its
clipping never acts.

Defaults (:data:`DEFAULTS`) are the paper's: 16 actors (its 16 threads), t_max 5, RMSProp (decay 0.99) at
7e-4 annealed linearly to 0, gamma 0.99, entropy 0.01; value coefficient 0.5 and gradient norm 0.5 as OpenAI
baselines' A2C.
"""
import optax

from algorithms import policy_gradient as pg

ALGORITHMS = ("a2c",)
ROLLOUT, DISCRETE, PASSES, FIELDS, DERIVED = pg.ROLLOUT, pg.DISCRETE, pg.PASSES, pg.FIELDS, pg.DERIVED
DEFAULTS = {"exploration": "none", "gamma": 0.99, "hidden": (64, 64), "warmup_steps": 0, "actors": 16,
            "rollout_steps": 5, "epochs": 1, "minibatches": 1, "pg_lr": 7e-4, "gae_lambda": 1.0,
            "clip_value": False}
acting_network = pg.acting_network


def make(hidden, action_size: int, discrete: bool, rollout_steps: int, epochs: int, minibatches: int):
    """The policy-gradient learner with RMSProp's scaling (A3C's optimiser)."""
    return pg.make(hidden, action_size, discrete, rollout_steps, epochs, minibatches,
                   optimizer=optax.scale_by_rms(decay=0.99, eps=1e-5))


def check(cfg):
    return pg.check(cfg) if cfg.algorithm in ALGORITHMS else None
