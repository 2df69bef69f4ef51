"""Several processes, one sweep (issue 28): ``--distributed`` and where its settings come from.

JAX's multi-controller model: every process runs the same command, sees its
own devices, and ``jax.devices()`` spans all of them once
``jax.distributed.initialize`` has connected the processes to process 0's
coordinator.  The engine's placement (``engine/placement.py``) shards the
agent axis over that global mesh, so nothing else changes; process 0 writes
the results.

Settings, first found wins: the command line (``--coordinator HOST:PORT
--num-processes N --process-id I``), then ``JAX_COORDINATOR_ADDRESS``,
``JAX_NUM_PROCESSES``, ``JAX_PROCESS_ID`` (``jax.distributed.initialize``
reads only the first of those itself), and with none of them JAX's own
cluster detection (SLURM, Open MPI, Kubernetes-style environments).  On CPUs
the processes exchange arrays through gloo collectives.

With explicit settings the processes first meet on the coordinator's port
(:func:`rendezvous`): JAX's own client ends a process with a fatal C++ log
when a partner never registers, so the engine finds that out itself and says
it in one line.  They then keep a watch connection each to process 0 for the
whole run (:class:`Watch`): a process that dies *during* it (killed, crashed)
closes its end, and process 0 says so in one line and exits 2 at once, rather
than hanging in a collective until JAX's heartbeat aborts it minutes later
with a C++ log; process 0, which hosts JAX's coordination service, leaves
last (after the others close their ends, at most ``SETTLE_S``), so that none
of them is aborted by JAX's client with a C++ log when the service vanishes.
After its line a stopping process says nothing more (the failing collectives'
tracebacks go to /dev/null).  A process that ends normally says goodbye first.  If process
0 itself dies, the others see its connection close as well, but JAX's client
there loses the coordination service (which lives in process 0) in the same
moment and often aborts with its own C++ log before the watch's line is out:
they stop at once either way, with our line or JAX's.  (A host that vanishes
without closing its sockets is still left to JAX's heartbeat, after
``SLES_DISTRIBUTED_TIMEOUT`` seconds; so is JAX's cluster detection, which has
no rendezvous.)
"""
from __future__ import annotations

import atexit
import contextlib
import os
import re
import select
import socket
import sys
import threading
import time

import jax
import numpy as np

from sles_jax.engine.config import ConfigError

ENV = {"coordinator": "JAX_COORDINATOR_ADDRESS", "num_processes": "JAX_NUM_PROCESSES", "process_id": "JAX_PROCESS_ID"}
TIMEOUT_S = 120  # how long a process waits for the others to join, and a lost one's heartbeat
# (SLES_DISTRIBUTED_TIMEOUT=SECONDS overrides)
WATCH = None  # this process's Watch once it has joined others by a rendezvous
SETTLE_S = 2.0  # how long a failed collective waits for the watch to name a process it saw die


def add_arguments(p) -> None:
    """``--distributed`` and its three settings on a command line's parser (the sweep's and the search's)."""
    p.add_argument("--distributed", action="store_true",
                   help="several processes, one run: the same command in every process (each host); settings "
                        "from the three flags below, else JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, "
                        "JAX_PROCESS_ID, else JAX's cluster detection (SLURM, Open MPI)")
    p.add_argument("--coordinator", metavar="HOST:PORT", help="with --distributed: process 0's address")
    p.add_argument("--num-processes", metavar="N", help="with --distributed: how many processes")
    p.add_argument("--process-id", metavar="I", help="with --distributed: this process's index (0 writes)")


def from_arguments(args) -> None:
    """Join the other processes where ``args`` (of :func:`add_arguments`) say ``--distributed``."""
    if args.distributed:
        initialize(args.coordinator, args.num_processes, args.process_id)
    elif args.coordinator or args.num_processes or args.process_id:
        raise ConfigError("--coordinator, --num-processes and --process-id need --distributed")


def settings(coordinator=None, num_processes=None, process_id=None) -> dict:
    """The coordinator address, process count and id from the arguments or :data:`ENV`; an empty dict where
    none is given (JAX's cluster detection decides).  A partial or malformed set is a ``ConfigError``."""
    given = {"coordinator": coordinator, "num_processes": num_processes, "process_id": process_id}
    for key, var in ENV.items():
        if given[key] is None and os.environ.get(var, "") != "":
            given[key] = os.environ[var]
    if all(v is None for v in given.values()):
        return {}
    missing = [f"--{k.replace('_', '-')} ({ENV[k]})" for k, v in given.items() if v is None]
    if missing:
        raise ConfigError(f"--distributed needs a coordinator, a process count and a process id together; "
                          f"missing: {', '.join(missing)}")
    address = str(given["coordinator"])
    if not re.fullmatch(r"[^\s:]+:\d{1,5}", address):
        raise ConfigError(f"invalid coordinator {address!r}: must be HOST:PORT")
    count, index = _whole(given["num_processes"], "process count"), _whole(given["process_id"], "process id")
    if count < 1 or not 0 <= index < count:
        raise ConfigError(f"invalid process id {index} of {count} processes: must be in [0, {count - 1}]")
    return {"coordinator_address": address, "num_processes": count, "process_id": index}


