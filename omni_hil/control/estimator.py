"""Joint velocity from encoder positions, as a real driver must estimate it: the device
reports counts, not velocities. Backward difference, then one or two cascaded first-order
low-pass stages, each discretised as a = 1 − exp(−2π f_c dt), exact for any sample
interval dt. At high rates one count per sample is a large velocity step; the second
stage rolls the quantisation noise off at 40 dB/decade instead of 20."""

from __future__ import annotations

import math
from typing import NamedTuple
from omni_hil.types import Vec3, ZERO3


class EstimatorState(NamedTuple):
    q_prev_rad: Vec3
    qd_rad_s: Vec3          # the estimate (output of the last stage)
    stage1_rad_s: Vec3      # output of the first stage (equal to qd_rad_s with one stage)




def initial(q_rad: Vec3) -> EstimatorState:
    """At the first sample the velocity is taken as zero (the arm starts at rest)."""
    return EstimatorState(q_rad, ZERO3, ZERO3)


def update(state: EstimatorState, q_rad: Vec3, dt_s: float, cutoff_hz: float, stages: int = 1) -> EstimatorState:
    a = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
    inv_dt = 1.0 / dt_s
    qp, v = state.q_prev_rad, state.stage1_rad_s
    v1 = (
        v[0] + a * ((q_rad[0] - qp[0]) * inv_dt - v[0]),
        v[1] + a * ((q_rad[1] - qp[1]) * inv_dt - v[1]),
        v[2] + a * ((q_rad[2] - qp[2]) * inv_dt - v[2]),
    )
    if stages == 1:
        return EstimatorState(q_rad, v1, v1)
    w = state.qd_rad_s
    return EstimatorState(q_rad, (w[0] + a * (v1[0] - w[0]), w[1] + a * (v1[1] - w[1]), w[2] + a * (v1[2] - w[2])), v1)
