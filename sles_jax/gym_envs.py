"""The thesis's tasks as Gymnasium environments (issue 46), so Gymnasium's tools (its env checker, wrappers,
video recorder) and other libraries can use them:

    import gymnasium, sles_jax.gym_envs
    env = gymnasium.make("sles_jax/BitFlip-v0", n=12, reward="nonshaped", render_mode="rgb_array")
    env = gymnasium.make("sles_jax/Pendulum-v0", max_torque=1.0)
    env = gymnasium.make("sles_jax/Rover-v0", agent="real", backend="mjx")

Each is the same pure step function the training graph runs (``envs_mjx/bitflip.py``, ``envs_mjx/pendulum.py``),
jitted for one environment, with the reward function (RF) the agent applies to what it senses and the
thesis's episode length as Gymnasium's truncation: bit-flip 200 flips (thesis 3.4.2), the pendulum 300 steps
(thesis 3.4.3), the rover 500 control steps of 0.1 s (thesis 4.4).  ``info["is_success"]`` is the task's own
success test (the target vector; within 1 degree of upright; charging).  Reset keys come from ``reset(seed=...)`` through Gymnasium's ``np_random``.  ``render_mode
"rgb_array"`` draws a frame with NumPy alone (no display): the bits against the target, or the pendulum's rod.
"""
from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

import envs_mjx.rover as rover
from envs_mjx import bitflip, pendulum
from envs_mjx.rover import geometry as geo

FRAME = 128  # rendered frames are FRAME x FRAME pixels (bit-flip: FRAME / 4 high)


class JaxEnv(gymnasium.Env):
    """One environment of an ``envs_mjx`` module as a Gymnasium ``Env``: its params, reward and episode length."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, module, params, reward: str, steps: int, render_mode: str | None = None):
        if reward not in module.REWARDS:
            raise ValueError(f"invalid reward {reward!r}: allowed are {', '.join(module.REWARDS)}")
        if render_mode not in (None, *self.metadata["render_modes"]):  # gymnasium.make wraps "human" itself
            raise ValueError(f"invalid render_mode {render_mode!r}: allowed are None, 'rgb_array'")
        self.module, self.params, self.steps, self.render_mode = module, params, steps, render_mode
        rf = module.REWARDS[reward]

        def step(state, obs, action, key):
            new, next_obs, done = module.step(params, state, action, key)
            goal = module.goal(params, state)
            return new, next_obs, done, rf(params, obs, action, next_obs, goal), module.success(params, next_obs, goal)

        self._reset, self._step = jax.jit(lambda key: module.reset(params, key)), jax.jit(step)
        self._state = self._obs = None
        self._t = 0

    def _observation(self, obs):
        """The module's observation as the observation space holds it (a float32 box; bit-flip: its bits)."""
        return np.asarray(obs, np.float32)

    def _action(self, action):
        """Gymnasium's action as the module's step takes it (a float32 vector; bit-flip: an index)."""
        return jnp.asarray(action, jnp.float32).reshape(self.action_space.shape)

    def _key(self):
        return jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._state, obs = self._reset(self._key())
        self._obs, self._t = obs, 0
        return self._observation(obs), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state, obs, done, reward, success = self._step(self._state, self._obs, self._action(action), self._key())
        self._obs, self._t = obs, self._t + 1
        return (self._observation(obs), float(reward), bool(done), self._t >= self.steps,
                {"is_success": bool(success)})


