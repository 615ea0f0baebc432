"""The C servo tick (servo.c) from Python: its shared structure mirrored with ctypes, the
library found beside this module (built at install), and the calls the Python side makes.

The tick runs on the HD scheduler's thread without the GIL. Python hands it the newest
command (``set_command``), clears the fault latch (``clear_faults``), asks for force output
on again after an explicit reset (``reenable_force``), and reads each
device's last reading (``reading``) to publish a state; everything else of the tick is
set once before the scheduler starts."""

from __future__ import annotations

import ctypes
import importlib.machinery
import math
from pathlib import Path
from typing import NamedTuple

from omni_hil.types import Vec3

from . import hd

MAX_DEV = 4
ERRORS = 64
HIST = 2048
TEMPS = 8

_I, _U, _D = ctypes.c_int64, ctypes.c_uint64, ctypes.c_double


class HdApi(ctypes.Structure):
    _fields_ = [(n, ctypes.c_void_p) for n in (
        "make_current", "begin_frame", "end_frame", "get_doublev", "get_integerv", "set_doublev",
        "check_calibration", "update_calibration", "get_error", "is_enabled", "enable")]


API_SYMBOLS = ("hdMakeCurrentDevice", "hdBeginFrame", "hdEndFrame", "hdGetDoublev", "hdGetIntegerv", "hdSetDoublev",
               "hdCheckCalibration", "hdUpdateCalibration", "hdGetError", "hdIsEnabled", "hdEnable")


class Command(ctypes.Structure):
    _fields_ = [("version", _U), ("answers_seq", _I), ("answered_tx_ns", _I), ("enable", _I), ("torque_nm", _D * 3)]


class RawReading(ctypes.Structure):
    _fields_ = [("version", _U), ("tick", _I), ("buttons", _I), ("calibration", _I), ("flags", _I), ("faults", _I),
                ("q_hd", _D * 3), ("position_mm", _D * 3), ("applied_nm", _D * 3), ("temperature", _D * TEMPS)]


class Dev(ctypes.Structure):
    _fields_ = [("handle", _I), ("watchdog_ns", _I), ("base_flags", _I), ("calibration_style", _I),
                ("torque_allowed", _I), ("read_temperature", _I),
                ("to_hd", _D * 9), ("to_paper", _D * 9), ("continuous_mnm", _D * 3), ("peak_mnm", _D * 3),
                ("budget_mnm2s", _D * 3), ("warm_fraction", _D),
                ("faults", _U), ("force_reenable", _U), ("force_reenables", _U), ("watchdog_ticks", _U), ("clamped_ticks", _U), ("budget_limited_ticks", _U),
                ("force_off_ticks", _U), ("i2t_mnm2s", _D * 3), ("held_mnm", _D * 3), ("temperature_peak", _D),
                ("temperature_min", _D * 6), ("temperature_max", _D * 6), ("torque_on_s", _D),
                ("cmd_writer", _U), ("cmd", Command), ("last_cmd", Command), ("reading", RawReading)]


class Error(ctypes.Structure):
    _fields_ = [("code", _I), ("internal", _I), ("handle", _I), ("tick", _I)]


class Shared(ctypes.Structure):
    _fields_ = [("servo_period_ns", _I), ("ticks_per_state", _I), ("ndev", _I), ("force", _I), ("wake_fd", _I),
                ("start_ns", _I), ("last_t0_ns", _I), ("interval_max_ns", _I), ("last_state_seq", _I), ("zero_ticks_left", _I), ("fatal", _I),
                ("rt_priority", _I), ("rt_cpus", _U), ("servo_tid", _I), ("rt_priority_errno", _I), ("rt_cpus_errno", _I),
                ("callbacks", _U), ("overruns", _U), ("states", _U), ("errors_n", _U), ("max_ns", _U),
                ("fatal_codes", _U * 16), ("loop_end_codes", _U * 8), ("fault_map", _U * 32), ("api", HdApi), ("errors", Error * ERRORS), ("hist", _U * HIST),
                ("dev", Dev * MAX_DEV)]


class Reading(NamedTuple):
    """One device's last tick, as the publisher needs it."""

    tick: int
    q_hd: Vec3
    position_mm: Vec3
    applied_nm: Vec3
    buttons: int
    calibration: int
    flags: int
    faults: int
    temperature: tuple[float, ...]


class ServoLibraryError(RuntimeError):
    """The compiled servo tick is missing or does not match this module."""


