"""The OpenHaptics HD library over ctypes: every function omni-bridge calls is declared
here, once, with its exact argument and return types (HD/hdDefines.h, hdDevice.h,
hdScheduler.h of OpenHaptics 3.x on Linux x86-64), so that no call site can truncate a
handle or misread a struct. Nothing here decides anything.

Linux only: the servo tick (servo.c) uses POSIX clocks, Linux thread scheduling and GCC
atomics, and is built and tested there alone; ``load`` refuses another platform."""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from pathlib import Path

# ------------------------------------------------------------------------- types
HHD = ctypes.c_uint
HDuint = ctypes.c_uint
HDenum = ctypes.c_uint
HDerror = ctypes.c_uint
HDCallbackCode = ctypes.c_uint
HDboolean = ctypes.c_ubyte
HDushort = ctypes.c_ushort
HDulong = ctypes.c_ulong
HDSchedulerHandle = ctypes.c_ulong     # unsigned long: 8 bytes on Linux x86-64
HDlong = ctypes.c_long
HDint = ctypes.c_int
HDdouble = ctypes.c_double
HDstring = ctypes.c_char_p


class HDErrorInfo(ctypes.Structure):
    """Returned by value from hdGetError."""
    _fields_ = [("errorCode", HDerror), ("internalErrorCode", ctypes.c_int), ("hHD", HHD)]


# The servo callback: HDCallbackCode (*)(void *userData). CFUNCTYPE: the C calling
# convention of Linux x86-64 (load() refuses a 32-bit Python and other platforms). The
# bridge passes the C tick (servo.c) through it.
CALLBACK = ctypes.CFUNCTYPE(HDCallbackCode, ctypes.c_void_p)

# --------------------------------------------------------------------- constants
HD_DEFAULT_DEVICE = None
HD_INVALID_HANDLE = 0xFFFFFFFF
HD_CALLBACK_DONE = 0
HD_CALLBACK_CONTINUE = 1
HD_MAX_SCHEDULER_PRIORITY = 0xFFFF
HD_DEFAULT_SCHEDULER_PRIORITY = 0x7FFF

HD_SUCCESS = 0x0000
HD_INVALID_ENUM = 0x0100
HD_INVALID_VALUE = 0x0101
HD_INVALID_OPERATION = 0x0102
HD_INVALID_INPUT_TYPE = 0x0103
HD_BAD_HANDLE = 0x0104
HD_WARM_MOTORS = 0x0200
HD_EXCEEDED_MAX_FORCE = 0x0201
HD_EXCEEDED_MAX_FORCE_IMPULSE = 0x0202
HD_EXCEEDED_MAX_VELOCITY = 0x0203
HD_FORCE_ERROR = 0x0204
HD_DEVICE_FAULT = 0x0300
HD_DEVICE_ALREADY_INITIATED = 0x0301
HD_COMM_ERROR = 0x0302
HD_COMM_CONFIG_ERROR = 0x0303
HD_TIMER_ERROR = 0x0304
HD_ILLEGAL_BEGIN = 0x0400
HD_ILLEGAL_END = 0x0401
HD_FRAME_ERROR = 0x0402
HD_INVALID_PRIORITY = 0x0500
HD_SCHEDULER_FULL = 0x0501
HD_INVALID_LICENSE = 0x0600

HD_CURRENT_BUTTONS = 0x2000
HD_CURRENT_POSITION = 0x2050          # mm, the device's own forward kinematics
HD_CURRENT_JOINT_ANGLES = 0x2100
HD_DEVICE_MODEL_TYPE = 0x2501
HD_NOMINAL_MAX_FORCE = 0x2603         # N at the tip, peak
HD_NOMINAL_MAX_CONTINUOUS_FORCE = 0x2604   # N at the tip, continuous
HD_MOTOR_TEMPERATURE = 0x2605         # normalised 0..1 per motor (up to 6 doubles)
HD_DEVICE_SERIAL_NUMBER = 0x2504
HD_CALIBRATION_STYLE = 0x2555
HD_CURRENT_JOINT_TORQUE = 0x2703      # mN·m, base joints
HD_FORCE_OUTPUT = 0x4000

HD_CALIBRATION_OK = 0x5000
HD_CALIBRATION_NEEDS_UPDATE = 0x5001
HD_CALIBRATION_NEEDS_MANUAL_INPUT = 0x5002
HD_CALIBRATION_ENCODER_RESET = 1
HD_CALIBRATION_AUTO = 2
HD_CALIBRATION_INKWELL = 4
CALIBRATION_STYLES = {"auto": HD_CALIBRATION_AUTO, "inkwell": HD_CALIBRATION_INKWELL,
                      "encoder_reset": HD_CALIBRATION_ENCODER_RESET}

