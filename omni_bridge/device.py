"""One Omni behind the shared device side's hardware seam (omni_hil.protocol.device_side.Hardware).

Every method runs on the HD servo thread, inside the device's frame (hdBeginFrame …
hdEndFrame), except ``open`` and ``close``. The HD library works in its own convention;
this class turns its angles into counts in the paper's frame and the protocol's torques
(N·m, paper frame) into HD joint torques (mN·m), clamped to the device's limits."""

from __future__ import annotations

import ctypes
import math

from omni_hil.protocol import wire
from omni_hil.protocol.device_side import Reading

from . import hd
from .joint_map import JointMap
from omni_hil.types import Vec3, ZERO3


# HD error codes → the protocol's fault bits. Anything else is fatal (FATAL_ERRORS) or,
# if unknown, reported as a device fault.
FAULT_OF_ERROR = {
    hd.HD_EXCEEDED_MAX_FORCE: wire.FAULT_MAX_FORCE,
    hd.HD_EXCEEDED_MAX_FORCE_IMPULSE: wire.FAULT_MAX_FORCE,
    hd.HD_EXCEEDED_MAX_VELOCITY: wire.FAULT_MAX_VELOCITY,
    hd.HD_WARM_MOTORS: wire.FAULT_MOTOR_TEMP,
    hd.HD_FORCE_ERROR: wire.FAULT_COMM,
    hd.HD_DEVICE_FAULT: wire.FAULT_COMM,
    hd.HD_COMM_ERROR: wire.FAULT_COMM,
    hd.HD_COMM_CONFIG_ERROR: wire.FAULT_COMM,
}
# The scheduler or the bridge itself is broken: zero torque, report, exit non-zero.
FATAL_ERRORS = {hd.HD_TIMER_ERROR, hd.HD_SCHEDULER_FULL, hd.HD_INVALID_PRIORITY, hd.HD_ILLEGAL_BEGIN,
                hd.HD_ILLEGAL_END, hd.HD_FRAME_ERROR, hd.HD_INVALID_ENUM, hd.HD_INVALID_VALUE,
                hd.HD_INVALID_OPERATION, hd.HD_INVALID_INPUT_TYPE, hd.HD_BAD_HANDLE, hd.HD_INVALID_LICENSE}


class DeviceOpenError(RuntimeError):
    """hdInitDevice (or what follows it) failed; str() says what to check."""


