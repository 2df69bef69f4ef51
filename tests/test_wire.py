"""The host-robot wire format: round trips, rejections by reason, and fuzzing (hypothesis)."""
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sles_jax.robot import wire

values = st.lists(st.floats(min_value=-30000, max_value=30000, allow_nan=False), max_size=wire.MAX_ENTRIES)


@given(kind=st.sampled_from([wire.STATE, wire.ACTION]), sequence=st.integers(0, 2**32 - 1), v=values)
def test_valid_messages_round_trip(kind, sequence, v):
    message, reason = wire.decode(wire.encode(kind, sequence, v))
    assert reason is None and message.kind == kind and message.sequence == sequence
    np.testing.assert_allclose(message.values, v, atol=0.5 / wire.SCALE + 1e-12)


@settings(max_examples=2000)
@given(data=st.binary(max_size=400))
def test_random_bytes_never_raise(data):
    message, reason = wire.decode(data)
    assert (message is None) != (reason is None)


@settings(max_examples=2000)
@given(v=values, seq=st.integers(0, 2**32 - 1), cut=st.integers(0, 300), flips=st.lists(
    st.tuples(st.integers(0, 300), st.integers(0, 255)), max_size=8), extra=st.binary(max_size=16))
@pytest.mark.slow
def test_mutated_messages_never_raise(v, seq, cut, flips, extra):
    data = bytearray(wire.encode(wire.STATE, seq, v))
    for pos, byte in flips:
        if pos < len(data):
            data[pos] = byte
    data = bytes(data[:cut]) + extra if cut < len(data) else bytes(data) + extra
    message, reason = wire.decode(data)
    assert (message is None) != (reason is None)
    if message is not None:
        assert len(message.values) <= wire.MAX_ENTRIES and np.isfinite(message.values).all()


def test_layout_by_hand_and_reasons():
    data = wire.encode(wire.STATE, 7, [1.0, -0.5], run=0xDEADBEEF, agent=3)
    assert data == b"SLES" + bytes([2, 1, 0, 0]) + struct.pack("!IIIH", 7, 0xDEADBEEF, 3, 2) + \
        struct.pack("!ii", 65536, -32768)
    message, _ = wire.decode(data)
    assert (message.run, message.agent, message.sequence) == (0xDEADBEEF, 3, 7)
    assert wire.decode(data[:10]) == (None, "truncated")
    assert wire.decode(data[:-1]) == (None, "truncated")
    assert wire.decode(data + b"\0\0\0\0") == (None, "oversized")
    assert wire.decode(b"SLEZ" + data[4:]) == (None, "bad magic")
    assert wire.decode(data[:4] + bytes([3]) + data[5:]) == (None, "wrong version")
    assert wire.decode(data[:5] + bytes([9]) + data[6:]) == (None, "bad header")
    too_many = wire.HEADER.pack(b"SLES", 2, 1, 0, 1, 0, 0, wire.MAX_ENTRIES + 1) + b"\0" * 4 * (wire.MAX_ENTRIES + 1)
    assert wire.decode(too_many) == (None, "oversized")
    # out-of-range values saturate instead of wrapping; NaN becomes 0
    big, _ = wire.decode(wire.encode(wire.ACTION, 1, [1e9, -1e9, float("nan")]))
    np.testing.assert_allclose(big.values, [(2**31 - 1) / 65536, -(2**31) / 65536, 0.0])


def test_a_version_1_datagram_is_refused_by_version():
    v1 = b"SLES" + bytes([1, 1, 0, 0]) + struct.pack("!IH", 7, 2) + struct.pack("!ii", 65536, -32768)  # the old layout
    assert wire.decode(v1) == (None, "wrong version")


def test_error_datagrams_by_hand_and_from_a_newer_version():
    data = wire.encode_error(9, "wrong agent", "wrong agent:\n  this server serves agent 3", run=5, agent=3)
    text = b"wrong agent: this server serves agent 3"  # whitespace folded: one line to print
    assert data == b"SLES" + bytes([2, 3]) + struct.pack("!HIIIH", 5, 9, 5, 3, len(text)) + text
    message, reason = wire.decode(data)
    assert reason is None and message.kind == wire.ERROR and message.text == text.decode()
    assert wire.ERRORS[message.code] == "wrong agent" and message.sequence == 9
    newer = data[:4] + bytes([7]) + data[5:]  # the error layout is kept, so a newer server's complaint reads
    assert wire.decode(newer)[0].text == text.decode()
    assert wire.decode(data[:4] + bytes([7]) + bytes([1]) + data[6:])[1] == "wrong version"
    assert wire.decode(data[:-1]) == (None, "bad header")
