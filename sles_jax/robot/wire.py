"""The host-robot wire format (thesis 4.1, done robustly): one UDP datagram per message.

All fields in network byte order (big-endian)::

    offset  size  field
    0       4     magic     b"SLES"
    4       1     version   2
    5       1     kind      1 = state (robot -> host), 2 = action (host -> robot), 3 = error (host -> robot)
    6       2     flags     0 (reserved); in an error, its code (ERRORS)
    8       4     sequence  uint32, chosen by the robot; a reply carries its request's
    12      4     run       uint32, the policy's run (``run_id``: CRC-32 of its grid, start time and agents)
    16      4     agent     uint32, the policy's agent index in that run
    20      2     count     uint16: a state's or action's entries (<= MAX_ENTRIES), an error's text bytes
    22      4*n   entries   int32 each, fixed point Q16.16: value = entry / 65536
            n     text      (an error instead of entries) UTF-8, one line saying what is wrong

A state's ``run``, ``agent`` and ``count`` (its observation size) are the
fingerprint of the policy the robot expects; the server answers a state
whose fingerprint is not its policy's, or any datagram it cannot read, with
an error that carries the server's own fingerprint, so the robot can say
what it reached instead of timing out.  An entry spans [-32768, 32768) with
a resolution of 1/65536 (thesis: every state or action entry a 32-bit
integer).  ``decode`` never raises: it returns ``(message, None)`` or
``(None, reason)``.

Version 1 had no run and agent fields (count at offset 12);
a version-1 datagram is answered with an error saying to update the robot
side.  The error layout is kept in later versions, so a robot can always
print a newer server's complaint.
"""
from __future__ import annotations

import json
import struct
import zlib
from typing import NamedTuple

import numpy as np

MAGIC = b"SLES"
VERSION = 2
STATE, ACTION, ERROR = 1, 2, 3
SCALE = 65536.0
MAX_ENTRIES = 64
MAX_TEXT = 512
HEADER = struct.Struct("!4sBBHIIIH")
PREFIX = struct.Struct("!4sB")  # what every version shares
# error codes (the flags of an error datagram)
ERRORS = {1: "malformed", 2: "wrong version", 3: "not a state", 4: "wrong run", 5: "wrong agent",
          6: "wrong observation size", 7: "policy failed"}
CODES = {v: k for k, v in ERRORS.items()}


class Message(NamedTuple):
    kind: int
    sequence: int
    run: int
    agent: int
    values: np.ndarray  # float64, the decoded entries (empty for an error)
    text: str = ""  # an error's explanation
    code: int = 0  # an error's code (ERRORS)


def run_id(meta: dict) -> int:
    """A run's fingerprint: CRC-32 of its grid name, start time and agents' configs (as in config.json)."""
    key = json.dumps([meta.get("grid"), meta.get("started"), meta.get("agents")], sort_keys=True)
    return zlib.crc32(key.encode())


def to_fixed(values) -> np.ndarray:
    """Q16.16 entries; values beyond the representable range saturate (NaN becomes 0)."""
    v = np.nan_to_num(np.asarray(values, np.float64).ravel(), nan=0.0)
    return np.clip(np.round(v * SCALE), -2**31, 2**31 - 1).astype(np.int64)


def encode(kind: int, sequence: int, values, run: int = 0, agent: int = 0) -> bytes:
    entries = to_fixed(values)
    if len(entries) > MAX_ENTRIES:
        raise ValueError(f"{len(entries)} entries, at most {MAX_ENTRIES} fit a message")
    return HEADER.pack(MAGIC, VERSION, kind, 0, sequence & 0xFFFFFFFF, run, agent, len(entries)) + \
        entries.astype(">i4").tobytes()


def encode_error(sequence: int, reason: str, text: str, run: int = 0, agent: int = 0) -> bytes:
    """An error reply: ``reason`` one of ``ERRORS``' values, ``text`` one line for the robot to print."""
    data = " ".join(text.split()).encode()[:MAX_TEXT]
    return HEADER.pack(MAGIC, VERSION, ERROR, CODES[reason], sequence & 0xFFFFFFFF, run, agent, len(data)) + data


def peek_sequence(data: bytes) -> int:
    """The sequence number of a datagram too broken to decode (0 where it has none)."""
    if len(data) >= 12 and data[:4] == MAGIC:
        return struct.unpack_from("!I", data, 8)[0]
    return 0


def decode(data: bytes) -> tuple[Message | None, str | None]:
    """The message in ``data``, or why it was rejected."""
    if len(data) < PREFIX.size:
        return None, "truncated"
    magic, version = PREFIX.unpack_from(data)
    if magic != MAGIC:
        return None, "bad magic"
    if version < VERSION or (version > VERSION and (len(data) < 6 or data[5] != ERROR)):
        return None, "wrong version"
    if len(data) < HEADER.size:
        return None, "truncated"
    _, _, kind, flags, sequence, run, agent, count = HEADER.unpack_from(data)
    if kind == ERROR:
        if len(data) != HEADER.size + count or flags not in ERRORS:
            return None, "bad header"
        text = data[HEADER.size:].decode("utf-8", "replace")
        return Message(kind, sequence, run, agent, np.zeros(0), text, flags), None
    if kind not in (STATE, ACTION) or flags != 0:
        return None, "bad header"
    if count > MAX_ENTRIES:
        return None, "oversized"
    if len(data) != HEADER.size + 4 * count:
        return None, "truncated" if len(data) < HEADER.size + 4 * count else "oversized"
    entries = np.frombuffer(data, ">i4", count, HEADER.size).astype(np.float64) / SCALE
    return Message(kind, sequence, run, agent, entries), None
