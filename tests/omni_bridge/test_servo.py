"""The C servo tick (omni_bridge/servo.c) against the device side's rules in Python
(omni_hil/protocol/device_side.py): the same command, time, watchdog and faults give the
same torque and flags, over random inputs; and its clamp with the i²t budget. In-process:
the compiled tick is loaded with ctypes, no HD library is needed for these parts."""

from __future__ import annotations

import ctypes
import math
import shutil
import threading
import time

import numpy as np
import pytest

from omni_bridge import hd, servo
from omni_bridge.device import FATAL_ERRORS, FAULT_OF_ERROR, LOOP_END_ERRORS, OmniDevice
from omni_bridge.joint_map import JointMap
from omni_hil.control import safety
from omni_hil.protocol import wire
from omni_hil.protocol.device_side import DeviceSide
from tests.support.fakehd import Control

try:
    LIB = servo.load()
except servo.ServoLibraryError as exc:          # installed without a C compiler
    pytest.skip(str(exc), allow_module_level=True)
WATCHDOG_NS = 30_000_000


def c_choose(cmd: servo.Command, now: int, faults: int, base: int) -> tuple[tuple, int]:
    out = (ctypes.c_double * 3)()
    flags = LIB.servo_choose(ctypes.byref(cmd), now, WATCHDOG_NS, faults, base, out)
    return tuple(out), flags


@pytest.mark.long
def test_the_c_tick_chooses_as_the_device_side_does_over_random_inputs():
    """10^5 random cases: no command yet, fresh or stale by a few ns around the watchdog,
    ENABLE on or off, latched faults or none, lock-step's base flag or not."""
    rng = np.random.default_rng(7)
    codec = wire.Codec("omni0", 15000)
    for _ in range(100_000):
        lockstep = bool(rng.integers(2))
        side = DeviceSide(codec, WATCHDOG_NS, lockstep=lockstep)
        cmd = servo.Command()
        cmd.answers_seq = -1
        now = int(rng.integers(1, 10**12))
        if rng.random() < 0.9:
            tx = now - int(WATCHDOG_NS + rng.integers(-50, 50)) if rng.random() < 0.5 else now - int(rng.integers(0, 2 * WATCHDOG_NS))
            enable = bool(rng.random() < 0.8)
            torque = tuple(float(v) for v in rng.normal(0, 0.2, 3))
            side._sent[5 % len(side._sent)] = (5, tx)
            side.last_sent_seq = 5
            side.on_command(codec.encode_command(5, 0, safety.Command(torque, enable)), now)
            cmd.answers_seq, cmd.answered_tx_ns, cmd.enable = 5, tx, int(enable)
            for i in range(3):
                cmd.torque_nm[i] = side.newest.msg.torque_nm[i]    # the wire's float32-free f64 value
        faults = int(rng.integers(0, 64)) if rng.random() < 0.3 else 0
        side.faults = faults
        want = side.choose(now)
        got, flags = c_choose(cmd, now, faults, side._base_flags)
        assert got == tuple(want) and flags == side.flags, (now, cmd.answered_tx_ns, faults)


def _dev(peak_nm=(0.2, 0.35, 0.2), cont_nm=(0.117, 0.117, 0.117), peak_time_s=1.0, jmap=JointMap((-1, 1, 1), (0.0,) * 3, False)):
    d = servo.Dev()
    om = OmniDevice.__new__(OmniDevice)
    om.jmap = jmap
    to_hd, to_paper = om.torque_matrices()
    for r in range(3):
        for c in range(3):
            d.to_hd[3 * r + c], d.to_paper[3 * r + c] = to_hd[r][c], to_paper[r][c]
        d.continuous_mnm[r], d.peak_mnm[r] = 1e3 * cont_nm[r], 1e3 * peak_nm[r]
        d.budget_mnm2s[r] = 1e6 * (peak_nm[r] ** 2 - cont_nm[r] ** 2) * peak_time_s
    return d


def c_clamp(d: servo.Dev, tau, dt=1e-3):
    t = (ctypes.c_double * 3)(*tau)
    hd_mnm, applied = (ctypes.c_double * 3)(), (ctypes.c_double * 3)()
    clamped = LIB.servo_clamp(ctypes.byref(d), t, dt, hd_mnm, applied)
    return bool(clamped), tuple(hd_mnm), tuple(applied)


