"""The robot side: ``python -m sles_jax.robot.robot_sim RUN_DIR --agent I [--port 5005] [--episodes 1]``.

Runs the agent's environment (pendulum, bit-flip, ...) on the CPU as the robot
would, and asks a policy server (``sles_jax.serve``) for every action over UDP:
the sensed state goes out as a state datagram with a fresh sequence number,
and the reply with that number is the action.  A reply that does not come
within ``--timeout`` seconds is asked for again (up to ``--retries`` times);
late replies to earlier requests are recognised by their number and ignored.
So a lost datagram costs a retry, never a hang (the thesis's blocking
interface, 4.1, waited forever).  Requests name the policy the robot expects
(run, agent, observation size); a server serving another one answers with an
error, printed as one line (exit 2).  The robot computes its reward itself
with the run's reward function (thesis 3.1) and reports, per episode, steps,
return, retries and datagrams lost.  ``--loss P`` drops each datagram in
either direction with probability P, to see this work.
"""
from __future__ import annotations

import socket
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import envs_mjx

from sles_jax.declare import env_hook, env_step, own_reward
from sles_jax.engine import cli
from sles_jax.engine.config import ConfigError, hparams
from sles_jax.robot import wire
from sles_jax.robot.policy import run_fingerprint, saved_agent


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


class Unanswered(ConfigError):
    pass


class Refused(ConfigError):
    pass


class RemotePolicy:
    """Greedy actions from a policy server, with timeout and retransmission.

    Requests carry the fingerprint (``run``, ``agent``) of the policy the robot expects; a server
    serving another one answers with an error, raised here as ``Refused``.
    """

    def __init__(self, address, timeout: float = 0.05, retries: int = 50, loss: float = 0.0, seed: int = 0,
                 run: int = 0, agent: int = 0):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(timeout)
        self.channel = LossyChannel(sock, loss, seed)
        self.address, self.timeout, self.retries = address, timeout, retries
        self.run, self.agent = run, agent
        self.sequence = 0
        self.retransmissions = 0

    def __call__(self, obs) -> np.ndarray:
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF
        request = wire.encode(wire.STATE, self.sequence, obs, self.run, self.agent)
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
                if message is None or message.sequence != self.sequence:
                    continue
                if message.kind == wire.ACTION:
                    return message.values
                if message.kind == wire.ERROR:
                    raise Refused(f"the server at {self.address[0]}:{self.address[1]} refused request "
                                  f"{self.sequence}: {message.text}")
        raise Unanswered(f"no reply to request {self.sequence} from {self.address[0]}:{self.address[1]} after "
                         f"{self.retries + 1} tries (is the server running there?)")


def run_episode(run_dir, index: int, act, seed: int = 0) -> tuple[float, int, list]:
    """One episode of agent ``index``'s environment driven by ``act(obs) -> action`` (in env units)."""
    config, static = saved_agent(run_dir, index)
    env = envs_mjx.get(static.env)
    hp = jax.tree.map(jnp.asarray, hparams(config))
    params = env.params_from(static, hp)
    reward_fn = list(env.REWARDS.values())[int(hp.reward)]
    step = jax.jit(env.step)
    state, obs = env.reset(params, jax.random.PRNGKey(seed))
    total, actions = 0.0, []
    for t in range(static.steps_per_episode):
        action = np.asarray(act(np.asarray(obs)))
        env_action = jnp.asarray(action, jnp.float32) if env.ACTION == "continuous" else jnp.int32(round(action[0]))
        goal = env_hook(env, "goal")(params, state)
        out = env_step(step(params, state, env_action, jax.random.PRNGKey(t)))
        total += float(out.reward if reward_fn is own_reward else reward_fn(params, obs, env_action, out.obs, goal))
        actions.append(action)
        state, obs = out.state, out.obs
        done = out.terminated if out.truncated is None else out.terminated | out.truncated
        if bool(done):
            break
    return total, t + 1, actions


def main(argv=None) -> int:
    return cli.run(lambda: _main(argv))


def _main(argv) -> int:
    p = cli.Parser(prog="python -m sles_jax.robot.robot_sim", description=__doc__.split("\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--agent", type=cli.AGENT, required=True)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=cli.PORT, default=5005)
    p.add_argument("--episodes", type=cli.checked(int, lambda v: v >= 1, "an integer >= 1"), default=1)
    p.add_argument("--timeout", type=cli.checked(float, lambda v: v > 0, "a number of seconds > 0"), default=0.05,
                   help="seconds to wait for a reply before asking again")
    p.add_argument("--retries", type=cli.checked(int, lambda v: v >= 0, "an integer >= 0"), default=50)
    p.add_argument("--loss", type=cli.checked(float, lambda v: 0 <= v < 1, "a probability in [0, 1)"), default=0.0,
                   help="drop each datagram with this probability (testing)")
    args = p.parse_args(argv)
    saved_agent(args.run_dir, args.agent)  # a bad run directory or agent fails here, before any datagram
    remote = RemotePolicy((args.host, args.port), args.timeout, args.retries, args.loss,
                          run=run_fingerprint(args.run_dir), agent=args.agent)
    totals = np.zeros(3, np.int64)  # steps, retries, datagrams lost
    for episode in range(args.episodes):
        remote.retransmissions = remote.channel.lost = 0  # counts per episode
        try:
            total, steps, _ = run_episode(args.run_dir, args.agent, remote, seed=episode)
        except OSError as e:
            raise ConfigError(f"cannot reach {args.host}:{args.port}: {e.strerror or e}") from None
        totals += (steps, remote.retransmissions, remote.channel.lost)
        print(f"episode {episode}: {steps} steps, return {total:.3f}, retries {remote.retransmissions}, "
              f"datagrams lost {remote.channel.lost}")
    if args.episodes > 1:
        print(f"total: {args.episodes} episodes, {totals[0]} steps, retries {totals[1]}, datagrams lost {totals[2]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
