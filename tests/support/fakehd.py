"""The test side of the fake HD library (omni_bridge/fakehd.c): its control file mapped as
a ctypes structure (the same layout as struct fake_control). omni_bridge.fakelib builds
the library (the fake_hd_lib fixture of tests/omni_bridge/conftest.py)."""

from __future__ import annotations

import ctypes
import mmap
import time
from pathlib import Path


MAGIC = 0x44484B46
MAX_DEV, LOG, NTEMP = 2, 8192, 6

HD_CALIBRATION_OK, HD_CALIBRATION_NEEDS_UPDATE, HD_CALIBRATION_NEEDS_MANUAL_INPUT = 0x5000, 0x5001, 0x5002
HD_CALIBRATION_ENCODER_RESET, HD_CALIBRATION_AUTO, HD_CALIBRATION_INKWELL = 1, 2, 4
DEFAULT_CALIBRATION_STYLES = HD_CALIBRATION_INKWELL | HD_CALIBRATION_ENCODER_RESET
HD_EXCEEDED_MAX_FORCE, HD_EXCEEDED_MAX_VELOCITY, HD_WARM_MOTORS = 0x201, 0x203, 0x200
HD_COMM_ERROR, HD_COMM_CONFIG_ERROR, HD_TIMER_ERROR = 0x302, 0x303, 0x304
HD_INVALID_VALUE = 0x101
HD_CURRENT_POSITION, HD_DEVICE_MODEL_TYPE = 0x2050, 0x2501
HD_NOMINAL_MAX_FORCE, HD_NOMINAL_MAX_CONTINUOUS_FORCE, HD_MOTOR_TEMPERATURE = 0x2603, 0x2604, 0x2605

# what a fresh control file holds per device (the C side's attach() sets the same): the
# bridge's default joint map and the kinematics' geometry, the Omni's force rating
DEFAULT_TRUE_SIGN = (1, 1, 1)
DEFAULT_GEOMETRY_M = (0.133, 0.133, 0.023, 0.168)          # l1, l2, ly, lz
DEFAULT_NOMINAL_MAX_FORCE_N, DEFAULT_NOMINAL_MAX_CONTINUOUS_FORCE_N = 3.3, 0.88
DEFAULT_TEMPERATURE = 0.2
DEFAULT_MODEL = b"PHANTOM Omni (fake)"
# the hand's sweep in the paper's frame, θ = centre + amplitude sin(2π t / period)
DEFAULT_HAND_CENTER_RAD = (0.0, 0.45, 0.15)
DEFAULT_HAND_AMPLITUDE_RAD = (0.7, 0.4, 0.35)
DEFAULT_HAND_PERIOD_S = (17.0, 11.0, 7.0)


class FakeDev(ctypes.Structure):
    _fields_ = [("angles_rad", ctypes.c_double * 3), ("velocity_rad_s", ctypes.c_double * 3),
                ("torque_mnm", ctypes.c_double * 3), ("max_abs_torque_mnm", ctypes.c_double * 3),
                ("true_offset_rad", ctypes.c_double * 3), ("frame_offset_mm", ctypes.c_double * 3),
                ("l1_m", ctypes.c_double), ("l2_m", ctypes.c_double), ("ly_m", ctypes.c_double),
                ("lz_m", ctypes.c_double), ("nominal_max_force_n", ctypes.c_double),
                ("nominal_max_continuous_force_n", ctypes.c_double), ("temperature", ctypes.c_double * NTEMP),
                ("hand_center_rad", ctypes.c_double * 3), ("hand_amplitude_rad", ctypes.c_double * 3),
                ("hand_period_s", ctypes.c_double * 3), ("hand_t_s", ctypes.c_double),
                ("torque_sets", ctypes.c_uint64), ("nonzero_while_disabled", ctypes.c_uint64),
                ("inject_fired_tick", ctypes.c_uint64),
                ("hold", ctypes.c_int32), ("calibration", ctypes.c_int32), ("inject_error", ctypes.c_int32),
                ("inject_error_check_calibration", ctypes.c_int32), ("inject_error_end_frame", ctypes.c_int32),
                ("buttons", ctypes.c_int32), ("initialized", ctypes.c_int32), ("force_enabled", ctypes.c_int32),
                ("disabled", ctypes.c_int32), ("calibration_updates", ctypes.c_int32),
                ("true_sign", ctypes.c_int32 * 3), ("true_elbow_relative", ctypes.c_int32),
                ("force_off_next", ctypes.c_int32), ("calibration_error", ctypes.c_int32),
                ("hand", ctypes.c_int32), ("calibration_update_sticks", ctypes.c_int32),
                ("calibration_styles", ctypes.c_int32), ("encoder_resets", ctypes.c_int32),
                ("encoder_resets_running", ctypes.c_int32), ("spare", ctypes.c_int32),
                ("name", ctypes.c_char * 32), ("model", ctypes.c_char * 32)]


