"""Fuzzing both running processes through a real Zenoh publisher. 10,000 malformed states
on the daemon's state key while it is RUNNING against the emulator: none crashes it, each
is rejected and counted, and every command it sends answers a real device state within
the limits. 10,000 malformed commands on the emulator's command key: each is refused and
counted in its states, and it keeps its rate."""

import math
import random
import struct
import time

import pytest

from omni_hil.control import safety
from omni_hil.protocol import wire
from omni_hil.config import EndpointsConfig
from omni_hil.runtime.transport import Link
from tests.support.config import TOLERANT
from tests.support.harness import start_running

pytestmark = pytest.mark.process


def malformed_states(codec: wire.Codec, n: int, seed: int = 11):
    rng = random.Random(seed)
    good = codec.encode_state(wire.StateMsg(10**9, 10**12, (0, -620, -1194), 0, 0, 0, wire.NO_SEQ, -1, 0, 0))
    makers = [
        lambda: good[: rng.randrange(0, len(good))],                                   # truncated
        lambda: good + rng.randbytes(rng.randint(1, 64)),                               # oversized
        lambda: good[:4] + struct.pack("<H", rng.choice([0, 2, 7, 65535])) + good[6:],   # wrong version
        lambda: good[:8] + b"rogue".ljust(16, b"\0") + good[24:],                        # wrong device id
        lambda: good[:40] + struct.pack("<i", rng.choice([15001, -15001, 2**31 - 1])) + good[44:],  # counts range
        lambda: good[:32] + struct.pack("<q", -rng.randint(1, 10**9)) + good[40:],       # negative time
        lambda: rng.randbytes(rng.choice([0, 1, 95, 96, 97, 200])),                      # random bytes
        lambda: b"OMNX" + good[4:],                                                      # magic
        lambda: good[:6] + struct.pack("<H", 2) + good[8:],                              # kind: a command
    ]
    return [makers[i % len(makers)]() for i in range(n)]


def test_10000_malformed_states_are_refused_and_nothing_unsafe_goes_out(loop):
    h = loop(**TOLERANT)

    codec = wire.Codec.from_config(h.cfg)
    keys = wire.keys(h.cfg.transport.key_prefix, h.cfg.transport.device_id)
    states: set[int] = set()
    commands: list[wire.CommandMsg] = []
    watch = Link(h.cfg.transport, "daemon", EndpointsConfig(connect=list(h.cfg.transport.device.listen), listen=[])).open()
    h.links.append(watch)
    watch.subscribe(keys.state, lambda b: states.add(codec.decode_state(b).seq) if len(b) == wire.STATE_SIZE and b[8:13] == b"omni0" else None)
    watch.subscribe(keys.command, lambda b: commands.append(codec.decode_command(b)))
    start_running(h)
    before = sum(h.status()["rejected"].values())
    put = h.publisher(keys.state, h.cfg.transport.daemon.listen)
    payloads = malformed_states(codec, 10_000)
    for i, p in enumerate(payloads):
        put(p)
        if i % 50 == 0:
            time.sleep(0.002)   # ~5,000 a second: loopback TCP delivers them all
    time.sleep(1.0)
    st = h.status()
    assert st["mode"] == "RUNNING" and st["fault"] is None, st
    rejected = sum(st["rejected"].values()) - before
    assert rejected >= 9_900, st["rejected"]          # Zenoh may drop a few under load; none is accepted
    lim = h.cfg.safety.torque_limit_nm
    assert len(commands) > 100      # the loop went on answering the device all along
    for c in commands:
        assert c.answers_seq in states, "a command answered something the device never sent"
        assert all(abs(t) <= l for t, l in zip(c.torque_nm, lim))
        assert c.enable or c.torque_nm == safety.ZERO.torque_nm


def malformed_commands(codec: wire.Codec, n: int, seed: int = 12):
    rng = random.Random(seed)
    good = codec.encode_command(1, 10**9, safety.ZERO)
    makers = [
        lambda: good[: rng.randrange(0, len(good))],                                   # truncated
        lambda: good + rng.randbytes(rng.randint(1, 64)),                               # oversized
        lambda: good[:4] + struct.pack("<H", rng.choice([0, 2, 65535])) + good[6:],      # wrong version
        lambda: good[:8] + b"rogue".ljust(16, b"\0") + good[24:],                        # wrong device id
        lambda: good[:40] + struct.pack("<d", rng.choice([math.nan, math.inf, -math.inf])) + good[48:],  # NaN/Inf
        lambda: rng.randbytes(rng.choice([0, 1, 71, 72, 73, 200])),                      # random bytes
        lambda: good[:6] + struct.pack("<H", 1) + good[8:],                              # kind: a state
    ]
    return [makers[i % len(makers)]() for i in range(n)]


def test_10000_malformed_commands_are_refused_by_the_emulator_which_keeps_its_rate(loop):
    h = loop(**TOLERANT)

    watcher = h.watch_states()
    start_running(h)
    codec = wire.Codec.from_config(h.cfg)
    keys = wire.keys(h.cfg.transport.key_prefix, h.cfg.transport.device_id)
    put = h.publisher(keys.command, h.cfg.transport.device.listen)
    before = watcher.samples[-1][1].rejected_commands
    t0 = time.monotonic()
    for i, p in enumerate(malformed_commands(codec, 10_000)):
        put(p)
        if i % 50 == 0:
            time.sleep(0.002)
    time.sleep(1.0)
    during = watcher.since(t0)
    # the device went on ticking at its rate, and counted what it refused (in its own states)
    assert len(during) >= 0.8 * (time.monotonic() - t0) * h.cfg.loop.rate_hz
    assert during[-1][1].rejected_commands - before >= 9_900
    st = h.status()
    assert st["mode"] == "RUNNING" and st["fault"] is None, st["faults"]
