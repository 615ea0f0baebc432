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

from .config import SafetyConfig

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


class Command(NamedTuple):
    """A torque that is safe to send. Build it only in this module."""

    torque_nm: Vec3
    enable: bool


ZERO = Command(ZERO3, False)


class SafetyState(NamedTuple):
    fault: str | None = None     # latched: zero torque until reset
    fault_cycle: int = -1
    last_nm: Vec3 = ZERO3        # the previous command, for the slew limit


class SafetyOutput(NamedTuple):
    command: Command
    limited: tuple[bool, bool, bool]  # per joint: slew or saturation changed the raw torque
    saturated: bool                   # some joint is at its torque limit
    new_fault: str | None             # set on the cycle a fault latches


_NOT_LIMITED = (False, False, False)


def _trip(cfg: SafetyConfig, torque_nm: Vec3, qd: Vec3, x: Vec3) -> str | None:
    if not (math.isfinite(torque_nm[0]) and math.isfinite(torque_nm[1]) and math.isfinite(torque_nm[2])):
        return "non_finite_torque"
    vmax = cfg.max_joint_velocity_rad_s
    if not (abs(qd[0]) <= vmax and abs(qd[1]) <= vmax and abs(qd[2]) <= vmax):
        return "joint_velocity"
    lo, hi = cfg.workspace_min_m, cfg.workspace_max_m
    if not (lo[0] <= x[0] <= hi[0] and lo[1] <= x[1] <= hi[1] and lo[2] <= x[2] <= hi[2]):
        return "workspace"
    return None


def apply(cfg: SafetyConfig, state: SafetyState, cycle: int, dt_s: float, torque_nm: Vec3,
          qd: Vec3, x: Vec3, upstream_fault: str | None) -> tuple[SafetyState, SafetyOutput]:
    if state.fault is not None:
        return state, SafetyOutput(ZERO, _NOT_LIMITED, False, None)
    fault = upstream_fault or _trip(cfg, torque_nm, qd, x)
    if fault is not None:
        return SafetyState(fault, cycle, ZERO3), SafetyOutput(ZERO, _NOT_LIMITED, False, fault)
    lim, slew, last = cfg.torque_limit_nm, cfg.slew_limit_nm_per_s, state.last_nm
    out = []
    limited = []
    saturated = False
    for i in range(3):
        step = slew[i] * dt_s
        t = min(max(torque_nm[i], last[i] - step), last[i] + step)
        t = min(max(t, -lim[i]), lim[i])
        saturated = saturated or abs(t) >= lim[i]
        limited.append(t != torque_nm[i])
        out.append(t)
    cmd = Command((out[0], out[1], out[2]), True)
    return (SafetyState(None, -1, cmd.torque_nm),
            SafetyOutput(cmd, (limited[0], limited[1], limited[2]), saturated, None))


def reset() -> SafetyState:
    """An explicit operator reset clears the latch; the slew limit restarts from zero."""
    return SafetyState()
