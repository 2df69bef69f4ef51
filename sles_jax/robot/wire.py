"""The host-robot wire format (thesis 4.1, done robustly): one UDP datagram per message.

All fields in network byte order (big-endian)::

    offset  size  field
    0       4     magic     b"SLES"
    4       1     version   1
    5       1     kind      1 = state (robot -> host), 2 = action (host -> robot)
    6       2     flags     0 (reserved)
    8       4     sequence  uint32, chosen by the robot; a reply carries its request's
    12      2     count     uint16, number of entries that follow, <= MAX_ENTRIES
    14      4*n   entries   int32 each, fixed point Q16.16: value = entry / 65536

So an entry spans [-32768, 32768) with a resolution of 1/65536 (thesis: every
state or action entry a 32-bit integer).  A datagram whose length, magic,
version, kind, flags or count is wrong is rejected with a reason, never an
exception: ``decode`` returns ``(message, None)`` or ``(None, reason)``.
"""
from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

MAGIC = b"SLES"
VERSION = 1
STATE, ACTION = 1, 2
SCALE = 65536.0
MAX_ENTRIES = 64
HEADER = struct.Struct("!4sBBHIH")


class Message(NamedTuple):
    kind: int
    sequence: int
    values: np.ndarray  # float64, the decoded entries


def to_fixed(values) -> np.ndarray:
    """Q16.16 entries; values beyond the representable range saturate (NaN becomes 0)."""
    v = np.nan_to_num(np.asarray(values, np.float64).ravel(), nan=0.0)
    return np.clip(np.round(v * SCALE), -2**31, 2**31 - 1).astype(np.int64)


def encode(kind: int, sequence: int, values) -> bytes:
    entries = to_fixed(values)
    if len(entries) > MAX_ENTRIES:
        raise ValueError(f"{len(entries)} entries, at most {MAX_ENTRIES} fit a message")
    return HEADER.pack(MAGIC, VERSION, kind, 0, sequence & 0xFFFFFFFF, len(entries)) + \
        entries.astype(">i4").tobytes()


def decode(data: bytes) -> tuple[Message | None, str | None]:
    """The message in ``data``, or why it was rejected."""
    if len(data) < HEADER.size:
        return None, "truncated"
    magic, version, kind, flags, sequence, count = HEADER.unpack_from(data)
    if magic != MAGIC:
        return None, "bad magic"
    if version != VERSION:
        return None, "wrong version"
    if kind not in (STATE, ACTION) or flags != 0:
        return None, "bad header"
    if count > MAX_ENTRIES:
        return None, "oversized"
    if len(data) != HEADER.size + 4 * count:
        return None, "truncated" if len(data) < HEADER.size + 4 * count else "oversized"
    entries = np.frombuffer(data, ">i4", count, HEADER.size).astype(np.float64) / SCALE
    return Message(kind, sequence, entries), None
