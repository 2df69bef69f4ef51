"""The thesis's components: learners (M), exploration (E), replay memories (RM).

Learners register here, one module each (``LEARNERS``); a learner module
declares what the rest of the system needs from it
(``sles_jax.declare.LearnerModule``).  Adding a learner is a new module and
one line below.
"""
from __future__ import annotations

import importlib
from types import ModuleType

LEARNERS = (
    "dqn",
    "ddpg",
    "td3",
    "sac",
    "ppo",
    "a2c",
)


def get(family: str) -> ModuleType:
    """The learner module ``algorithms/<family>.py``."""
    if family not in LEARNERS:
        raise KeyError(family)
    return importlib.import_module(f"algorithms.{family}")


def learners() -> list[ModuleType]:
    return [get(name) for name in LEARNERS]


def family_of(algorithm: str) -> str:
    """The learner family that implements ``algorithm`` (``ddqn`` -> ``dqn``)."""
    for name in LEARNERS:
        if algorithm in get(name).ALGORITHMS:
            return name
    raise KeyError(algorithm)


def algorithm_names() -> tuple:
    return tuple(a for m in learners() for a in m.ALGORITHMS)