_D3 = ctypes.POINTER(HDdouble)
_VOID = None

# name: (restype, argtypes). The whole subset the bridge uses; nothing is called undeclared.
SIGNATURES: dict[str, tuple[object, list]] = {
    "hdInitDevice": (HHD, [HDstring]),
    "hdDisableDevice": (_VOID, [HHD]),
    "hdMakeCurrentDevice": (_VOID, [HHD]),
    "hdBeginFrame": (_VOID, [HHD]),
    "hdEndFrame": (_VOID, [HHD]),
    "hdGetError": (HDErrorInfo, []),
    "hdGetErrorString": (HDstring, [HDerror]),
    "hdEnable": (_VOID, [HDenum]),
    "hdDisable": (_VOID, [HDenum]),
    "hdIsEnabled": (HDboolean, [HDenum]),
    "hdGetDoublev": (_VOID, [HDenum, _D3]),
    "hdGetIntegerv": (_VOID, [HDenum, ctypes.POINTER(HDint)]),
    "hdSetDoublev": (_VOID, [HDenum, _D3]),
    "hdGetString": (HDstring, [HDenum]),
    "hdCheckCalibration": (HDenum, []),
    "hdUpdateCalibration": (_VOID, [HDenum]),
    "hdStartScheduler": (_VOID, []),
    "hdStopScheduler": (_VOID, []),
    "hdSetSchedulerRate": (_VOID, [HDulong]),
    "hdScheduleAsynchronous": (HDSchedulerHandle, [CALLBACK, ctypes.c_void_p, HDushort]),
    "hdUnschedule": (_VOID, [HDSchedulerHandle]),
}


class HDLibraryError(RuntimeError):
    """The HD library could not be loaded, or lacks a function the bridge needs."""


def default_library_name() -> str:
    return "libHD.so"


def load(path: str | None = None) -> ctypes.CDLL:
    """The HD library with every symbol of SIGNATURES declared. ``path`` from
    ``bridge.library``; None finds it by name (the loader's search path, then
    ctypes.util.find_library("HD"))."""
    if not sys.platform.startswith("linux"):
        raise HDLibraryError(f"omni-bridge runs on Linux only, not {sys.platform}: its servo tick (omni_bridge/servo.c) "
                             "uses POSIX clocks, Linux thread scheduling and GCC atomics, and nothing else is built "
                             "or tested")
    if ctypes.sizeof(ctypes.c_void_p) != 8:
        # the handle sizes differ on 32-bit builds: nothing here is declared or tested for that
        raise HDLibraryError("omni-bridge needs a 64-bit Python (the HD declarations are for 64-bit builds only)")
    candidates = [path] if path else [default_library_name(), ctypes.util.find_library("HD")]
    errors = []
    lib = None
    for c in candidates:
        if not c:
            continue
        try:
            lib = ctypes.CDLL(str(Path(c)) if path else c)   # CDLL releases the GIL in each call
            break
        except OSError as exc:
            errors.append(f"{c}: {exc}")
    if lib is None:
        raise HDLibraryError("cannot load the OpenHaptics HD library (" + "; ".join(errors or ["not found"]) +
                             "): install OpenHaptics and the device driver, or set bridge.library")
    for name, (restype, argtypes) in SIGNATURES.items():
        try:
            fn = getattr(lib, name)
        except AttributeError:
            raise HDLibraryError(f"{candidates[0]}: has no {name}: not an OpenHaptics HD library") from None
        fn.restype = restype
        fn.argtypes = argtypes
    if is_fake(lib):     # never taken for a unit: a fake left in bridge.library or on the loader's path
        print(f"omni-bridge: {getattr(lib, '_name', path)} is the project's FAKE HD library (omni_bridge/fakehd.c): "
              "no device is served", file=sys.stderr)
    return lib


def is_fake(lib: ctypes.CDLL) -> bool:
    """The project's fake HD library (omni_bridge/fakehd.c), by a symbol only it exports."""
    return hasattr(lib, "fakehd_control_size")


def drain_errors(lib: ctypes.CDLL) -> list[HDErrorInfo]:
    """Every queued error, most recent first (hdGetError until HD_SUCCESS)."""
    out = []
    for _ in range(64):          # the queue is bounded; never loop forever on a broken library
        e = lib.hdGetError()
        if e.errorCode == HD_SUCCESS:
            break
        out.append(e)
    return out


def error_text(lib: ctypes.CDLL, e: HDErrorInfo) -> str:
    s = lib.hdGetErrorString(e.errorCode)
    return f"HD error 0x{e.errorCode:04x} ({(s or b'').decode('ascii', 'replace')}, internal {e.internalErrorCode})"