def _whole(value, what: str) -> int:
    text = str(value).strip()
    if not text.isdigit():
        raise ConfigError(f"invalid {what} {value!r}: must be a whole number")
    return int(text)


def initialize(coordinator=None, num_processes=None, process_id=None, timeout_s: int | None = None) -> None:
    """Join the other processes (see the module docstring); a process that cannot is a one-line
    ``ConfigError`` after at most ``timeout_s`` seconds, not a hang."""
    kwargs = settings(coordinator, num_processes, process_id)
    if timeout_s is None:
        timeout_s = _whole(os.environ.get("SLES_DISTRIBUTED_TIMEOUT", TIMEOUT_S), "SLES_DISTRIBUTED_TIMEOUT")
    if jax.distributed.is_initialized():
        return
    global WATCH
    if kwargs:
        WATCH = rendezvous(kwargs["coordinator_address"], kwargs["num_processes"], kwargs["process_id"], timeout_s)
        WATCH.start()
        atexit.register(WATCH.goodbye)
    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.config.update("jax_enable_preemption_service", False)  # our own stop agreement (agree) instead
        jax.distributed.initialize(**kwargs, initialization_timeout=timeout_s, heartbeat_timeout_seconds=timeout_s)
    except (RuntimeError, ValueError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        where = f" (process {kwargs['process_id']} of {kwargs['num_processes']} at {kwargs['coordinator_address']})" \
            if kwargs else ""
        raise ConfigError(f"could not join the other processes{where}: {first[:200]}") from None


def rendezvous(address: str, count: int, index: int, timeout_s: float) -> "Watch":
    """Every process reaches process 0 at ``address`` within ``timeout_s`` seconds, or a ``ConfigError`` names
    who is missing.  Process 0 listens there until the others have said their ids, hands them the port of its
    watch server and closes before JAX's coordinator takes the port; the others retry until it answers, then
    connect to the watch server.  Returns this process's :class:`Watch` (not started)."""
    host, port = address.rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    if index == 0:
        return _gather(socket.create_server((host, int(port))), host, count, deadline, address, timeout_s)
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=max(deadline - time.monotonic(), 0.1)) as c:
                c.sendall(f"{index}\n".encode())
                answer = c.recv(16).decode(errors="replace").split()
            if answer[:1] == ["go"]:
                watch = socket.create_connection((host, int(answer[1])), timeout=timeout_s)
                watch.sendall(f"{index}\n".encode())
                return Watch(index, count, {0: watch})
        except (OSError, IndexError, ValueError):
            pass
        if time.monotonic() > deadline:
            raise ConfigError(f"could not join the other processes (process {index} of {count} at {address}): "
                              f"process 0 did not answer within {timeout_s:g} s")
        time.sleep(0.2)


def _gather(server, host: str, count: int, deadline: float, address: str, timeout_s: float) -> "Watch":
    peers: dict = {}
    with server:
        while len(peers) < count - 1:
            server.settimeout(max(deadline - time.monotonic(), 0.01))
            try:
                conn, _ = server.accept()
                conn.settimeout(5)
                text = conn.recv(16).decode().strip()
            except (socket.timeout, OSError, UnicodeDecodeError):
                if time.monotonic() < deadline:
                    continue
                missing = sorted(set(range(1, count)) - set(peers))
                for c in peers.values():
                    c.close()
                raise ConfigError(f"could not join the other processes (process 0 of {count} at {address}): "
                                  f"process(es) {', '.join(map(str, missing))} did not come within {timeout_s:g} s"
                                  ) from None
            if not text.isdigit() or not 0 < int(text) < count or int(text) in peers:
                conn.close()
                for c in peers.values():
                    c.close()
                raise ConfigError(f"could not join the other processes (process 0 of {count} at {address}): "
                                  f"a process said it is {text!r} (ids must be 1..{count - 1}, each once)")
            peers[int(text)] = conn
        watch_server = socket.create_server((host, 0))
        for conn in peers.values():  # each partner closes first, so the port is free for JAX's coordinator
            conn.sendall(f"go {watch_server.getsockname()[1]}".encode())
            conn.recv(16)
            conn.close()
    watched = {}
    with watch_server:
        watch_server.settimeout(max(deadline - time.monotonic(), 5.0))
        for _ in range(count - 1):
            try:
                conn, _ = watch_server.accept()
                conn.settimeout(5)
                watched[int(conn.recv(16).decode().strip())] = conn
            except (OSError, ValueError, UnicodeDecodeError):
                missing = sorted(set(range(1, count)) - set(watched))
                raise ConfigError(f"could not join the other processes (process 0 of {count} at {address}): "
                                  f"process(es) {', '.join(map(str, missing))} left before the run began") from None
    return Watch(0, count, watched)


