"""One control cycle, the code shared by ``omni-hil sim``, the daemon and replay.

``ControlStep.step(state, sample) -> (state, command, diagnostics)``: a device sample in
(encoder counts and the device's timestamp), a safe command out. The order is fixed:
counts → θ, θ̇ estimate → reference → x, e → control law → safety (last). Time comes from
the sample, never from a clock, so a lock-step run and a replay are bit-exact. The law is
the installed one ``controller.law`` names (omni_hil.control.laws).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from omni_hil.control import estimator, kinematics, laws, reference, safety
from omni_hil.config import OmniConfig
from omni_hil.control.faults import Fault, Reason
from omni_hil.control.laws.base import LawInput
from omni_hil.types import Vec3, ZERO3


class Sample(NamedTuple):
    """What the device reports each cycle."""

    seq: int
    t_ns: int                          # device timestamp [ns]
    counts: tuple[int, int, int]       # encoder counts, joints 1-3, paper frame
    device_zeroed: bool = False        # the device says it applies zero (WATCHDOG): slew from there


class CycleState(NamedTuple):
    cycle: int                         # index of the last cycle run
    t0_ns: int                         # device time of the first cycle
    t_prev_ns: int
    seq_prev: int                      # sequence number of the last sample
    x_start_m: Vec3                    # pose at the first cycle, where the blend starts
    est: estimator.EstimatorState
    law: Any                           # the law's own state (omni_hil.control.laws), None for a stateless law
    safety: safety.SafetyState


class Diagnostics(NamedTuple):
    cycle: int
    t_s: float
    dt_s: float
    q_rad: Vec3
    qd_rad_s: Vec3
    x_m: Vec3
    x_ref_m: Vec3
    xd_ref_m_s: Vec3
    e_m: Vec3
    r: Vec3
    torque_raw_nm: Vec3
    torque_nm: Vec3
    phi_hat_m: tuple[float, ...]       # the law's estimates φ̂, as many as it has (Law.estimate_spec), () if none
    saturated: bool
    condition: float
    fault: Reason | None               # the latched fault, if any
    new_fault: Reason | None           # set on the cycle it latched


class ControlStep:
    """Binds a config and its law; holds no state of its own."""

    def __init__(self, cfg: OmniConfig):
        self.cfg = cfg
        self.law = laws.make(cfg)
        self.rad_per_count = 2.0 * math.pi / cfg.device.counts_per_rev
        self.period_s = 1.0 / cfg.loop.rate_hz
        self.time_tolerance_s = cfg.safety.device_time_tolerance_periods * self.period_s
        self.max_law_dt_s = 1.5 * self.period_s      # past this, a cycle follows a gap
        k = cfg.kinematics
        self._fk_args = (k.l1_m, k.l2_m, k.ly_m, k.lz_m)

    @staticmethod
    def from_zero(state: "CycleState") -> "CycleState":
        """The same state, with the last command taken as zero: the device applied zero (its
        watchdog), so the slew limit ramps the torque up from there, with no step."""
        return state._replace(safety=state.safety._replace(last_nm=ZERO3))

    def q_from_counts(self, counts: tuple[int, int, int]) -> Vec3:
        s = self.rad_per_count
        return (counts[0] * s, counts[1] * s, counts[2] * s)

    def step(self, state: CycleState | None, sample: Sample) -> tuple[CycleState, safety.Command, Diagnostics]:
        cfg = self.cfg
        q = self.q_from_counts(sample.counts)
        x = kinematics.forward(q, *self._fk_args)
        upstream_fault: Reason | None = None

        if state is not None and sample.device_zeroed:
            # the device applies zero (its watchdog, after a stall ridden through): the torque
            # resumes from there, within the slew limit, not from our last command
            state = self.from_zero(state)
        if state is None:
            cycle, dt = 0, self.period_s
            est = estimator.initial(q)
            law_state = self.law.init()
            state = CycleState(0, sample.t_ns, sample.t_ns, sample.seq, x, est, law_state, safety.SafetyState())
        else:
            cycle = state.cycle + 1
            dt = (sample.t_ns - state.t_prev_ns) * 1e-9
            # the device's clock must advance by one period per sequence step: a clock that
            # stands still, runs back or jumps would be integrated and differentiated as it is
            expected = (sample.seq - state.seq_prev) * self.period_s
            if dt <= 0.0:
                upstream_fault = Fault.NON_MONOTONIC_DEVICE_TIME
            elif abs(dt - expected) > self.time_tolerance_s:
                upstream_fault = Fault.DEVICE_TIME_JUMP
            if upstream_fault is None:
                est = estimator.update(state.est, q, dt, cfg.estimator.cutoff_hz, cfg.estimator.stages)
            else:
                est, dt = state.est, self.period_s
        qd = est.qd_rad_s

        t_s = (sample.t_ns - state.t0_ns) * 1e-9
        x_ref, xd_ref, xdd_ref = reference.reference_with_acceleration(cfg.reference, t_s, state.x_start_m)
        e = (x_ref[0] - x[0], x_ref[1] - x[1], x_ref[2] - x[2])

        law_state = state.law
        # Across a gap (lost samples, a stall ridden through) the law integrates one period,
        # not the gap: ∫r, ∫Sgn(r) and φ̂ do not wind up on time the arm was not controlled.
        # The reference and the velocity estimate take the true dt (the device's clock).
        law_dt = dt if dt <= self.max_law_dt_s else self.period_s
        new_law_state, out = self.law.step(law_state, LawInput(t_s, law_dt, q, qd, x, x_ref, xd_ref, xdd_ref, e))
        upstream_fault = upstream_fault or out.fault

        new_safety, safe = safety.apply(cfg.safety, state.safety, cycle, law_dt, out.torque_nm, qd, x, upstream_fault)
        command = safe.command
        if new_safety.fault is not None:
            new_law_state = law_state  # a faulted controller stops integrating
        elif cfg.safety.anti_windup and out.fault is None:
            new_law_state = self.law.hold_integrals(law_state, new_law_state, out, command.torque_nm, safe.limited)

        new_state = CycleState(cycle, state.t0_ns, sample.t_ns, sample.seq, state.x_start_m, est, new_law_state, new_safety)
        phi = self.law.estimates(new_law_state)
        diag = Diagnostics(cycle, t_s, dt, q, qd, x, x_ref, xd_ref, e, out.r, out.torque_nm, command.torque_nm,
                           phi, safe.saturated, out.condition, new_safety.fault, safe.new_fault)
        return new_state, command, diag

