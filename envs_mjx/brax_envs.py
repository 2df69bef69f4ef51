"""Brax's own environments through the project's contract: ``--set env=brax:inverted_pendulum``.

``brax.envs.get_environment(name)`` (on the environment's default backend: ``generalized`` for
``inverted_pendulum``) is ``MjxEnv``-like, so the Playground adapter (``envs_mjx/playground.py``) hosts it: its
reward, its ``done`` as a termination, [-1, 1] actions (which Brax's step maps onto the actuators' control range),
the loop's window (1 000 steps by default, Brax's episode length) as the time limit.
"""
from __future__ import annotations

import functools

from envs_mjx.playground import FIELDS, REWARDS, Adapted  # noqa: F401  (the adapter module's declarations)

EPISODE_LENGTH = 1000  # brax.envs.training's default


@functools.cache
def adapter(name: str) -> Adapted:
    import brax.envs

    return Adapted(name, brax.envs.get_environment(name), EPISODE_LENGTH)


def names() -> tuple:
    """Brax's registered environments (``brax:NAME``); none without Brax installed."""
    try:
        import brax.envs
    except ImportError:
        return ()
    return tuple(sorted(brax.envs._envs))
