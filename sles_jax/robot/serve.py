"""Policy server: ``python -m sles_jax.serve RUN_DIR --agent I [--host 127.0.0.1] [--port 5005]``.

Answers every state datagram (``sles_jax.robot.wire``) with the greedy action of
agent ``I`` of a finished sweep, echoing the request's sequence number, so a
robot can match replies to requests and retransmit after a loss.  A malformed,
truncated, oversized, wrong-version or wrong-size datagram is dropped and
counted by reason; nothing a client sends can stop the server.  Statistics are
printed when it stops (Ctrl-C, or ``--max-requests``).
"""
from __future__ import annotations

import argparse
import socket
import sys
import threading
from collections import Counter

import numpy as np

from sles_jax.robot import wire
from sles_jax.engine.config import ConfigError
from sles_jax.robot.policy import Policy, load_policy


class PolicyServer:
    """A UDP server for one policy; ``serve_forever`` until ``stop()`` (or ``max_requests`` answered)."""

    def __init__(self, policy: Policy, host: str = "127.0.0.1", port: int = 0):
        self.policy = policy
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(0.2)
        self.address = self.sock.getsockname()
        self.answered = 0
        self.dropped: Counter = Counter()
        self._stop = threading.Event()

    def handle(self, data: bytes) -> bytes | None:
        """The reply to one datagram, or None (and a counted reason) for a dropped one."""
        message, reason = wire.decode(data)
        if message is None:
            self.dropped[reason] += 1
            return None
        if message.kind != wire.STATE:
            self.dropped["not a state"] += 1
            return None
        if len(message.values) != self.policy.obs_size:
            self.dropped["wrong size"] += 1
            return None
        action = np.atleast_1d(self.policy(message.values.astype(np.float32)))
        self.answered += 1
        return wire.encode(wire.ACTION, message.sequence, action)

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
                self.sock.sendto(reply, client)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.stop()
        self.sock.close()

    def stats(self) -> str:
        drops = ", ".join(f"{k}: {v}" for k, v in sorted(self.dropped.items())) or "none"
        return f"answered {self.answered}; dropped {sum(self.dropped.values())} ({drops})"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sles_jax.serve", description=__doc__.split("\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--agent", type=int, required=True)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default: loopback only)")
    p.add_argument("--port", type=int, default=5005)
    p.add_argument("--max-requests", type=int, default=None)
    args = p.parse_args(argv)
    try:
        server = PolicyServer(load_policy(args.run_dir, args.agent), args.host, args.port)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: cannot listen on {args.host}:{args.port}: {e.strerror}", file=sys.stderr)
        return 2
    print(f"serving agent {args.agent} of {args.run_dir} on {server.address[0]}:{server.address[1]}", file=sys.stderr)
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