class FakeLog(ctypes.Structure):
    _fields_ = [("tick", ctypes.c_uint64), ("dev", ctypes.c_int32), ("force_enabled", ctypes.c_int32),
                ("torque_mnm", ctypes.c_double * 3), ("t_s", ctypes.c_double)]


class FakeControl(ctypes.Structure):
    _fields_ = [("magic", ctypes.c_uint32), ("ndev", ctypes.c_int32), ("rate_hz", ctypes.c_double),
                ("ticks", ctypes.c_uint64), ("missed_slots", ctypes.c_uint64),
                ("scheduler_running", ctypes.c_int32), ("scheduled", ctypes.c_int32),
                ("unscheduled", ctypes.c_int32), ("slow_next_ms", ctypes.c_int32), ("fail_init", ctypes.c_int32),
                ("max_priority_seen", ctypes.c_int32), ("stopped", ctypes.c_int32), ("freeze", ctypes.c_int32),
                ("log_n", ctypes.c_uint64), ("dev", FakeDev * MAX_DEV), ("log", FakeLog * LOG)]


class Control:
    """The control file, created with the library's defaults (two devices, calibrated,
    'Default Device' and 'Omni2', each with the true map and geometry, ratings,
    temperatures, model and the hand's sweep above, the hand off), mapped for reading and
    writing."""

    def __init__(self, path: Path):
        self.path = path
        size = ctypes.sizeof(FakeControl)
        with open(path, "wb") as f:
            f.truncate(size)
        self._f = open(path, "r+b")
        self._mm = mmap.mmap(self._f.fileno(), size)
        self.c = FakeControl.from_buffer(self._mm)
        self.c.magic, self.c.ndev, self.c.rate_hz = MAGIC, 2, 1000.0
        for i, name in enumerate((b"Default Device", b"Omni2")):
            d = self.c.dev[i]
            d.calibration = HD_CALIBRATION_OK
            d.calibration_styles = DEFAULT_CALIBRATION_STYLES
            d.name = name
            d.model = DEFAULT_MODEL
            d.true_sign[:] = DEFAULT_TRUE_SIGN
            d.l1_m, d.l2_m, d.ly_m, d.lz_m = DEFAULT_GEOMETRY_M
            d.nominal_max_force_n = DEFAULT_NOMINAL_MAX_FORCE_N
            d.nominal_max_continuous_force_n = DEFAULT_NOMINAL_MAX_CONTINUOUS_FORCE_N
            d.temperature[:] = (DEFAULT_TEMPERATURE,) * NTEMP
            d.hand_center_rad[:] = DEFAULT_HAND_CENTER_RAD
            d.hand_amplitude_rad[:] = DEFAULT_HAND_AMPLITUDE_RAD
            d.hand_period_s[:] = DEFAULT_HAND_PERIOD_S

    def dev(self, i: int = 0) -> FakeDev:
        return self.c.dev[i]

    def set_angles(self, q, i: int = 0, hold: bool = True) -> None:
        d = self.c.dev[i]
        d.hold = 1 if hold else 0
        for k in range(3):
            d.angles_rad[k] = q[k]
            d.velocity_rad_s[k] = 0.0

    def set_true_map(self, sign=DEFAULT_TRUE_SIGN, offset_rad=(0.0, 0.0, 0.0), elbow_relative: bool = False,
                     i: int = 0) -> None:
        """The device's own joint convention, what HD_CURRENT_POSITION is computed through:
        θ = S A q + offset (omni_bridge/joint_map.py's to_paper)."""
        d = self.c.dev[i]
        d.true_sign[:] = tuple(sign)
        d.true_offset_rad[:] = tuple(offset_rad)
        d.true_elbow_relative = 1 if elbow_relative else 0

    def timed_torques(self, since: int = 0, dev: int = 0) -> list[tuple[float, tuple[float, float, float]]]:
        """(monotonic time [s], torque [mN·m]) of every frame of device `dev` that set a joint
        torque since log index `since`: when each took effect."""
        n = self.c.log_n
        return [(e.t_s, tuple(e.torque_mnm)) for e in (self.c.log[k % LOG] for k in range(max(since, n - LOG), n))
                if e.dev == dev]

    def torques(self, since: int = 0, dev: int | None = None) -> list[tuple[int, int, bool, tuple[float, float, float]]]:
        """(log index, device, force enabled, torque [mN·m]) of every frame that set a joint
        torque since log index `since` (the newest LOG of them)."""
        n = self.c.log_n
        out = []
        for k in range(max(since, n - LOG), n):
            e = self.c.log[k % LOG]
            if dev is None or e.dev == dev:
                out.append((k, e.dev, bool(e.force_enabled), tuple(e.torque_mnm)))
        return out

    def wait(self, pred, timeout_s: float = 10.0, what: str = "") -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if pred():
                return
            time.sleep(0.01)
        raise AssertionError(f"fake HD: timed out waiting for {what or pred}")

    def close(self) -> None:
        del self.c
        try:
            self._mm.close()
        except BufferError:      # a failed test's frame still holds a view of it: the GC closes it later
            pass
        self._f.close()
