"""Joint velocity from encoder positions, as a real driver must estimate it: the device
reports counts, not velocities. Backward difference, then a first-order low-pass whose
discretisation a = 1 − exp(−2π f_c dt) is exact for any sample interval dt."""

from __future__ import annotations

import math
from typing import NamedTuple

Vec3 = tuple[float, float, float]


class EstimatorState(NamedTuple):
    q_prev_rad: Vec3
    qd_rad_s: Vec3


def initial(q_rad: Vec3) -> EstimatorState:
    """At the first sample the velocity is taken as zero (the arm starts at rest)."""
    return EstimatorState(q_rad, (0.0, 0.0, 0.0))


def update(state: EstimatorState, q_rad: Vec3, dt_s: float, cutoff_hz: float) -> EstimatorState:
    a = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
    inv_dt = 1.0 / dt_s
    qp, v = state.q_prev_rad, state.qd_rad_s
    return EstimatorState(q_rad, (
        v[0] + a * ((q_rad[0] - qp[0]) * inv_dt - v[0]),
        v[1] + a * ((q_rad[1] - qp[1]) * inv_dt - v[1]),
        v[2] + a * ((q_rad[2] - qp[2]) * inv_dt - v[2]),
    ))
