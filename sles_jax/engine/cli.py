"""What every command line of the project shares: bad input is one line ``error: ...`` and exit status 2.

``Parser`` turns argparse's own complaints (unknown flag, missing argument)
into a ``ConfigError``; ``checked`` is an argparse ``type`` that refuses a
value outside what the program can use, naming what is allowed; ``run``
calls a command's body and prints a ``ConfigError`` as that one line.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Callable

from sles_jax.engine.config import ConfigError


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        raise ConfigError(message)


def checked(kind: type, ok: Callable, allowed: str) -> Callable[[str], object]:
    """An argparse ``type``: ``kind(text)``, finite, with ``ok(value)`` true; else 'must be <allowed>'."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or (isinstance(value, float) and not math.isfinite(value)) or not ok(value):
            raise argparse.ArgumentTypeError(f"invalid value {text!r}: must be {allowed}")
        return value

    return parse


PORT = checked(int, lambda v: 0 <= v <= 65535, "an integer in 0..65535")
AGENT = checked(int, lambda v: v >= 0, "an agent index >= 0")


def out_dir(text: str) -> str:
    """An argparse ``type`` for an output directory: any non-empty path."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"invalid value {text!r}: must be a directory path")
    return text


def add_device_choices(p: argparse.ArgumentParser) -> None:
    """The flags of how a command line meets the device (``engine/codegen.py``), the same in each."""
    p.add_argument("--fast-nondeterministic", action="store_true",
                   help="on a GPU, let XLA use its faster nondeterministic scatters and reductions (the same "
                        "command may then give other results; config.json records the mode)")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="compile afresh: no persistent compilation cache (default: $SLES_COMPILE_CACHE, else "
                        "~/.cache/sles-jax/xla; SLES_COMPILE_CACHE=off turns it off too)")


def run(body: Callable[[], int]) -> int:
    """``body()``, with a ``ConfigError`` printed as ``error: ...`` on one line and exit status 2."""
    try:
        return body()
    except ConfigError as e:
        one_line = str(e).replace("\r", "\\r").replace("\n", "\\n")  # a value may hold a newline
        print(f"error: {one_line}", file=sys.stderr)
        return 2
