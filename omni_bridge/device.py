"""One Omni: opening it (hdInitDevice, its model, its rated forces, what it can report,
calibration, force output), closing it, and what the servo tick needs of it (the joint
map as matrices, the clamp in the device's frame). The tick itself is C (servo.c): it
reads the joints, position and temperatures, checks calibration and force output, and
applies the torque the bridge hands it, on the HD scheduler's thread. The HD library works
in its own convention; joint angles map to the paper's frame and the protocol's torques
(N·m, paper frame) to HD joint torques (mN·m) through the dual map."""

from __future__ import annotations

import ctypes
import math
from typing import Callable, NamedTuple

import numpy as np

from omni_hil.protocol import wire

from . import hd
from .joint_map import JointMap
from omni_hil.types import Vec3


# HD error codes → the protocol's fault bits. Anything else is fatal (FATAL_ERRORS) or,
# if unknown, reported as a device fault.
FAULT_OF_ERROR = {
    hd.HD_EXCEEDED_MAX_FORCE: wire.FAULT_MAX_FORCE,
    hd.HD_EXCEEDED_MAX_FORCE_IMPULSE: wire.FAULT_MAX_FORCE,
    hd.HD_EXCEEDED_MAX_VELOCITY: wire.FAULT_MAX_VELOCITY,
    hd.HD_WARM_MOTORS: wire.FAULT_MOTOR_TEMP,
    hd.HD_FORCE_ERROR: wire.FAULT_COMM,
    hd.HD_DEVICE_FAULT: wire.FAULT_COMM,
}
# The end of the servo loop, as the vendor's examples treat them: the link to the device
# is lost (the user likely unplugged it: a re-plugged unit needs a new hdInitDevice), or
# the scheduler or the bridge itself is broken. Zero torque, publish the fault, exit 1;
# systemd restarts the bridge.
FATAL_ERRORS = {hd.HD_COMM_ERROR, hd.HD_COMM_CONFIG_ERROR, hd.HD_TIMER_ERROR, hd.HD_SCHEDULER_FULL,
                hd.HD_INVALID_PRIORITY, hd.HD_ILLEGAL_BEGIN, hd.HD_ILLEGAL_END, hd.HD_FRAME_ERROR,
                hd.HD_INVALID_ENUM, hd.HD_INVALID_VALUE, hd.HD_INVALID_OPERATION, hd.HD_INVALID_INPUT_TYPE,
                hd.HD_BAD_HANDLE, hd.HD_INVALID_LICENSE}
# The errors that end the servo loop whatever call raised them, as the vendor's
# hduIsSchedulerError has them: fatal even from hdUpdateCalibration, whose other errors (a
# harmless HD_INVALID_* of the call) are recorded, never fatal (servo.c).
LOOP_END_ERRORS = {hd.HD_COMM_ERROR, hd.HD_COMM_CONFIG_ERROR, hd.HD_TIMER_ERROR, hd.HD_INVALID_PRIORITY,
                   hd.HD_SCHEDULER_FULL}


class DeviceOpenError(RuntimeError):
    """hdInitDevice (or what follows it) failed; str() says what to check."""


class Rating(NamedTuple):
    """The unit's nominal tip forces (HD_NOMINAL_MAX_FORCE, ..._CONTINUOUS_FORCE) [N]; 0 where
    the library does not say."""

    peak_n: float
    continuous_n: float


# What the operator is asked before an encoder reset (omni-bridge --calibrate), and told
# when a unit needs one: the encoders are zeroed wherever the arm is, and nothing the bridge
# checks later can see an offset that leaves (HD_CURRENT_POSITION comes from the same
# encoders), so it is done only at start, with the arm held at the unit's reset pose.
RESET_POSE = ("the unit's reset pose, as its manual gives it (the vendor's calibration example: the links "
              "orthogonal), held still")


