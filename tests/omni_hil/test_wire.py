import math
import random
import struct

import pytest

from omni_hil.control import safety
from omni_hil.protocol import wire

CODEC = wire.Codec("omni0", 15000)


def state(**kw):
    base = dict(seq=7, device_time_ns=70_000_000, counts=(1, -620, -1194), buttons=0, flags=wire.FLAG_TORQUE_ON,
                faults=0, applied_cmd_seq=6, applied_cmd_latency_ns=312_000, late_commands=0, rejected_commands=0)
    base.update(kw)
    return wire.StateMsg(**base)


def test_sizes_are_as_documented():
    assert wire.STATE_SIZE == 96 and wire.COMMAND_SIZE == 72


def test_state_round_trip_and_layout():
    m = state()
    b = CODEC.encode_state(m)
    assert len(b) == 96 and b[:4] == b"OMNI" and struct.unpack_from("<HH", b, 4) == (1, 1)
    assert b[8:24] == b"omni0" + b"\0" * 11
    assert struct.unpack_from("<Qq3i", b, 24) == (7, 70_000_000, 1, -620, -1194)
    assert CODEC.decode_state(b) == m


def test_command_round_trip_and_layout():
    cmd = safety.apply(_cfg().safety, safety.SafetyState(), 0, 1.0, (0.1, -0.2, 0.05), (0, 0, 0), (0, -0.1, -0.1), None)[1].command
    b = CODEC.encode_command(41, 123, cmd)
    assert len(b) == 72 and struct.unpack_from("<HH", b, 4) == (1, 2)
    assert struct.unpack_from("<Qq3dI", b, 24) == (41, 123, 0.1, -0.2, 0.05, wire.CMD_ENABLE)
    assert CODEC.decode_command(b) == wire.CommandMsg(41, 123, (0.1, -0.2, 0.05), True)
    z = CODEC.decode_command(CODEC.encode_command(1, 2, safety.ZERO))
    assert z.torque_nm == (0.0, 0.0, 0.0) and not z.enable


def test_only_safety_commands_can_be_encoded():
    with pytest.raises(TypeError):
        CODEC.encode_command(1, 2, ((0.1, 0.1, 0.1), True))  # type: ignore[arg-type]


def _cfg():
    from omni_hil.config import load_config
    return load_config()


@pytest.mark.parametrize("mutate, reason", [
    (lambda b: b[:-1], "length"),
    (lambda b: b + b"\0", "length"),
    (lambda b: b"OMNX" + b[4:], "magic"),
    (lambda b: b[:4] + struct.pack("<H", 2) + b[6:], "version"),
    (lambda b: b[:6] + struct.pack("<H", 2) + b[8:], "kind"),
    (lambda b: b[:8] + b"omni1".ljust(16, b"\0") + b[24:], "device_id"),
    (lambda b: b[:40] + struct.pack("<i", 15001) + b[44:], "counts_range"),
    (lambda b: b[:32] + struct.pack("<q", -1) + b[40:], "time"),
    (lambda b: b[:56] + struct.pack("<I", 1 << 4) + b[60:], "flags"),
    (lambda b: b[:64] + struct.pack("<I", 1) + b[68:], "reserved"),
    (lambda b: b[:68] + struct.pack("<I", 1) + b[72:], "reserved"),
])
def test_bad_state_is_rejected_with_a_reason(mutate, reason):
    with pytest.raises(wire.WireError, match=reason):
        CODEC.decode_state(mutate(CODEC.encode_state(state())))


def test_unknown_fault_bits_are_accepted_as_faults():
    b = bytearray(CODEC.encode_state(state()))
    struct.pack_into("<I", b, 60, 1 << 20)
    assert CODEC.decode_state(bytes(b)).faults == 1 << 20


@pytest.mark.parametrize("offset, value, reason", [(64, 2, "flags"), (68, 1, "reserved")])
def test_bad_command_flags_and_reserved_are_rejected(offset, value, reason):
    b = bytearray(CODEC.encode_command(1, 2, safety.ZERO))
    struct.pack_into("<I", b, offset, value)
    with pytest.raises(wire.WireError, match=reason):
        CODEC.decode_command(bytes(b))


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_command_is_rejected(value):
    b = bytearray(CODEC.encode_command(1, 2, safety.ZERO))
    struct.pack_into("<d", b, 48, value)
    with pytest.raises(wire.WireError, match="non_finite"):
        CODEC.decode_command(bytes(b))


def test_random_bytes_never_raise_anything_but_wire_error():
    rng = random.Random(3)
    good_s, good_c = CODEC.encode_state(state()), CODEC.encode_command(1, 2, safety.ZERO)
    for i in range(20_000):
        base = good_s if i % 2 else good_c
        b = bytearray(base if rng.random() < 0.7 else rng.randbytes(rng.choice([0, 1, 50, 72, 96, 200])))
        for _ in range(rng.randint(0, 4)):
            if b:
                b[rng.randrange(len(b))] = rng.randrange(256)
        for decode in (CODEC.decode_state, CODEC.decode_command):
            try:
                decode(bytes(b))
            except wire.WireError:
                pass


def test_keys():
    k = wire.keys("lab/omni", "dev1")
    assert k.state == "lab/omni/dev1/state" and k.command == "lab/omni/dev1/command"
    assert k.ctl == "lab/omni/dev1/ctl" and k.alive_device == "lab/omni/dev1/alive/bridge"
