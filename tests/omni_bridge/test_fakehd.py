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
        assert list(d.true_sign) == [-1, 1, 1] and (d.l1_m, d.l2_m, d.ly_m, d.lz_m) == (0.133, 0.133, 0.023, 0.168)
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