class OmniDevice:
    def __init__(self, lib: ctypes.CDLL, device_id: str, hd_name: str | None, jmap: JointMap,
                 counts_per_rev: int, calibration_styles: list[str], calibrate_command: str = "omni-bridge --calibrate"):
        self.lib = lib
        self.device_id = device_id
        self.hd_name = hd_name
        self.jmap = jmap
        self.counts_per_rad = counts_per_rev / (2.0 * math.pi)
        self.styles = [hd.CALIBRATION_STYLES[s] for s in calibration_styles]
        self.calibrate_command = calibrate_command    # what to run for an encoder reset (in messages)
        self.handle = hd.HD_INVALID_HANDLE
        self.style = 0                         # the style the tick may update with: auto or inkwell, never a reset
        self.offers_encoder_reset = False      # the unit offers it and bridge.calibration_styles allows it
        self.encoder_reset_done = False
        self.model = ""
        self.rating = Rating(0.0, 0.0)
        self.reports_temperature = False
        self.errors: list[str] = []        # HD errors seen, as text (bounded)

    # ------------------------------------------------------------ lifecycle
    def open(self, force: bool, confirm_reset: Callable[["OmniDevice"], bool] | None = None) -> None:
        """hdInitDevice by name, the model and its rated forces, whether it reports motor
        temperatures, the calibration style, force output (unless ``force`` is off:
        --check-pose, --fit-joint-map). Called before the scheduler starts.

        Calibration: the tick updates it with the first of bridge.calibration_styles the unit
        offers among auto and inkwell, never with an encoder reset. An encoder reset is done
        here only, before the servo loop, and only with ``confirm_reset`` (omni-bridge
        --calibrate): it is called first and must return True (the operator confirmed the
        pose). A unit that needs calibrating and offers only an encoder reset is refused
        without it, with the command to run."""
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
        self.rating = Rating(self._get_double(hd.HD_NOMINAL_MAX_FORCE), self._get_double(hd.HD_NOMINAL_MAX_CONTINUOUS_FORCE))
        temps = (hd.HDdouble * 8)()
        lib.hdGetDoublev(hd.HD_MOTOR_TEMPERATURE, temps)
        self.reports_temperature = not hd.drain_errors(lib)     # a library without it: not read each tick
        supported = hd.HDint(0)
        lib.hdGetIntegerv(hd.HD_CALIBRATION_STYLE, ctypes.byref(supported))
        reset = hd.HD_CALIBRATION_ENCODER_RESET
        self.style = next((s for s in self.styles if s != reset and supported.value & s), 0)
        self.offers_encoder_reset = reset in self.styles and bool(supported.value & reset)
        calibration = lib.hdCheckCalibration()
        if confirm_reset is not None and self.offers_encoder_reset:
            self._encoder_reset(confirm_reset)
        elif calibration != hd.HD_CALIBRATION_OK and self.style == 0 and self.offers_encoder_reset:
            raise DeviceOpenError(
                f"{self.device_id}: the unit is not calibrated (hdCheckCalibration 0x{calibration:04x}) and offers "
                "only an encoder reset, which the bridge never does while it serves: with the arm at "
                f"{RESET_POSE}, run `{self.calibrate_command}`")
        if force:
            lib.hdEnable(hd.HD_FORCE_OUTPUT)
        errs = hd.drain_errors(lib)
        if errs:
            raise DeviceOpenError(f"{self.device_id}: setting up the device failed: "
                                  + "; ".join(hd.error_text(lib, e) for e in errs))

    def _encoder_reset(self, confirm: Callable[["OmniDevice"], bool]) -> None:
        """The encoder reset of omni-bridge --calibrate, once the operator confirmed the pose."""
        lib = self.lib
        if not confirm(self):
            raise DeviceOpenError(f"{self.device_id}: the encoder reset was not confirmed: nothing was reset")
        lib.hdUpdateCalibration(hd.HD_CALIBRATION_ENCODER_RESET)
        errs = hd.drain_errors(lib)
        calibration = lib.hdCheckCalibration()
        if errs or calibration != hd.HD_CALIBRATION_OK:
            what = "; ".join(hd.error_text(lib, e) for e in errs) or f"hdCheckCalibration 0x{calibration:04x} after it"
            raise DeviceOpenError(f"{self.device_id}: the encoder reset failed: {what}")
        self.encoder_reset_done = True

    def _get_double(self, what: int) -> float:
        out = (hd.HDdouble * 8)()
        self.lib.hdGetDoublev(what, out)
        return 0.0 if hd.drain_errors(self.lib) or not math.isfinite(out[0]) or out[0] < 0 else float(out[0])

    def close(self, disable: str = "auto") -> None:
        """Force output off, and hdDisableDevice unless ``disable`` says not to ("auto": not on
        a FireWire model, where public drivers report it crashes). After the scheduler stopped."""
        if self.handle == hd.HD_INVALID_HANDLE:
            return
        self.lib.hdMakeCurrentDevice(self.handle)
        self.lib.hdDisable(hd.HD_FORCE_OUTPUT)
        if disable == "always" or (disable == "auto" and "omni" not in self.model.lower()):
            self.lib.hdDisableDevice(self.handle)
        self.handle = hd.HD_INVALID_HANDLE

    # ------------------------------------------------------------ what the tick needs
    def torque_matrices(self) -> tuple[list[list[float]], list[list[float]]]:
        """τ_hd [mN·m] = A τ [N·m] (1000 Lᵀ, the dual joint map), and A⁻¹."""
        lt = 1000.0 * np.array(self.jmap.matrix(), dtype=float).T
        return lt.tolist(), np.linalg.inv(lt).tolist()

    def counts(self, theta: Vec3) -> tuple[int, int, int]:
        """Joint angles in the paper's frame as encoder counts (round half up)."""
        k = self.counts_per_rad
        return (math.floor(theta[0] * k + 0.5), math.floor(theta[1] * k + 0.5), math.floor(theta[2] * k + 0.5))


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
