"""The fake HD library itself (omni_bridge/fakehd.c), in process: its control file's
layout against the Python mirror, and what it shows beside the joint angles (the position
of its own forward kinematics, ratings, temperatures, model) and does on its own (force
output off, a failing calibration call, a stuck scheduler, missed slots)."""

from __future__ import annotations

import ctypes
import math
import mmap
import shutil
import time

import pytest

from omni_bridge import hd
from omni_bridge.bridge import joint_map
from omni_bridge.joint_map import JointMap
from omni_hil.control import kinematics
from tests.support import fakehd
from tests.support.fakehd import Control, FakeControl

pytestmark = pytest.mark.process      # the fake_hd_lib fixture runs cc


@pytest.fixture
def fake(fake_hd_lib, tmp_path, monkeypatch):
    """(lib, control) on a private copy of the library: the fake attaches its control file
    once per loaded instance, and a copy is a new instance, so each test has its own file."""
    monkeypatch.setenv("FAKEHD_CONTROL", str(tmp_path / "c"))
    ctl = Control(tmp_path / "c")
    lib = hd.load(str(shutil.copy(fake_hd_lib, tmp_path / "libHD.so")))
    yield lib, ctl
    lib.hdStopScheduler()
    ctl.close()


def _get(lib, what: int, n: int) -> list[float]:
    buf = (ctypes.c_double * (n + 1))(*([-123.0] * (n + 1)))      # one sentinel past what it may write
    lib.hdGetDoublev(what, buf)
    assert buf[n] == -123.0, f"0x{what:04x} wrote more than {n} doubles"
    return list(buf[:n])


def _eq40_mm(jm: JointMap, q, geometry_m, frame_offset_mm=(0.0, 0.0, 0.0)):
    x = kinematics.forward(jm.to_paper(q), *geometry_m)
    return [1e3 * x[k] + frame_offset_mm[k] for k in range(3)]


def test_the_mirror_has_the_c_layout_and_a_fresh_file_the_same_defaults(fake_hd_lib, tmp_path, monkeypatch):
    lib = hd.load(str(shutil.copy(fake_hd_lib, tmp_path / "libHD.so")))
    lib.fakehd_control_size.restype = ctypes.c_size_t
    lib.fakehd_control_size.argtypes = []
    assert lib.fakehd_control_size() == ctypes.sizeof(FakeControl)
    # the C side initialises a fresh file (attach(): here through hdSetSchedulerRate, which
    # writes the default rate again): byte for byte what Control writes
    monkeypatch.setenv("FAKEHD_CONTROL", str(tmp_path / "fresh"))
    lib.hdSetSchedulerRate(1000)
    Control(tmp_path / "mirror").close()
    fresh, mirror = (tmp_path / "fresh").read_bytes(), (tmp_path / "mirror").read_bytes()
    assert len(fresh) == len(mirror) == ctypes.sizeof(FakeControl)
    assert fresh == mirror
    with open(tmp_path / "fresh", "r+b") as f, mmap.mmap(f.fileno(), 0) as mm:
        c = FakeControl.from_buffer(mm)
        d = c.dev[1]
        assert list(d.true_sign) == [1, 1, 1] and (d.l1_m, d.l2_m, d.ly_m, d.lz_m) == (0.133, 0.133, 0.023, 0.168)
        assert list(d.temperature) == [0.2] * 6 and d.model == b"PHANTOM Omni (fake)"
        del c, d


def test_a_default_bridge_sees_a_position_consistent_with_its_angles(fake, cfg):
    lib, ctl = fake
    k = cfg.kinematics
    jm = joint_map(cfg.bridge.devices[0].joint_map)
    assert lib.hdInitDevice(hd.HD_DEFAULT_DEVICE) == 0
    for q in [(0.0, 0.0, 0.0), (0.4, -0.3, 0.7)]:
        ctl.set_angles(q)
        assert _get(lib, fakehd.HD_CURRENT_POSITION, 3) == pytest.approx(
            _eq40_mm(jm, q, (k.l1_m, k.l2_m, k.ly_m, k.lz_m)), abs=1e-9)
    assert hd.drain_errors(lib) == []


