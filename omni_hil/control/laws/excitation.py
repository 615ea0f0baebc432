"""``controller.law: excitation``: joint-space PD with the nominal gravity feedforward,
tracking a periodic Fourier-series trajectory designed to excite the dynamics for
identification (``omni-hil excite`` designs it; ``omni-hil identify`` uses its logs):

    θ_ref(t) = θ_start + w(t) Σ_l [a_l sin(l ω t) + b_l (cos(l ω t) − 1)],   ω = 2π f_0
    τ = Kp (θ_ref − θ) + Kd (θ̇_ref − θ̇) + Ĝ(θ)

w(t) rises from 0 to 1 over ``ramp_s`` and falls back to 0 over the last ``ramp_s`` of
``duration_s`` (a quintic: w, w' and w'' are zero at both ends), so the trajectory starts
and ends at rest at the start pose; after ``duration_s`` the law holds that pose. The
limits were checked around ``center_rad`` (the inkwell): a start more than
``start_tolerance_rad`` from it faults ``excitation_start_pose`` instead of moving. Safety
(torque limits, slew, joint speed, workspace) applies as to every law."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from pydantic import Field, model_validator

from omni_hil.config.schema import LawConfig, NonNegVec3
from omni_hil.control.laws.base import Law, LawInput, LawOutput
from omni_hil.types import Vec3, ZERO3

NAME = "excitation"
START_POSE_FAULT = "excitation_start_pose"


class ExcitationConfig(LawConfig):
    kp_nm_per_rad: NonNegVec3 = Field(description="joint stiffness (diagonal) [N·m/rad]")
    kd_nm_s_per_rad: NonNegVec3 = Field(description="joint damping (diagonal) [N·m·s/rad]")
    center_rad: Vec3 = Field(description="the pose the trajectory was designed around (the inkwell) [rad]")
    start_tolerance_rad: float = Field(0.05, gt=0, description="farthest start from center_rad, per joint [rad]")
    base_frequency_hz: float = Field(gt=0, description="f_0, the fundamental of the Fourier series [Hz]")
    ramp_s: float = Field(gt=0, description="the envelope's rise and fall [s]")
    duration_s: float = Field(gt=0, description="the trajectory's length; the start pose is held after it [s]")
    sine_rad: list[list[float]] = Field(description="a_l per joint: 3 lists of one coefficient per harmonic [rad]")
    cosine_rad: list[list[float]] = Field(description="b_l per joint: 3 lists, as sine_rad [rad]")

    @model_validator(mode="after")
    def _shape(self) -> "ExcitationConfig":
        h = {len(r) for r in self.sine_rad + self.cosine_rad}
        if len(self.sine_rad) != 3 or len(self.cosine_rad) != 3 or len(h) != 1 or not h.pop():
            raise ValueError("sine_rad and cosine_rad: 3 lists each (one per joint), all of one length ≥ 1")
        if 2 * self.ramp_s > self.duration_s:
            raise ValueError(f"duration_s ({self.duration_s}) must be at least twice ramp_s ({self.ramp_s})")
        return self


def _envelope(t: np.ndarray, ramp: float, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w, w', w'' of the quintic rise over [0, ramp] and fall over [duration − ramp, duration]."""
    def rise(s):
        s = np.clip(s, 0.0, 1.0)
        return (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5, (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / ramp,
                (60 * s - 180 * s ** 2 + 120 * s ** 3) / ramp ** 2)
    up, dup, ddup = rise(t / ramp)
    dn, ddn, dddn = rise((duration - t) / ramp)
    inside = (t >= 0) & (t <= duration)
    return (np.where(inside, up * dn, 0.0), np.where(inside, dup * dn - up * ddn, 0.0),
            np.where(inside, ddup * dn - 2 * dup * ddn + up * dddn, 0.0))


def trajectory(c: ExcitationConfig, t: np.ndarray, start: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """θ, θ̇, θ̈ of the reference at times t (N,) -> three (N, 3) arrays (around center_rad
    unless a start pose is given)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    w0 = 2 * math.pi * c.base_frequency_hz
    a, b = np.array(c.sine_rad), np.array(c.cosine_rad)        # (3, H)
    lw = w0 * np.arange(1, a.shape[1] + 1)                      # (H,)
    ph = np.outer(t, lw)                                        # (N, H)
    s, co = np.sin(ph), np.cos(ph)
    f = s @ a.T + (co - 1.0) @ b.T                              # (N, 3)
    fd = (co * lw) @ a.T - (s * lw) @ b.T
    fdd = -(s * lw ** 2) @ a.T - (co * lw ** 2) @ b.T
    w, wd, wdd = (x[:, None] for x in _envelope(t, c.ramp_s, c.duration_s))
    q0 = np.array(c.center_rad if start is None else start)
    return q0 + w * f, wd * f + w * fd, wdd * f + 2 * wd * fd + w * fdd


def reference_at(c: ExcitationConfig, t: float, start: Vec3) -> tuple[list[float], list[float]]:
    """θ_ref and θ̇_ref at one time, in plain floats: the law's per-cycle path (trajectory()
    is the vectorised one the design uses; the tests hold them equal)."""
    if not 0.0 <= t <= c.duration_s:
        return list(start), [0.0, 0.0, 0.0]
    w0 = 2.0 * math.pi * c.base_frequency_hz
    r = c.ramp_s

    def rise(x: float) -> tuple[float, float]:
        x = min(max(x, 0.0), 1.0)
        return 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5, (30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4) / r
    up, dup = rise(t / r)
    dn, ddn = rise((c.duration_s - t) / r)
    w, wd = up * dn, dup * dn - up * ddn
    q, qd = [], []
    for j in range(3):
        f = fd = 0.0
        for h, (a, b) in enumerate(zip(c.sine_rad[j], c.cosine_rad[j]), start=1):
            lw = h * w0
            s, co = math.sin(lw * t), math.cos(lw * t)
            f += a * s + b * (co - 1.0)
            fd += lw * (a * co - b * s)
        q.append(start[j] + w * f)
        qd.append(wd * f + w * fd)
    return q, qd


class ExcitationState(NamedTuple):
    start_rad: Vec3


class Excitation(Law):
    Config = ExcitationConfig
    name = NAME
    tracks_reference = False     # it tracks θ_ref(t), not x_ref: the summary's error rows would measure nothing it aims at
    config: ExcitationConfig

    def init(self) -> ExcitationState | None:
        return None

    def step(self, state: ExcitationState | None, inp: LawInput) -> tuple[ExcitationState, LawOutput]:
        c = self.config
        if state is None:
            state = ExcitationState(inp.q_rad)
            if any(abs(q - q0) > c.start_tolerance_rad for q, q0 in zip(inp.q_rad, c.center_rad)):
                return state, LawOutput(ZERO3, ZERO3, math.nan, START_POSE_FAULT)
        q_ref, qd_ref = reference_at(c, inp.t_s, state.start_rad)
        g = self.model.gravity(inp.q_rad) if self.model.gravity_nm is not None else ZERO3
        kp, kd, q, qd = c.kp_nm_per_rad, c.kd_nm_s_per_rad, inp.q_rad, inp.qd_rad_s
        tau = tuple(kp[i] * (q_ref[i] - q[i]) + kd[i] * (qd_ref[i] - qd[i]) + g[i] for i in range(3))
        return state, LawOutput(tau, ZERO3, math.nan, None)      # type: ignore[arg-type]

    def state_to_dict(self, state: ExcitationState | None):
        return None if state is None else {"start_rad": list(state.start_rad)}

    def state_from_dict(self, d):
        return ExcitationState(tuple(d["start_rad"])) if d and "start_rad" in d else None   # type: ignore[arg-type]