def test_the_clamp_maps_to_the_device_frame_in_mnm_and_reports_the_applied_torque():
    d = _dev()
    clamped, hd_mnm, applied = c_clamp(d, (0.05, -0.1, 0.02))
    assert not clamped and hd_mnm == pytest.approx((-50.0, -100.0, 20.0)) and applied == (0.05, -0.1, 0.02)
    clamped, hd_mnm, applied = c_clamp(d, (0.0, 0.5, 0.0))
    assert clamped and hd_mnm[1] == pytest.approx(350.0) and applied == pytest.approx((0.0, 0.35, 0.0))  # the peak
    clamped, hd_mnm, applied = c_clamp(d, (math.nan, 0.1, 0.0))
    assert clamped and hd_mnm == (0.0, 0.0, 0.0) and applied == (0.0, 0.0, 0.0)   # non-finite: zero, as the emulator
    d = _dev(jmap=JointMap((1, -1, 1), (0.0,) * 3, True))      # a relative elbow mixes joints 2 and 3
    clamped, hd_mnm, applied = c_clamp(d, (0.01, 0.02, 0.03))
    assert not clamped and hd_mnm == pytest.approx((10.0, -20.0 + 30.0, 30.0))


def test_the_peak_lasts_peak_time_s_from_rest_then_the_clamp_is_the_continuous_rating():
    d = _dev(peak_time_s=1.0)
    held = 0
    for tick in range(3000):                   # 3 s at 1 kHz, asking for more than the peak on joint 2
        _, hd_mnm, _ = c_clamp(d, (0.0, 1.0, 0.0))
        if hd_mnm[1] > 117.0 + 1e-9:
            held = tick + 1
    assert held == pytest.approx(1000, abs=2)          # the peak for 1 s, then continuous
    assert hd_mnm[1] == pytest.approx(117.0)
    for _ in range(3000):                      # at rest the budget refills ...
        c_clamp(d, (0.0, 0.0, 0.0))
    _, hd_mnm, _ = c_clamp(d, (0.0, 1.0, 0.0))
    assert hd_mnm[1] == pytest.approx(350.0)          # ... and the peak is there again
    assert d.budget_limited_ticks >= 1900


def test_the_structure_layout_matches_the_compiled_tick():
    assert LIB.servo_sizeof() == ctypes.sizeof(servo.Shared)


@pytest.fixture
def tick_on_fake(fake_hd_lib, tmp_path, monkeypatch):
    """(servo, control): a Servo on a private copy of the fake HD library in this process,
    one device opened with force output on and its torque allowed; the test calls the tick
    itself (no scheduler)."""
    monkeypatch.setenv("FAKEHD_CONTROL", str(tmp_path / "c"))
    ctl = Control(tmp_path / "c")
    lib = hd.load(str(shutil.copy(fake_hd_lib, tmp_path / "libHD.so")))
    h = lib.hdInitDevice(hd.HD_DEFAULT_DEVICE)
    lib.hdEnable(hd.HD_FORCE_OUTPUT)
    s = servo.Servo(lib, 1_000_000, 10, True, sorted(FATAL_ERRORS), FAULT_OF_ERROR, -1, sorted(LOOP_END_ERRORS))
    om = OmniDevice.__new__(OmniDevice)
    om.jmap = JointMap((-1, 1, 1), (0.0,) * 3, False)
    to_hd, to_paper = om.torque_matrices()
    big = (1e12, 1e12, 1e12)                        # no clamp: the torque arrives as written
    s.add_device(h, 10**10, to_hd, to_paper, big, big, (0.0,) * 3, 2.0, 0, False)
    s.dev(0).torque_allowed = 1
    yield s, ctl
    ctl.close()


