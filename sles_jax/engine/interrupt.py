"""Ctrl-C and SIGTERM during a sweep: finish the chunk in flight, checkpoint, stop with exit status 130.

The first SIGINT or SIGTERM raises a flag that the training loop reads after
every chunk: it lets the chunk in flight finish, writes a checkpoint and
raises ``Interrupted``, which the CLI prints as "interrupted at chunk K/N;
continue with: python -m sles_jax.sweep --resume RUN_DIR".  A second SIGINT
ends the process at once, as a kill would: the newest complete checkpoint
stays intact, since Orbax renames a checkpoint into place only when written.

The signals are noticed at once even while the main thread waits inside XLA
(a compilation, a long chunk), where Python's own handlers cannot run: the
interpreter's C-level handler writes each signal's number to a wake-up pipe
(``signal.set_wakeup_fd``) that a watcher thread reads.
"""
from __future__ import annotations

import os
import signal
import sys
import threading

from tqdm import tqdm

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A sweep stopped by a signal after saving its work; ``chunk`` of ``total`` chunks are kept."""

    def __init__(self, chunk: int, total: int, run_dir=None):
        super().__init__(chunk, total)
        self.chunk, self.total, self.run_dir = chunk, total, run_dir

    def __str__(self) -> str:
        return (f"interrupted at chunk {self.chunk}/{self.total}; continue with: "
                f"python -m sles_jax.sweep --resume {self.run_dir}")


class Interrupts:
    """While entered (in the main thread), SIGINT/SIGTERM set ``requested`` instead of raising."""

    def __init__(self):
        self.requested: str | None = None  # the name of the first signal received
        self._restore = None

    def __enter__(self) -> "Interrupts":
        if threading.current_thread() is not threading.main_thread():
            return self  # signals reach the main thread only: the caller handles them there
        read, write = os.pipe()
        os.set_blocking(write, False)
        handlers = {s: signal.signal(s, lambda *_: None) for s in SIGNALS}
        wakeup = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        threading.Thread(target=self._watch, args=(read,), daemon=True, name="sles-signals").start()

        def restore():
            signal.set_wakeup_fd(wakeup)
            for s, h in handlers.items():
                signal.signal(s, h)
            os.close(write)  # the watcher reads end-of-file and closes its end

        self._restore = restore
        return self

    def __exit__(self, *exc) -> None:
        if self._restore:
            self._restore()
            self._restore = None

    def _watch(self, fd: int) -> None:
        with os.fdopen(fd, "rb", buffering=0) as pipe:
            while data := pipe.read(16):
                for signum in data:
                    self._received(signum)

    def _received(self, signum: int) -> None:
        name = signal.Signals(signum).name
        if self.requested is None:
            self.requested = name
            tqdm.write(f"{name}: finishing the chunk in flight, then saving a checkpoint "
                       "(Ctrl-C again stops at once, losing the chunks since the last checkpoint)", file=sys.stderr)
        elif signum == signal.SIGINT:
            tqdm.write("second SIGINT: stopping at once; the newest complete checkpoint is kept", file=sys.stderr)
            sys.stderr.flush()
            os._exit(130)
