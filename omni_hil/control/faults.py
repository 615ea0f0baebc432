"""The reasons a fault latches, by name: what safety and the control step trip on, what the
daemon faults on, and the device's own fault bits (``DeviceFault``).

Each is a ``str`` whose value is the name used everywhere (the wire's status, status JSON,
summary.json, /omni/io decision texts, /omni/log, exit reports): ``str()``, f-strings,
``json`` and ``orjson`` all give the bare name, and a reason equals its name, on every
Python the project supports (``types.Named``). A
control law reports its own reason as a plain string (``laws.base.LawOutput.fault``)."""

from __future__ import annotations

from typing import Union

from omni_hil.types import Named


class Fault(Named):
    # safety's trips (safety.apply)
    NON_FINITE_TORQUE = "non_finite_torque"
    JOINT_VELOCITY = "joint_velocity"
    WORKSPACE = "workspace"
    # upstream of safety: the device's clock (cycle.ControlStep), the law
    NON_MONOTONIC_DEVICE_TIME = "non_monotonic_device_time"
    DEVICE_TIME_JUMP = "device_time_jump"
    SINGULAR_JACOBIAN = "singular_jacobian"
    # the daemon's: timing (daemon.deadlines), input order, the recorder
    STALE_INPUT = "stale_input"
    STALLS = "stalls"
    STALL_NOT_RECOVERED = "stall_not_recovered"
    DEADLINE_MISSES = "deadline_misses"
    DEVICE_WATCHDOG = "device_watchdog"
    OUT_OF_ORDER_SAMPLES = "out_of_order_samples"
    RECORDING_FAILED = "recording_failed"


class DeviceFault(str):
    """The device reported fault bits (wire.StateMsg.faults): ``device_fault_0x{bits:x}``,
    the one place that name is made, with the bits kept."""

    bits: int

    def __new__(cls, bits: int) -> "DeviceFault":
        self = super().__new__(cls, f"device_fault_0x{bits:x}")
        self.bits = bits
        return self

    def __reduce__(self):            # pickled (the recorder's pipe) by its bits, not its text
        return DeviceFault, (self.bits,)


# Any latched fault's reason: ours, the device's, or a control law's own (a plain string).
Reason = Union[Fault, DeviceFault, str]
