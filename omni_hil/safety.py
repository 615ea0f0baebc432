"""The one home of safety: every torque leaves the controller through ``apply``, last.

It turns the law's raw torque into the command: a latched fault gives zero torque, a
non-finite torque latches a fault, and each joint is saturated to its limit. Nothing
else produces a command, so no path can skip it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .config import SafetyConfig

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


class SafetyState(NamedTuple):
    fault: str | None = None     # latched: zero torque until reset
    fault_cycle: int = -1


class SafetyOutput(NamedTuple):
    torque_nm: Vec3              # what may be sent
    saturated: bool              # some joint is at its torque limit
    new_fault: str | None        # set on the cycle a fault latches


def apply(cfg: SafetyConfig, state: SafetyState, cycle: int, torque_nm: Vec3,
          upstream_fault: str | None) -> tuple[SafetyState, SafetyOutput]:
    if state.fault is not None:
        return state, SafetyOutput(ZERO3, False, None)
    fault = upstream_fault
    if fault is None and not all(math.isfinite(t) for t in torque_nm):
        fault = "non_finite_torque"
    if fault is not None:
        return SafetyState(fault, cycle), SafetyOutput(ZERO3, False, fault)
    lim = cfg.torque_limit_nm
    out = (
        min(max(torque_nm[0], -lim[0]), lim[0]),
        min(max(torque_nm[1], -lim[1]), lim[1]),
        min(max(torque_nm[2], -lim[2]), lim[2]),
    )
    saturated = abs(out[0]) >= lim[0] or abs(out[1]) >= lim[1] or abs(out[2]) >= lim[2]
    return state, SafetyOutput(out, saturated, None)


def reset(state: SafetyState) -> SafetyState:
    """An explicit operator reset clears the latch."""
    return SafetyState()