class OmniDevice:
    def __init__(self, lib: ctypes.CDLL, device_id: str, hd_name: str | None, jmap: JointMap,
                 counts_per_rev: int, limit_nm: Vec3, calibration_styles: list[str]):
        self.lib = lib
        self.device_id = device_id
        self.hd_name = hd_name
        self.jmap = jmap
        self.counts_per_rad = counts_per_rev / (2.0 * math.pi)
        self.limit_mnm = tuple(1000.0 * v for v in limit_nm)
        self.styles = [hd.CALIBRATION_STYLES[s] for s in calibration_styles]
        self.handle = hd.HD_INVALID_HANDLE
        self.style = 0
        self.model = ""
        self._q = (hd.HDdouble * 3)()
        self._buttons = hd.HDint(0)
        self._torque = (hd.HDdouble * 3)()
        self.q_hd: Vec3 = ZERO3
        self.theta: Vec3 = ZERO3
        self.calibration = hd.HD_CALIBRATION_OK
        self.errors: list[str] = []        # HD errors seen, as text (bounded)

    # ------------------------------------------------------------ lifecycle
    def open(self, force: bool) -> None:
        """hdInitDevice by name, the calibration style, force output (unless ``force`` is off:
        --check-pose). Called before the scheduler starts."""
        lib = self.lib
        name = None if self.hd_name is None else self.hd_name.encode("utf-8")
        h = lib.hdInitDevice(name)
        errs = hd.drain_errors(lib)
        if h == hd.HD_INVALID_HANDLE or errs:
            what = "; ".join(hd.error_text(lib, e) for e in errs) or "invalid handle"
            raise DeviceOpenError(
                f"hdInitDevice({self.hd_name or 'HD_DEFAULT_DEVICE'!r}) failed: {what}. Check the device name "
                "(the vendor's setup tool lists it), that the driver is installed for this OS release, that this "
                "user may open the device node, and that the device is connected and powered")
        self.handle = h
        lib.hdMakeCurrentDevice(h)
        model = lib.hdGetString(hd.HD_DEVICE_MODEL_TYPE)
        self.model = (model or b"").decode("utf-8", "replace")
        supported = hd.HDint(0)
        lib.hdGetIntegerv(hd.HD_CALIBRATION_STYLE, ctypes.byref(supported))
        self.style = next((s for s in self.styles if supported.value & s), 0)
        if force:
            lib.hdEnable(hd.HD_FORCE_OUTPUT)
        errs = hd.drain_errors(lib)
        if errs:
            raise DeviceOpenError(f"{self.device_id}: setting up the device failed: "
                                  + "; ".join(hd.error_text(lib, e) for e in errs))

    def close(self) -> None:
        """Force output off and the device disabled (after the scheduler stopped)."""
        if self.handle == hd.HD_INVALID_HANDLE:
            return
        self.lib.hdMakeCurrentDevice(self.handle)
        self.lib.hdDisable(hd.HD_FORCE_OUTPUT)
        self.lib.hdDisableDevice(self.handle)
        self.handle = hd.HD_INVALID_HANDLE

    # ------------------------------------------------------------ servo tick
    def begin(self) -> int:
        """Open this tick's frame, read joints and buttons, check calibration. Returns the
        fault bits of the calibration state (a condition, noted every tick)."""
        lib, h = self.lib, self.handle
        lib.hdMakeCurrentDevice(h)
        lib.hdBeginFrame(h)
        lib.hdGetDoublev(hd.HD_CURRENT_JOINT_ANGLES, self._q)
        lib.hdGetIntegerv(hd.HD_CURRENT_BUTTONS, ctypes.byref(self._buttons))
        q = self._q
        self.q_hd = (q[0], q[1], q[2])
        self.theta = self.jmap.to_paper(self.q_hd)
        cal = self.calibration = lib.hdCheckCalibration()
        if cal == hd.HD_CALIBRATION_OK:
            return 0
        if cal == hd.HD_CALIBRATION_NEEDS_UPDATE and self.style:
            lib.hdUpdateCalibration(self.style)
        return wire.FAULT_CALIBRATION       # no torque until calibrated (the stylus in its inkwell)

    def end(self) -> None:
        self.lib.hdEndFrame(self.handle)

    def read(self) -> Reading:
        """This tick's joints as counts in the paper's frame. The device time is the bridge's
        (seq × period), so the reading carries 0 here and the bridge sets it."""
        k, th = self.counts_per_rad, self.theta
        return Reading(0, (math.floor(th[0] * k + 0.5), math.floor(th[1] * k + 0.5), math.floor(th[2] * k + 0.5)),
                       self._buttons.value & 0xFFFF_FFFF, 0)

    def apply_torque(self, torque_nm: Vec3) -> Vec3:
        """Set the joint torque (HD_CURRENT_JOINT_TORQUE, mN·m), clamped to the device's
        limits in its own frame. Returns the applied torque in the paper's frame."""
        t = self.jmap.torque_to_hd(torque_nm)
        lim = self.limit_mnm
        out = self._torque
        clamped = False
        for i in range(3):
            v = t[i] * 1000.0
            if not math.isfinite(v):
                v, clamped = 0.0, True
            elif v > lim[i]:
                v, clamped = lim[i], True
            elif v < -lim[i]:
                v, clamped = -lim[i], True
            out[i] = v
        self.lib.hdSetDoublev(hd.HD_CURRENT_JOINT_TORQUE, out)
        if not clamped:
            return torque_nm
        return self.jmap.torque_to_paper((out[0] * 1e-3, out[1] * 1e-3, out[2] * 1e-3))


def classify(errors: list[hd.HDErrorInfo]) -> tuple[int, bool]:
    """(fault bits, fatal) of a batch of HD errors."""
    bits, fatal = 0, False
    for e in errors:
        code = e.errorCode
        if code in FATAL_ERRORS:
            fatal = True
            bits |= wire.FAULT_COMM
        else:
            bits |= FAULT_OF_ERROR.get(code, wire.FAULT_COMM)
    return bits, fatal
