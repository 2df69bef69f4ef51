"""The robot side: ``python -m sles_jax.robot.robot_sim RUN_DIR --agent I [--port 5005] [--episodes 1]``.

Runs the agent's environment (pendulum, bit-flip, ...) on the CPU as the robot
would, and asks a policy server (``sles_jax.serve``) for every action over UDP:
the sensed state goes out as a state datagram with a fresh sequence number,
and the reply with that number is the action.  A reply that does not come
within ``--timeout`` seconds is asked for again (up to ``--retries`` times);
late replies to earlier requests are recognised by their number and ignored.
So a lost datagram costs a retry, never a hang (the thesis's blocking
interface, 4.1, waited forever).  The robot computes its reward itself with
the run's reward function (thesis 3.1) and reports steps, retries and the
episode return.  ``--loss P`` drops each datagram in either direction with
probability P, to see this work.
"""
from __future__ import annotations

import argparse
import socket
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from sles_jax.robot import wire
from sles_jax.engine.config import ConfigError, hparams
from sles_jax.robot.policy import saved_agent
from sles_jax.engine.train import components


class LossyChannel:
    """A UDP socket that drops each datagram sent or received with probability ``loss`` (seeded)."""

    def __init__(self, sock: socket.socket, loss: float = 0.0, seed: int = 0):
        self.sock, self.loss, self.rng = sock, loss, np.random.default_rng(seed)
        self.lost = 0

    def _drop(self) -> bool:
        if self.loss and self.rng.random() < self.loss:
            self.lost += 1
            return True
        return False

    def sendto(self, data: bytes, address) -> None:
        if not self._drop():
            self.sock.sendto(data, address)

    def recv(self) -> bytes:
        while True:
            data = self.sock.recv(65535)  # socket.timeout propagates
            if not self._drop():
                return data


class Unanswered(RuntimeError):
    pass


class RemotePolicy:
    """Greedy actions from a policy server, with timeout and retransmission."""

    def __init__(self, address, timeout: float = 0.05, retries: int = 50, loss: float = 0.0, seed: int = 0):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(timeout)
        self.channel = LossyChannel(sock, loss, seed)
        self.address, self.timeout, self.retries = address, timeout, retries
        self.sequence = 0
        self.retransmissions = 0

    def __call__(self, obs) -> np.ndarray:
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF
        request = wire.encode(wire.STATE, self.sequence, obs)
        for attempt in range(self.retries + 1):
            if attempt:
                self.retransmissions += 1
            self.channel.sendto(request, self.address)
            deadline = time.monotonic() + self.timeout
            while time.monotonic() < deadline:
                try:
                    message, _ = wire.decode(self.channel.recv())
                except socket.timeout:
                    break
                if message is not None and message.kind == wire.ACTION and message.sequence == self.sequence:
                    return message.values
        raise Unanswered(f"no reply to request {self.sequence} after {self.retries + 1} tries")


def run_episode(run_dir, index: int, act, seed: int = 0) -> tuple[float, int, list]:
    """One episode of agent ``index``'s environment driven by ``act(obs) -> action`` (in env units)."""
    config, static = saved_agent(run_dir, index)
    env = components(static).env
    hp = jax.tree.map(jnp.asarray, hparams(config))
    params = env.params_from(static, hp)
    reward_fn = list(env.REWARDS.values())[int(hp.reward)]
    step = jax.jit(env.step)
    state, obs = env.reset(params, jax.random.PRNGKey(seed))
    total, actions = 0.0, []
    for t in range(static.steps_per_episode):
        action = np.asarray(act(np.asarray(obs)))
        env_action = jnp.asarray(action, jnp.float32) if env.ACTION == "continuous" else jnp.int32(round(action[0]))
        goal = env.goal(params, state)
        new_state, next_obs, done = step(params, state, env_action, jax.random.PRNGKey(t))
        total += float(reward_fn(params, obs, env_action, next_obs, goal))
        actions.append(action)
        state, obs = new_state, next_obs
        if bool(done):
            break
    return total, t + 1, actions


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sles_jax.robot.robot_sim", description=__doc__.split("\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--agent", type=int, required=True)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=5005)
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--timeout", type=float, default=0.05, help="seconds to wait for a reply before asking again")
    p.add_argument("--retries", type=int, default=50)
    p.add_argument("--loss", type=float, default=0.0, help="drop each datagram with this probability (testing)")
    args = p.parse_args(argv)
    remote = RemotePolicy((args.host, args.port), args.timeout, args.retries, args.loss)
    try:
        for episode in range(args.episodes):
            total, steps, _ = run_episode(args.run_dir, args.agent, remote, seed=episode)
            print(f"episode {episode}: {steps} steps, return {total:.3f}, retries {remote.retransmissions}, "
                  f"datagrams lost {remote.channel.lost}")
    except (ConfigError, Unanswered) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