@pytest.mark.process        # the fake's fixture runs cc
def test_two_writers_never_leave_the_command_seqlock_odd_or_torn_and_the_tick_reads_the_last(tick_on_fake):
    """Two writer threads, 10^6 commands each, at full speed in C (ctypes runs each call
    without the GIL), a reader as the tick reads beside them: no command copied from two
    writes, the version even and advanced by 2 per write at the end (no write lost or left
    half done), and the tick then applies the last command written."""
    s, ctl = tick_on_fake
    d, n = s.dev(0), 10**6
    lib = s.lib
    ready, stop, seen = ctypes.c_int64(0), ctypes.c_int64(0), (ctypes.c_int64 * 3)()
    reader = threading.Thread(target=lib.servo_test_read_commands, args=(ctypes.byref(d), ctypes.byref(stop), seen))
    fresh = time.monotonic_ns()                     # within the fixture's 10 s watchdog when the tick reads it
    writers = [threading.Thread(target=lib.servo_test_write_commands,
                                args=(ctypes.byref(d), w, n, fresh, ctypes.byref(ready), 2)) for w in (0, 1)]
    reader.start()
    t0 = time.monotonic()
    for w in writers:                               # they start together, at a barrier in C
        w.start()
    for w in writers:
        w.join()
    took_s = time.monotonic() - t0
    stop.value = 1
    reader.join()
    reads, torn, gave_up = seen
    assert reads > 0 and torn == 0, (reads, torn, gave_up)
    assert d.cmd.version == 2 * 2 * n and d.cmd_writer == 0
    last = d.cmd.answers_seq
    assert last in (n - 1, 2 * n - 1)
    # the tick's read after the writers stopped: the last command, fresh (its enable is
    # last & 1: set), applied through the joint map in mN·m
    lib.servo_tick(s.user_data)
    assert d.last_cmd.answers_seq == last and tuple(d.last_cmd.torque_nm) == (last, -last, 0.5 * last)
    assert s.reading(0).flags & wire.FLAG_TORQUE_ON
    assert tuple(ctl.dev(0).torque_mnm) == (-1000.0 * last, -1000.0 * last, 500.0 * last)
    print(f"2 x {n} writes in {took_s:.2f} s; {reads} reads beside them, {gave_up} gave up")


def test_a_reading_is_one_ticks_whole_for_two_readers_at_once_and_none_when_it_gives_up():
    """A C writer writes readings as the tick does (every field of the k-th is k) while two
    Python threads read (the publisher and --check-pose's main thread): every reading each
    gets is one write's. A reading whose version stays odd (a tick stopped mid-write) is
    None, never a mix."""
    s = servo.Servo.__new__(servo.Servo)            # only the calls: no HD library needed here
    s.lib, s.shared = LIB, servo.Shared()
    d = s.shared.dev[0]
    stop = ctypes.c_int64(0)
    writer = threading.Thread(target=LIB.servo_test_write_readings, args=(ctypes.byref(d), ctypes.byref(stop)))
    mixed, got = [], [0, 0]

    def read(who: int) -> None:
        for _ in range(20_000):
            r = s.reading(0)
            if r is None or r.tick == 0:
                continue
            got[who] += 1
            k = r.tick
            if not (r.buttons == r.calibration == r.flags == r.faults == k
                    and r.q_hd == r.position_mm == r.applied_nm == (float(k),) * 3 and r.temperature == (float(k),) * 6):
                mixed.append(r)

    readers = [threading.Thread(target=read, args=(i,)) for i in (0, 1)]
    writer.start()
    for t in readers:
        t.start()
    for t in readers:
        t.join()
    stop.value = 1
    writer.join()
    assert got[0] > 0 and got[1] > 0 and not mixed, (got, mixed[:2])
    d.reading.version += 1                           # odd: a write that never ends
    assert s.reading(0) is None


@pytest.mark.process        # the fake's fixture runs cc
def test_the_budget_is_charged_over_the_measured_interval_not_a_nominal_period(tick_on_fake):
    """Two ticks 20 ms apart (a late callback at 1 kHz): the torque the first set was held
    for the measured interval, and the i²t budget is charged for all of it."""
    s, ctl = tick_on_fake
    d = s.dev(0)
    cont, peak = 100.0, 350.0
    for j in range(3):
        d.continuous_mnm[j], d.peak_mnm[j], d.budget_mnm2s[j] = cont, peak, 1e9
    s.set_command(0, 0, time.monotonic_ns(), True, (0.0, 0.3, 0.0))    # 300 mN·m on the shoulder
    s.lib.servo_tick(s.user_data)
    assert tuple(ctl.dev(0).torque_mnm)[1] == pytest.approx(300.0) and d.i2t_mnm2s[1] == 0.0
    t_first = s.shared.last_t0_ns
    time.sleep(0.02)
    s.lib.servo_tick(s.user_data)
    held_s = (s.shared.last_t0_ns - t_first) * 1e-9
    assert held_s >= 0.02 and s.shared.interval_max_ns == s.shared.last_t0_ns - t_first
    assert d.i2t_mnm2s[1] == pytest.approx((300.0 ** 2 - cont ** 2) * held_s, rel=1e-12)
    assert d.i2t_mnm2s[0] == 0.0                   # a joint held at zero only drains
