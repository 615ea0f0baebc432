"""Property-based fuzzing of the wire decoders (hypothesis): whatever the bytes, a
decoder returns a valid message or raises WireError, and a returned message is valid."""

import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from omni_hil.control import safety
from omni_hil.protocol import wire

# thousands of hypothesis examples a test (make test, not test-fast)
pytestmark = pytest.mark.long

CODEC = wire.Codec("omni0", 15000)
GOOD_STATE = CODEC.encode_state(wire.StateMsg(7, 70_000_000, (1, -620, -1194), 0, 0, 0, 6, 1000, 0, 0))
GOOD_CMD = CODEC.encode_command(7, 1, safety.ZERO)
FUZZ = settings(max_examples=5000, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def mutations(base: bytes):
    """Truncated, extended, byte-flipped, spliced: close to valid, where bugs live."""
    return st.one_of(
        st.binary(max_size=256),
        st.integers(0, len(base)).map(lambda n: base[:n]),
        st.binary(min_size=1, max_size=64).map(lambda extra: base + extra),
        st.lists(st.tuples(st.integers(0, len(base) - 1), st.integers(0, 255)), min_size=1, max_size=8).map(
            lambda edits: bytes(_apply(base, edits))),
        st.tuples(st.integers(0, len(base)), st.binary(max_size=16)).map(lambda t: base[:t[0]] + t[1] + base[t[0] + len(t[1]):]),
    )


def _apply(base: bytes, edits):
    b = bytearray(base)
    for i, v in edits:
        b[i] = v
    return b


@FUZZ
@given(mutations(GOOD_STATE))
def test_state_decoder_returns_valid_or_raises_wire_error(data):
    try:
        m = CODEC.decode_state(data)
    except wire.WireError:
        return
    assert len(data) == wire.STATE_SIZE and data[8:24] == b"omni0".ljust(16, b"\0")
    assert all(abs(c) <= 15000 for c in m.counts) and m.device_time_ns >= 0


@FUZZ
@given(mutations(GOOD_CMD))
def test_command_decoder_returns_valid_or_raises_wire_error(data):
    try:
        m = CODEC.decode_command(data)
    except wire.WireError:
        return
    assert len(data) == wire.COMMAND_SIZE
    assert all(math.isfinite(t) for t in m.torque_nm)


@FUZZ
@given(st.floats(allow_nan=True, allow_infinity=True), st.integers(0, 2))
def test_any_non_finite_torque_is_refused(value, joint):
    b = bytearray(GOOD_CMD)
    struct.pack_into("<d", b, 40 + 8 * joint, value)
    try:
        m = CODEC.decode_command(bytes(b))
        assert math.isfinite(value) and m.torque_nm[joint] == value
    except wire.WireError as exc:
        assert not math.isfinite(value) and str(exc) == "non_finite"
