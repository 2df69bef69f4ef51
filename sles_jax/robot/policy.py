"""Trained agents outside JAX code: ``load_policy(run_dir, index)(obs) -> action``."""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sles_jax.declare import env_hook
from sles_jax.engine import results
from sles_jax.engine.config import Config, ConfigError, Static, hparams, static_of
from sles_jax.engine.agent_state import features
from sles_jax.engine.train import loop_of
from sles_jax.robot import wire


class Policy:
    """The greedy policy of one saved agent, as the environment's action (a bit index, a torque in N*m).

    Call it on a NumPy observation or a batch of them.  A goal-conditioned agent
    (HER, HERGD, goal) also takes ``goal=``; by default the task's fixed goal.
    """

    def __init__(self, config: Config, static: Static, params, discovered: bool = False, run: int = 0,
                 index: int = 0):
        self.config, self.static, self.discovered = config, static, discovered
        self.run, self.index = run, index  # the fingerprint a robot names it by (sles_jax.robot.wire)
        self.traces = 0  # compilations of the acting function so far
        loop = loop_of(static)
        env, actions, learner = loop.env, loop.actions, loop.learner
        self.obs_size = env.obs_size(static)
        hp = jax.tree.map(jnp.asarray, hparams(config))
        env_params = env.params_from(static, hp)
        mask = actions.mask(env_params)
        fixed, goal = bool(env_hook(env, "goal_is_fixed")(env_params)), env_hook(env, "goal")
        task_goal = jax.jit(lambda p, k: goal(p, env.reset(p, k)[0]))  # compiled: an env's reset is many ops
        self.default_goal = np.asarray(task_goal(env_params, jax.random.PRNGKey(0))) if fixed else None

        def act(p, obs, goal):
            self.traces += 1  # at trace time only
            x = features(loop, obs, goal, hp, jnp.bool_(discovered))
            return actions.to_env(learner.greedy(p, x, mask), env_params)

        self._act_one = act
        self._act = jax.jit(jax.vmap(act, in_axes=(None, 0, 0)))
        self.params = jax.device_put(params)

    def traced(self, obs, goal):
        """The greedy action for one observation and goal inside traced JAX code (``lax.scan``, ``vmap``)."""
        return self._act_one(self.params, obs, goal)

    def __call__(self, obs, goal=None):
        obs = np.asarray(obs)
        if obs.ndim == 0 or obs.shape[-1] != self.obs_size:
            raise ValueError(f"observation has shape {obs.shape}, the policy expects (..., {self.obs_size})")
        if goal is None:
            if self.default_goal is None:
                raise ValueError("this agent was trained on random goals: pass goal=")
            goal = self.default_goal
        flat = obs.reshape(-1, self.obs_size)
        goals = np.broadcast_to(np.asarray(goal), flat.shape)
        out = np.asarray(self._act(self.params, jnp.asarray(flat), jnp.asarray(goals)))
        return out.reshape(obs.shape[:-1] + out.shape[1:])


def saved_agent(run_dir: str | Path, index: int) -> tuple[Config, Static]:
    """The resolved config and the graph's static config of agent ``index`` of a run directory."""
    meta = results.read_config(Path(run_dir))
    if not 0 <= index < len(meta["agents"]):
        raise ConfigError(f"invalid agent index {index}: {run_dir} has agents 0..{len(meta['agents']) - 1}")
    config = results.agent_configs(meta)[index]
    graph = next((g for g in meta["graphs"] if index in g["agents"]), None)
    if graph is None:
        raise results.damaged(Path(run_dir) / "config.json", f"without a graph for agent {index}")
    try:
        static = static_of(graph)
    except TypeError as e:
        raise results.damaged(Path(run_dir) / "config.json", f"with a broken graph ({e})") from None
    return config, static


def load_policy(run_dir: str | Path, index: int) -> Policy:
    """The greedy policy of agent ``index`` of a finished sweep in ``run_dir``."""
    config, static = saved_agent(run_dir, index)
    discovered = bool(results.read_npz(Path(run_dir) / "curves.npz")["goal_discovered"][index])
    return Policy(config, static, results.load_params(Path(run_dir), index), discovered,
                  run_fingerprint(run_dir), index)


def run_fingerprint(run_dir: str | Path) -> int:
    """The run's fingerprint on the wire (``sles_jax.robot.wire.run_id``)."""
    return wire.run_id(results.read_config(Path(run_dir)))
