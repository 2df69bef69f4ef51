"""Policy server: ``python -m sles_jax.serve RUN_DIR --agent I [--host 127.0.0.1] [--port 5005]``.

Answers every state datagram (``sles_jax.robot.wire``) with the greedy action of
agent ``I`` of a finished sweep, echoing the request's sequence number, so a
robot can match replies to requests and retransmit after a loss.  The
policy is compiled before the socket opens, so the first request is answered
as fast as the rest.  A state for another policy (run, agent or observation
size differ from this one's fingerprint) and a datagram that is malformed,
truncated, oversized or of another wire version are answered with an error
datagram saying what is wrong, and counted by reason; replies (actions,
errors) are never answered, so two servers cannot talk each other into a
loop, and nothing a client sends can stop the server.  Statistics are printed
when it stops (Ctrl-C, or ``--max-requests`` answered).
"""
from __future__ import annotations

import socket
import sys
import threading
from collections import Counter

import numpy as np

from sles_jax.engine import cli
from sles_jax.engine.config import ConfigError
from sles_jax.robot import wire
from sles_jax.robot.policy import Policy, load_policy


class PolicyServer:
    """A UDP server for one policy; ``serve_forever`` until ``stop()`` (or ``max_requests`` answered)."""

    def __init__(self, policy: Policy, host: str = "127.0.0.1", port: int = 0):
        self.policy = policy
        policy(np.zeros(policy.obs_size, np.float32))  # compile now, not on the first request
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError:
            self.sock.close()
            raise
        self.sock.settimeout(0.2)
        self.address = self.sock.getsockname()
        self.answered = 0
        self.dropped: Counter = Counter()
        self._stop = threading.Event()

    def describe(self) -> str:
        p = self.policy
        return f"agent {p.index} of run {p.run:08x} ({p.obs_size} observations)"

    def handle(self, data: bytes) -> bytes | None:
        """The reply to one datagram: an action, an error (its reason counted), or None for a reply datagram."""
        message, reason = wire.decode(data)
        p = self.policy
        if message is not None and message.kind != wire.STATE:
            self.dropped["not a state"] += 1
            return None
        if message is None:
            text = (f"wire version {data[4]} is not spoken here: this server speaks version {wire.VERSION}; "
                    "update the robot side (sles_jax.robot)" if reason == "wrong version"
                    else f"malformed datagram ({reason}, {len(data)} bytes)")
            return self._refuse(wire.peek_sequence(data), "wrong version" if reason == "wrong version"
                                else "malformed", reason, text)
        asked = f"agent {message.agent} of run {message.run:08x} ({len(message.values)} observations)"
        for bad, wrong in (("wrong run", message.run != p.run), ("wrong agent", message.agent != p.index),
                           ("wrong observation size", len(message.values) != p.obs_size)):
            if wrong:
                return self._refuse(message.sequence, bad, bad,
                                    f"{bad}: this server serves {self.describe()}, the request is for {asked}")
        try:
            action = np.atleast_1d(p(message.values.astype(np.float32)))
        except Exception as e:  # noqa: BLE001 -- a request must never stop the server
            return self._refuse(message.sequence, "policy failed", "policy failed", f"the policy failed: {e}")
        self.answered += 1
        return wire.encode(wire.ACTION, message.sequence, action, p.run, p.index)

    def _refuse(self, sequence: int, code: str, counted: str, text: str) -> bytes:
        self.dropped[counted] += 1
        return wire.encode_error(sequence, code, text, self.policy.run, self.policy.index)

    def serve_forever(self, max_requests: int | None = None) -> None:
        while not self._stop.is_set() and (max_requests is None or self.answered < max_requests):
            try:
                data, client = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                break
            reply = self.handle(data)
            if reply is not None:
                try:
                    self.sock.sendto(reply, client)
                except OSError:
                    self.dropped["reply not sent"] += 1

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.stop()
        self.sock.close()

    def stats(self) -> str:
        drops = ", ".join(f"{k}: {v}" for k, v in sorted(self.dropped.items())) or "none"
        return f"answered {self.answered}; refused or dropped {sum(self.dropped.values())} ({drops})"


def main(argv=None) -> int:
    return cli.run(lambda: _main(argv))


def _main(argv) -> int:
    p = cli.Parser(prog="python -m sles_jax.serve", description=__doc__.split("\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--agent", type=cli.AGENT, required=True)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default: loopback only)")
    p.add_argument("--port", type=cli.PORT, default=5005)
    p.add_argument("--max-requests", type=cli.checked(int, lambda v: v >= 1, "an integer >= 1"), default=None)
    args = p.parse_args(argv)
    policy = load_policy(args.run_dir, args.agent)
    try:
        server = PolicyServer(policy, args.host, args.port)
    except (OSError, OverflowError) as e:
        raise ConfigError(f"cannot listen on {args.host}:{args.port}: {getattr(e, 'strerror', None) or e}") from None
    print(f"serving {server.describe()} of {args.run_dir} on {server.address[0]}:{server.address[1]}",
          file=sys.stderr)
    try:
        server.serve_forever(args.max_requests)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        print(server.stats(), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