def library_path() -> Path:
    here = Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        p = here / f"_servo{suffix}"
        if p.is_file():
            return p
    raise ServoLibraryError(f"no compiled servo tick (_servo*.so) in {here}: reinstall omni-hil "
                            "(pip install builds omni_bridge/servo.c; it needs a C compiler)")


def load() -> ctypes.CDLL:
    lib = ctypes.CDLL(str(library_path()))
    lib.servo_sizeof.restype = ctypes.c_size_t
    lib.servo_sizeof.argtypes = []
    if lib.servo_sizeof() != ctypes.sizeof(Shared):
        raise ServoLibraryError(f"servo.c's structure is {lib.servo_sizeof()} bytes, servo.py's {ctypes.sizeof(Shared)}: "
                                "rebuild (pip install) so that they match")
    lib.servo_tick.restype = ctypes.c_uint
    lib.servo_tick.argtypes = [ctypes.c_void_p]
    lib.servo_set_command.restype = None
    lib.servo_set_command.argtypes = [ctypes.POINTER(Dev), _I, _I, _I, _D, _D, _D]
    lib.servo_clear_faults.restype = None
    lib.servo_clear_faults.argtypes = [ctypes.POINTER(Dev)]
    lib.servo_reenable_force.restype = None
    lib.servo_reenable_force.argtypes = [ctypes.POINTER(Dev)]
    lib.servo_get_reading.restype = ctypes.c_int
    lib.servo_get_reading.argtypes = [ctypes.POINTER(Dev), ctypes.POINTER(RawReading)]
    lib.servo_choose.restype = _I
    lib.servo_choose.argtypes = [ctypes.POINTER(Command), _I, _I, _U, _I, ctypes.POINTER(_D)]
    lib.servo_clamp.restype = ctypes.c_int
    lib.servo_clamp.argtypes = [ctypes.POINTER(Dev), ctypes.POINTER(_D), _D, ctypes.POINTER(_D), ctypes.POINTER(_D)]
    # test entry points only (tests/omni_bridge/test_servo.py)
    lib.servo_test_write_commands.restype = _I
    lib.servo_test_write_commands.argtypes = [ctypes.POINTER(Dev), _I, _I, _I, ctypes.POINTER(_I), _I]
    lib.servo_test_read_commands.restype = None
    lib.servo_test_read_commands.argtypes = [ctypes.POINTER(Dev), ctypes.POINTER(_I), ctypes.POINTER(_I)]
    lib.servo_test_write_readings.restype = _I
    lib.servo_test_write_readings.argtypes = [ctypes.POINTER(Dev), ctypes.POINTER(_I)]
    return lib


def _addr(fn) -> int:
    return ctypes.cast(fn, ctypes.c_void_p).value or 0