def test_the_position_follows_the_true_map_geometry_and_frame_offset(fake):
    lib, ctl = fake
    jm = JointMap((1, -1, -1), (0.1, -0.2, 0.3), True)
    geometry = (0.14, 0.125, 0.03, 0.16)
    t = (5.0, -2.0, 10.0)
    assert lib.hdInitDevice(b"Omni2") == 1
    ctl.set_true_map(jm.sign, jm.offset_rad, jm.elbow_relative, i=1)
    d = ctl.dev(1)
    d.l1_m, d.l2_m, d.ly_m, d.lz_m = geometry
    d.frame_offset_mm[:] = t
    for q in [(0.25, 0.5, -0.6), (-1.0, -0.2, 1.1)]:
        ctl.set_angles(q, i=1)
        got = _get(lib, fakehd.HD_CURRENT_POSITION, 3)
        assert got == pytest.approx(_eq40_mm(jm, q, geometry, t), abs=1e-9)
        # the relative elbow matters: the absolute reading of the same q is elsewhere
        assert math.dist(got, _eq40_mm(jm._replace(elbow_relative=False), q, geometry, t)) > 1.0
    assert hd.drain_errors(lib) == []


def test_ratings_temperatures_and_model_read_back(fake):
    lib, ctl = fake
    assert lib.hdInitDevice(hd.HD_DEFAULT_DEVICE) == 0
    assert _get(lib, fakehd.HD_NOMINAL_MAX_FORCE, 1) == [3.3]
    assert _get(lib, fakehd.HD_NOMINAL_MAX_CONTINUOUS_FORCE, 1) == [0.88]
    assert _get(lib, fakehd.HD_MOTOR_TEMPERATURE, 6) == [0.2] * 6
    assert lib.hdGetString(fakehd.HD_DEVICE_MODEL_TYPE) == b"PHANTOM Omni (fake)"
    d = ctl.dev(0)
    d.nominal_max_force_n, d.nominal_max_continuous_force_n = 2.5, 0.6
    d.temperature[2] = 0.95
    d.model = b"PHANTOM Omni"
    assert _get(lib, fakehd.HD_NOMINAL_MAX_FORCE, 1) == [2.5]
    assert _get(lib, fakehd.HD_NOMINAL_MAX_CONTINUOUS_FORCE, 1) == [0.6]
    assert _get(lib, fakehd.HD_MOTOR_TEMPERATURE, 6) == [0.2, 0.2, 0.95, 0.2, 0.2, 0.2]
    assert lib.hdGetString(fakehd.HD_DEVICE_MODEL_TYPE) == b"PHANTOM Omni"
    assert lib.hdInitDevice(b"Omni2") == 1          # per device: the current one's
    ctl.dev(1).model = b"X" * 32                    # all 32 used: still terminated
    assert lib.hdGetString(fakehd.HD_DEVICE_MODEL_TYPE) == b"X" * 32
    assert _get(lib, fakehd.HD_NOMINAL_MAX_FORCE, 1) == [3.3]
    assert hd.drain_errors(lib) == []