class BitFlip(JaxEnv):
    """n-bit flipping (thesis 3.4.2): ``Discrete(n)`` flips, a ``MultiBinary(n)`` observation."""

    def __init__(self, n: int = 8, reward: str = "shaped", target_seed: int = 0, random_goal: bool = False,
                 render_mode: str | None = None):
        if n < 1:
            raise ValueError(f"invalid n {n}: must be >= 1")
        super().__init__(bitflip, bitflip.default_params(n, target_seed, n, random_goal), reward, 200, render_mode)
        self.n = n
        self.observation_space = spaces.MultiBinary(n)
        self.action_space = spaces.Discrete(n)

    def _observation(self, obs):
        return np.asarray(obs, np.int8)

    def _action(self, action):
        return jnp.int32(action)

    def render(self):
        """A row of n cells: black a 0, white a 1; red below where the bit differs from the goal."""
        if self.render_mode != "rgb_array":
            return None
        bits, goal = np.asarray(self._state.bits[:self.n]), np.asarray(self._state.goal[:self.n])
        cell = max(1, FRAME // self.n)
        row = np.repeat(np.where(bits[:, None], 255, 0) * np.ones(3, int), cell, axis=0)
        wrong = np.repeat(np.where((bits != goal)[:, None], [220, 30, 30], [30, 160, 30]), cell, axis=0)
        image = np.concatenate([np.repeat(row[None], 3 * cell // 4 or 1, 0), np.repeat(wrong[None], cell // 4 or 1, 0)])
        return image.astype(np.uint8)


class Pendulum(JaxEnv):
    """The swing-up (thesis 3.4.3; Gymnasium's Pendulum-v1 dynamics): a torque in ``[-max_torque, max_torque]``,
    observation ``(cos phi, sin phi, phi_dot)``."""

    def __init__(self, max_torque: float = 1.0, reward: str = "shaped", render_mode: str | None = None):
        if not max_torque > 0:
            raise ValueError(f"invalid max_torque {max_torque}: must be > 0")
        super().__init__(pendulum, pendulum.default_params(max_torque), reward, 300, render_mode)
        high = np.array([1.0, 1.0, pendulum.MAX_SPEED], np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-max_torque, max_torque, (1,), np.float32)

    def render(self):
        """The rod from the pivot (centre) towards phi (0 up), on white."""
        if self.render_mode != "rgb_array":
            return None
        image = np.full((FRAME, FRAME, 3), 255, np.uint8)
        theta = float(self._state.theta)
        along = np.linspace(0.0, 0.4 * FRAME, 4 * FRAME)
        x = (FRAME / 2 + along * np.sin(theta)).astype(int)
        y = (FRAME / 2 - along * np.cos(theta)).astype(int)
        for dx in (-2, -1, 0, 1, 2):
            for dy in (-2, -1, 0, 1, 2):
                image[np.clip(y + dy, 0, FRAME - 1), np.clip(x + dx, 0, FRAME - 1)] = (200, 60, 40)
        return image


class Rover(JaxEnv):
    """The charging-station task (thesis 4.4): two wheel commands in ``[-1, 1]``, the agent's sensors as the
    observation; ``agent`` "simple" (round, 4 range finders) or "real" (two offset wheels), ``backend``
    "kinematic" or "mjx" (MuJoCo MJX)."""

    def __init__(self, agent: str = "simple", backend: str = "kinematic", reward: str = "hybrid",
                 render_mode: str | None = None):
        if agent not in geo.BODIES:
            raise ValueError(f"invalid agent {agent!r}: allowed are {', '.join(geo.BODIES)}")
        if backend not in ("kinematic", "mjx"):
            raise ValueError(f"invalid backend {backend!r}: allowed are kinematic, mjx")
        super().__init__(rover, rover.default_params(agent, backend), reward, 500, render_mode)
        self.observation_space = spaces.Box(-np.inf, np.inf, (geo.BODIES[agent].obs_size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def render(self):
        """The arena (walls, pads, the LED's beam) and the rover's position and heading, from above."""
        if self.render_mode != "rgb_array":
            return None
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from sles_jax.thesis.rover_figures import draw_arena

        figure = Figure(figsize=(FRAME / 32, FRAME / 32), dpi=32)
        canvas, ax = FigureCanvasAgg(figure), figure.add_axes((0, 0, 1, 1))
        draw_arena(ax)
        ax.set_axis_off()
        x, y, yaw = np.asarray(self._state.pose, float)
        ax.plot([x], [y], "ko", ms=4)
        ax.plot([x, x + 0.3 * np.cos(yaw)], [y, y + 0.3 * np.sin(yaw)], "k-", lw=1.5)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()


gymnasium.register("sles_jax/BitFlip-v0", entry_point=BitFlip)
gymnasium.register("sles_jax/Pendulum-v0", entry_point=Pendulum)
gymnasium.register("sles_jax/Rover-v0", entry_point=Rover)