class Servo:
    """The shared structure and the tick's entry point, for one HD library."""

    def __init__(self, hd_lib: ctypes.CDLL, servo_period_ns: int, ticks_per_state: int, force: bool,
                 fatal_codes: list[int], fault_of_error: dict[int, int], wake_fd: int = -1,
                 loop_end_codes: list[int] = (), rt_priority: int = 0, rt_cpus: list[int] = ()):
        self.lib = load()
        self.shared = Shared()
        s = self.shared
        s.servo_period_ns, s.ticks_per_state, s.force, s.wake_fd = servo_period_ns, ticks_per_state, int(force), wake_fd
        s.last_state_seq, s.zero_ticks_left = -1, -1
        if len(fatal_codes) > 15 or len(fault_of_error) > 15 or len(loop_end_codes) > 7:
            raise ValueError("servo.c holds at most 15 fatal codes, 7 loop-end codes and 15 fault mappings")
        for i, code in enumerate(fatal_codes):
            s.fatal_codes[i] = code
        for i, code in enumerate(loop_end_codes):     # fatal even from a calibration call
            s.loop_end_codes[i] = code
        # the servo thread alone: SCHED_FIFO and its CPUs, from inside its first tick
        s.rt_priority = rt_priority
        s.rt_cpus = sum(1 << c for c in set(rt_cpus))
        for i, (code, bits) in enumerate(fault_of_error.items()):
            s.fault_map[2 * i], s.fault_map[2 * i + 1] = code, bits
        for field, name in zip((f for f, _ in HdApi._fields_), API_SYMBOLS):
            setattr(s.api, field, _addr(getattr(hd_lib, name)))
        # the tick itself, as the HD library will call it: a C function, no Python on that thread
        self.callback = hd.CALLBACK(_addr(self.lib.servo_tick))
        self.user_data = ctypes.c_void_p(ctypes.addressof(s))

    def add_device(self, handle: int, watchdog_ns: int, to_hd: list[list[float]], to_paper: list[list[float]],
                   continuous_mnm: Vec3, peak_mnm: Vec3, budget_mnm2s: Vec3, warm_fraction: float,
                   calibration_style: int, read_temperature: bool) -> int:
        s = self.shared
        i = s.ndev
        if i >= MAX_DEV:
            raise ValueError(f"at most {MAX_DEV} devices per bridge")
        d = s.dev[i]
        d.handle, d.watchdog_ns, d.calibration_style = handle, watchdog_ns, calibration_style
        # no torque until the bridge's position interlock has passed (bridge.PoseInterlock)
        d.torque_allowed, d.read_temperature, d.warm_fraction = 0, int(read_temperature), warm_fraction
        for r in range(3):
            for c in range(3):
                d.to_hd[3 * r + c], d.to_paper[3 * r + c] = to_hd[r][c], to_paper[r][c]
            d.continuous_mnm[r], d.peak_mnm[r], d.budget_mnm2s[r] = continuous_mnm[r], peak_mnm[r], budget_mnm2s[r]
        d.cmd.answers_seq = d.last_cmd.answers_seq = -1
        for k in range(6):
            d.temperature_min[k], d.temperature_max[k] = math.inf, -math.inf
        s.ndev = i + 1
        return i

    def dev(self, i: int) -> Dev:
        return self.shared.dev[i]

    # ------------------------------------------------------------ the calls of the Python side
    def set_command(self, i: int, answers_seq: int, answered_tx_ns: int, enable: bool, torque_nm: Vec3) -> None:
        self.lib.servo_set_command(ctypes.byref(self.shared.dev[i]), answers_seq, answered_tx_ns, int(enable), *torque_nm)

    def clear_faults(self, i: int) -> None:
        self.lib.servo_clear_faults(ctypes.byref(self.shared.dev[i]))

    def reenable_force(self, i: int) -> None:
        """An explicit reset: the device's next frame turns force output on if it is off."""
        self.lib.servo_reenable_force(ctypes.byref(self.shared.dev[i]))

    def reading(self, i: int) -> Reading | None:
        """Device i's last tick, whole: None if the read gave up (the tick stopped in the
        middle of a write: never the fields of two ticks). Each call copies into a buffer of
        its own, so the publisher and the main thread (--check-pose, --fit-joint-map) never
        fill one another's."""
        r = RawReading()
        if not self.lib.servo_get_reading(ctypes.byref(self.shared.dev[i]), ctypes.byref(r)):
            return None
        return Reading(r.tick, tuple(r.q_hd), tuple(r.position_mm), tuple(r.applied_nm), r.buttons & 0xFFFF_FFFF,
                       r.calibration, r.flags, r.faults, tuple(r.temperature[:6]))

    def errors_since(self, n: int) -> tuple[list[Error], int]:
        """The errors recorded since count n (at most the ring's last ERRORS), and the new count."""
        s = self.shared
        total = s.errors_n
        out = [Error.from_buffer_copy(s.errors[k % ERRORS]) for k in range(max(n, total - ERRORS), total)]
        return out, total

    def callback_us(self) -> dict:
        """The tick's duration: count, p50, p99 and max [µs] (1 µs bins; the max exact)."""
        s = self.shared
        hist = list(s.hist)
        n = sum(hist)
        if n == 0:
            return {"count": 0, "p50": math.nan, "p99": math.nan, "max": math.nan}

        def pct(q: float) -> float:
            want, acc = q * n, 0
            for us, c in enumerate(hist):
                acc += c
                if acc >= want:
                    return float(us + 1)
            return float(HIST)

        return {"count": n, "p50": pct(0.5), "p99": pct(0.99), "max": round(s.max_ns / 1000, 1)}

    def measured_rate(self) -> dict:
        """The servo loop as it ran: its mean rate over the run [Hz] and the longest
        interval between two ticks [µs] (what the i²t budget is charged with)."""
        s = self.shared
        n, span_ns = s.callbacks, s.last_t0_ns - s.start_ns
        rate = round((n - 1) / (span_ns * 1e-9), 2) if n > 1 and span_ns > 0 else None
        return {"rate_hz": rate, "interval_max_us": round(s.interval_max_ns / 1000, 1)}