def test_force_off_next_turns_force_output_off_at_the_next_frame(fake):
    lib, ctl = fake
    h = lib.hdInitDevice(hd.HD_DEFAULT_DEVICE)
    lib.hdEnable(hd.HD_FORCE_OUTPUT)
    torque = (ctypes.c_double * 3)(40.0, 0.0, 0.0)
    lib.hdBeginFrame(h)
    lib.hdSetDoublev(hd.HD_CURRENT_JOINT_TORQUE, torque)
    lib.hdEndFrame(h)
    assert ctl.dev(0).torque_mnm[0] == 40.0 and lib.hdIsEnabled(hd.HD_FORCE_OUTPUT)
    ctl.dev(0).force_off_next = 1
    assert lib.hdIsEnabled(hd.HD_FORCE_OUTPUT)      # not before the frame
    lib.hdBeginFrame(h)
    assert not lib.hdIsEnabled(hd.HD_FORCE_OUTPUT) and ctl.dev(0).force_off_next == 0
    lib.hdSetDoublev(hd.HD_CURRENT_JOINT_TORQUE, torque)
    lib.hdEndFrame(h)
    d = ctl.dev(0)
    assert d.force_enabled == 0 and d.torque_mnm[0] == 0.0 and d.nonzero_while_disabled == 1
    assert ctl.torques()[-1][2] is False
    lib.hdEnable(hd.HD_FORCE_OUTPUT)                # once: the bridge may turn it on again
    lib.hdBeginFrame(h)
    lib.hdEndFrame(h)
    assert lib.hdIsEnabled(hd.HD_FORCE_OUTPUT)
    assert hd.drain_errors(lib) == []


def test_calibration_error_is_pushed_once_and_that_call_fails(fake):
    lib, ctl = fake
    lib.hdInitDevice(hd.HD_DEFAULT_DEVICE)
    d = ctl.dev(0)
    d.calibration = fakehd.HD_CALIBRATION_NEEDS_UPDATE
    d.calibration_error = fakehd.HD_INVALID_VALUE
    lib.hdUpdateCalibration(hd.HD_CALIBRATION_INKWELL)
    assert [e.errorCode for e in hd.drain_errors(lib)] == [hd.HD_INVALID_VALUE]
    assert d.calibration_error == 0 and d.calibration == fakehd.HD_CALIBRATION_NEEDS_UPDATE
    assert d.calibration_updates == 0
    lib.hdUpdateCalibration(hd.HD_CALIBRATION_INKWELL)
    assert hd.drain_errors(lib) == []
    assert d.calibration == fakehd.HD_CALIBRATION_OK and d.calibration_updates == 1


def test_a_frozen_scheduler_calls_nothing_and_its_next_tick_is_a_missed_slot(fake):
    lib, ctl = fake
    calls = []
    cb = hd.CALLBACK(lambda _u: calls.append(1) or hd.HD_CALLBACK_CONTINUE)
    lib.hdScheduleAsynchronous(cb, None, hd.HD_MAX_SCHEDULER_PRIORITY)
    lib.hdStartScheduler()
    ctl.wait(lambda: len(calls) > 20, 5.0, "callbacks")
    ctl.c.freeze = 1
    time.sleep(0.05)                                # a tick under way finishes
    n, ticks, missed = len(calls), ctl.c.ticks, ctl.c.missed_slots
    time.sleep(0.15)
    assert len(calls) == n and ctl.c.ticks == ticks and ctl.c.scheduler_running == 1
    ctl.c.freeze = 0
    ctl.wait(lambda: len(calls) > n + 20, 5.0, "callbacks after the freeze")
    assert ctl.c.missed_slots >= missed + 1 and ctl.c.ticks > ticks
    lib.hdStopScheduler()
    assert ctl.c.stopped == 1