class Watch:
    """This process's watch connections (process 0: one to each other process; the others: one to process 0).
    A connection that closes without a goodbye means that process died: a one-line error, exit 2, at once."""

    GOODBYE, LOST = b"bye", b"lost "

    def __init__(self, index: int, count: int, peers: dict):
        self.index, self.count, self.peers = index, count, dict(peers)
        self.leaving = False

    def start(self) -> None:
        threading.Thread(target=self._watch, name="sles-partner-watch", daemon=True).start()

    def _watch(self) -> None:
        live = dict(self.peers)
        while live and not self.leaving:
            try:
                ready, _, _ = select.select(list(live.values()), [], [])
            except (OSError, ValueError):  # goodbye closed them: this process is ending
                return
            for who in [i for i, c in live.items() if c in ready]:
                try:
                    data = live[who].recv(64)
                except OSError:
                    data = b""
                if self.GOODBYE in data:  # that process ended normally
                    del live[who]
                elif data.startswith(self.LOST):  # process 0 saw another one go
                    self.lost(int(data[len(self.LOST):].split()[0]))
                elif not data and not self.leaving:
                    self.lost(who)

    def lost(self, who: int) -> None:
        """One line naming the lost process, exit 2."""
        what = (f"process {who} of {self.count} stopped mid-run (its connection to process "
                f"{self.index if who in self.peers else 0} closed without a goodbye: killed or crashed)")
        sys.stderr.write(f"error: {what}; process {self.index} stops too: start them all again (a sweep resumes "
                         "its last checkpoint with --resume RUN_DIR)\n")
        sys.stderr.flush()
        quiet = os.open(os.devnull, os.O_WRONLY)  # the line is said: the collectives failing now say nothing more
        os.dup2(quiet, 2)
        for conn in self.peers.values():  # the others learn who it was (not just that this one went)
            with contextlib.suppress(OSError):
                conn.sendall(self.LOST + f"{who}\n".encode())
        if self.index == 0:  # JAX's coordination service lives here: the others go first, each with this line,
            self._others_gone(time.monotonic() + SETTLE_S)  # not JAX's abort when the service vanishes under it
        os._exit(2)

    def _others_gone(self, deadline: float) -> None:
        """Wait until every other process has closed its watch connection, or ``deadline``."""
        open_ = list(self.peers.values())
        while open_ and time.monotonic() < deadline:
            try:
                ready, _, _ = select.select(open_, [], [], max(0.0, deadline - time.monotonic()))
            except (OSError, ValueError):
                return
            for conn in ready:
                try:
                    gone = not conn.recv(64)
                except OSError:
                    gone = True
                if gone:
                    open_.remove(conn)

    def goodbye(self) -> None:
        """This process ends normally: the others stop watching it."""
        self.leaving = True
        for conn in self.peers.values():
            with contextlib.suppress(OSError):
                conn.sendall(self.GOODBYE)
                conn.close()


@contextlib.contextmanager
def partners_lost():
    """With several processes, a collective that fails because another process stopped or never came (gloo's
    or the coordinator's timeout) is a one-line ``ConfigError`` instead of XLA's traceback."""
    try:
        yield
    except (jax.errors.JaxRuntimeError, ValueError) as e:  # gloo's failures reach Python as ValueError
        if jax.process_count() == 1 or (not isinstance(e, jax.errors.JaxRuntimeError) and "Gloo" not in str(e)):
            raise
        if WATCH is not None:  # a partner's death breaks the collective and closes its watch at once: let the
            time.sleep(SETTLE_S)  # watch name it (it exits the process) rather than say "lost the others"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"process {jax.process_index()} of {jax.process_count()} lost the others (one stopped, "
                          f"or they run different commands): {first[:200]}") from None


def agree(*flags: bool) -> tuple[bool, ...]:
    """Each flag true on every process where it is true on any: a stop (a signal reached one process) or a
    checkpoint that is due (each process has its own clock) happens on all of them at the same chunk, as the
    collectives inside need.  One process: the flags as they are."""
    if jax.process_count() == 1:
        return tuple(bool(f) for f in flags)
    from jax.experimental import multihost_utils

    gathered = np.asarray(multihost_utils.process_allgather(np.asarray(flags, np.int32)))
    return tuple(bool(x) for x in gathered.reshape(-1, len(flags)).any(axis=0))
