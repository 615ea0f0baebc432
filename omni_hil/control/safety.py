"""The one home of safety: every torque leaves the controller as a ``Command`` made here.

``apply`` turns the law's raw torque into the command, last, in this order:
1. a latched fault gives zero torque (FAULT is latched until an explicit reset);
2. trips latch a fault: an upstream fault (singular Ĵ, bad device time, ...), a non-finite
   torque, an estimated joint speed above ``max_joint_velocity_rad_s``, the tip outside
   the workspace box;
3. the slew limit: |τ_k − τ_{k−1}| ≤ slew_limit · dt per joint;
4. saturation to ±torque_limit per joint.
A fault cuts the torque to zero at once (a slew limit would keep pushing).

The daemon sends ``ZERO`` when the controller is not running; the wire encoder takes
nothing but a ``Command``, and only this module builds them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from omni_hil.config import SafetyConfig
from omni_hil.control.faults import Fault, Reason
from omni_hil.types import Vec3, ZERO3


class Command(NamedTuple):
    """A torque that is safe to send. Build it only in this module."""

    torque_nm: Vec3
    enable: bool


ZERO = Command(ZERO3, False)


class SafetyState(NamedTuple):
    fault: Reason | None = None  # latched: zero torque until reset
    fault_cycle: int = -1
    last_nm: Vec3 = ZERO3        # the previous command, for the slew limit


class SafetyOutput(NamedTuple):
    command: Command
    limited: tuple[bool, bool, bool]  # per joint: slew or saturation changed the raw torque
    saturated: bool                   # some joint is at its torque limit
    new_fault: Reason | None          # set on the cycle a fault latches


_NOT_LIMITED = (False, False, False)


def _trip(cfg: SafetyConfig, torque_nm: Vec3, qd: Vec3, x: Vec3) -> Fault | None:
    if not (math.isfinite(torque_nm[0]) and math.isfinite(torque_nm[1]) and math.isfinite(torque_nm[2])):
        return Fault.NON_FINITE_TORQUE
    vmax = cfg.max_joint_velocity_rad_s
    if not (abs(qd[0]) <= vmax and abs(qd[1]) <= vmax and abs(qd[2]) <= vmax):
        return Fault.JOINT_VELOCITY
    lo, hi = cfg.workspace_min_m, cfg.workspace_max_m
    if not (lo[0] <= x[0] <= hi[0] and lo[1] <= x[1] <= hi[1] and lo[2] <= x[2] <= hi[2]):
        return Fault.WORKSPACE
    return None


# A NamedTuple's own __new__ is a Python function; tuple.__new__ builds the same object in C.
# apply runs every cycle before the put: this and _clamp took it from 3.9 to 1.9 µs (warm).
_new = tuple.__new__


def _clamp(raw: float, lo: float, hi: float, limit: float) -> float:
    """max(raw, lo), then min(·, hi), then saturation to ±limit: the builtins' results, bit
    for bit (signed zeros too), without their calls."""
    v = lo if lo > raw else raw
    v = hi if hi < v else v
    v = -limit if -limit > v else v
    return limit if limit < v else v


def apply(cfg: SafetyConfig, state: SafetyState, cycle: int, dt_s: float, torque_nm: Vec3,
          qd: Vec3, x: Vec3, upstream_fault: Reason | None) -> tuple[SafetyState, SafetyOutput]:
    if state.fault is not None:
        return state, SafetyOutput(ZERO, _NOT_LIMITED, False, None)
    fault = upstream_fault or _trip(cfg, torque_nm, qd, x)
    if fault is not None:
        return SafetyState(fault, cycle, ZERO3), SafetyOutput(ZERO, _NOT_LIMITED, False, fault)
    (l0, l1, l2), (s0, s1, s2), (p0, p1, p2) = cfg.torque_limit_nm, cfg.slew_limit_nm_per_s, state.last_nm
    r0, r1, r2 = torque_nm
    # slew limit around the previous command, then saturation
    t0 = _clamp(r0, p0 - s0 * dt_s, p0 + s0 * dt_s, l0)
    t1 = _clamp(r1, p1 - s1 * dt_s, p1 + s1 * dt_s, l1)
    t2 = _clamp(r2, p2 - s2 * dt_s, p2 + s2 * dt_s, l2)
    t = (t0, t1, t2)
    saturated = abs(t0) >= l0 or abs(t1) >= l1 or abs(t2) >= l2
    return (_new(SafetyState, (None, -1, t)),
            _new(SafetyOutput, (_new(Command, (t, True)), (t0 != r0, t1 != r1, t2 != r2), saturated, None)))


def reset() -> SafetyState:
    """An explicit operator reset clears the latch; the slew limit restarts from zero."""
    return SafetyState()