def test_the_hand_moves_the_stylus_on_its_sweep_while_force_is_off_and_lets_go(fake):
    """θ(t) = centre + amplitude sin(2π t / period) in the paper's frame, through the true map
    into HD angles (t: the hand's own clock); force output on, the hand lets go and the arm
    is the fake's dynamics again. Stepped by the test hook, as a tick steps it."""
    lib, ctl = fake
    lib.fakehd_step.argtypes, lib.fakehd_step.restype = [ctypes.c_double], None
    jm = JointMap((1, -1, -1), (0.1, -0.2, 0.3), True)
    assert lib.hdInitDevice(hd.HD_DEFAULT_DEVICE) == 0
    ctl.set_true_map(jm.sign, jm.offset_rad, jm.elbow_relative)
    d = ctl.dev(0)
    assert tuple(d.hand_period_s) == fakehd.DEFAULT_HAND_PERIOD_S and d.hand == 0
    lib.fakehd_step(0.01)
    assert tuple(d.angles_rad) == (0.0, 0.0, 0.0) and d.hand_t_s == 0.0      # off: the arm rests
    d.hand_period_s[:] = (0.5, 0.3, 0.2)
    d.hand = 1
    seen = set()
    for k in range(1, 40):
        lib.fakehd_step(0.01)
        t, q = d.hand_t_s, tuple(d.angles_rad)
        assert t == pytest.approx(0.01 * k, abs=1e-12)
        want = tuple(c + a * math.sin(2 * math.pi * t / p) for c, a, p in
                     zip(fakehd.DEFAULT_HAND_CENTER_RAD, fakehd.DEFAULT_HAND_AMPLITUDE_RAD, d.hand_period_s))
        assert jm.to_paper(q) == pytest.approx(want, abs=1e-12)
        # its velocity, the derivative of the same sweep through the same map
        v = tuple(a * 2 * math.pi / p * math.cos(2 * math.pi * t / p) for a, p in
                  zip(fakehd.DEFAULT_HAND_AMPLITUDE_RAD, d.hand_period_s))
        qd = d.velocity_rad_s
        assert (qd[0], -qd[1], -(qd[2] + qd[1])) == pytest.approx(v, abs=1e-12)
        seen.add(q)
    assert len(seen) == 39
    lib.hdEnable(hd.HD_FORCE_OUTPUT)                    # the bridge's first torque: the hand lets go
    t, q, qd = d.hand_t_s, tuple(d.angles_rad), tuple(d.velocity_rad_s)
    lib.fakehd_step(0.001)
    assert d.hand_t_s == t
    decay = 1.0 - 0.001 * 5e-3 / 1e-3                  # the fake's damping over its inertia, no torque
    assert tuple(d.velocity_rad_s) == pytest.approx([v * decay for v in qd], abs=1e-12)
    assert tuple(d.angles_rad) == pytest.approx([a + 0.001 * v * decay for a, v in zip(q, qd)], abs=1e-12)
    assert hd.drain_errors(lib) == []


def test_the_environment_sets_the_hand_and_the_true_map_over_the_control_file(fake_hd_lib, tmp_path, monkeypatch):
    settings = {"FAKEHD_HAND": "sweep", "FAKEHD_HAND_CENTER_RAD": "0.1, 0.2,0.3", "FAKEHD_HAND_AMPLITUDE_RAD": "0.4,0.5,0.6",
                "FAKEHD_HAND_PERIOD_S": "7,8,9", "FAKEHD_TRUE_SIGN": "1,-1,-1", "FAKEHD_TRUE_OFFSET_RAD": "0.01,-0.02,0.03",
                "FAKEHD_TRUE_ELBOW": "relative", "FAKEHD_FRAME_OFFSET_MM": "1.5,-2,3e1"}
    for k, v in {"FAKEHD_CONTROL": str(tmp_path / "c"), **settings}.items():
        monkeypatch.setenv(k, v)
    ctl = Control(tmp_path / "c")
    lib = hd.load(str(shutil.copy(fake_hd_lib, tmp_path / "libHD.so")))
    try:
        assert lib.hdInitDevice(hd.HD_DEFAULT_DEVICE) == 0
        for i in (0, 1):                                # every device
            d = ctl.dev(i)
            assert d.hand == 1 and tuple(d.hand_center_rad) == (0.1, 0.2, 0.3)
            assert tuple(d.hand_amplitude_rad) == (0.4, 0.5, 0.6) and tuple(d.hand_period_s) == (7.0, 8.0, 9.0)
            assert tuple(d.true_sign) == (1, -1, -1) and tuple(d.true_offset_rad) == (0.01, -0.02, 0.03)
            assert d.true_elbow_relative == 1 and tuple(d.frame_offset_mm) == (1.5, -2.0, 30.0)
        assert ctl.dev(0).name == b"Default Device"      # the rest as the file had it
    finally:
        lib.hdStopScheduler()
        ctl.close()
