"""Trained agents outside JAX code: ``load_policy(run_dir, index)(obs) -> action``."""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs_mjx
from sles_jax import results
from sles_jax.config import Config, ConfigError, Static, coerce, hparams
from sles_jax.train import learners


class Policy:
    """The greedy policy of one saved agent; call it on a NumPy observation (or a batch of them)."""

    def __init__(self, config: Config, static: Static, params):
        self.config, self.static = config, static
        env = envs_mjx.get(static.env)
        self.obs_size = env.obs_size(static)
        self._env_params = env.params_from(static, hparams(config))
        self._mask = env.action_mask(self._env_params)
        greedy = learners(static, env).greedy
        self._act = jax.jit(lambda p, obs: greedy(p, obs, self._mask))
        self.params = jax.device_put(params)

    def __call__(self, obs):
        obs = np.asarray(obs)
        if obs.shape[-1] != self.obs_size:
            raise ValueError(f"observation has {obs.shape[-1]} entries, the policy expects {self.obs_size}")
        return np.asarray(self._act(self.params, jnp.asarray(obs)))


def load_policy(run_dir: str | Path, index: int) -> Policy:
    """The greedy policy of agent ``index`` of a finished sweep in ``run_dir``."""
    meta = results.read_config(Path(run_dir))
    if not 0 <= index < len(meta["agents"]):
        raise ConfigError(f"invalid agent index {index}: {run_dir} has agents 0..{len(meta['agents']) - 1}")
    config = Config(**{k: coerce(k, v) for k, v in meta["agents"][index].items()})
    graph = next(g for g in meta["graphs"] if index in g["agents"])
    static = Static(**{k: tuple(v) if isinstance(v, list) else v for k, v in graph["static"].items()})
    return Policy(config, static, results.load_params(Path(run_dir), index))
