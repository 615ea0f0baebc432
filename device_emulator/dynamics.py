"""Rigid-body dynamics of the Omni's first three joints (docs/emulator.md "The emulated arm").

M(θ)θ̈ + C(θ,θ̇)θ̇ + G(θ) + b θ̇ + f_c tanh(θ̇/v_s) = τ + τ_stop

in the paper's convention (θ3 absolute). The matrices are exposed for tests and analysis;
``acceleration`` is the integrator's hot path and uses M's structure (M12 = M13 = 0)
instead of a general solve. Pure Python floats: at this size that is faster than numpy.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

from omni_hil.config import DeviceConfig, EmulatorConfig, FrictionConfig, HardStopConfig, MismatchConfig, PlantConfig
from omni_hil.types import Vec3

Mat3 = tuple[Vec3, Vec3, Vec3]


class Body(NamedTuple):
    """Lumped parameters the equations use, with any payload merged into the forearm."""

    l1: float
    m2: float
    lc2: float
    i2p: float
    i2t: float
    i2l: float
    m3: float
    lc3: float
    i3p: float
    i3t: float
    i3l: float
    i1: float
    jr: Vec3
    g: float


def body(plant: PlantConfig, mismatch: MismatchConfig) -> Body:
    """Merge a point payload at the forearm tip (distance l2 from the elbow) into link 3."""
    mp = mismatch.payload_kg
    m3 = plant.m3_kg + mp
    lc3 = (plant.m3_kg * plant.lc3_m + mp * plant.l2_m) / m3
    shift = plant.m3_kg * (plant.lc3_m - lc3) ** 2 + mp * (plant.l2_m - lc3) ** 2  # parallel axis
    return Body(
        plant.l1_m, plant.m2_kg, plant.lc2_m, plant.i2p_kgm2, plant.i2t_kgm2, plant.i2l_kgm2,
        m3, lc3, plant.i3p_kgm2 + shift, plant.i3t_kgm2 + shift, plant.i3l_kgm2,
        plant.i1_kgm2, plant.rotor_inertia_kgm2, plant.gravity_mps2,
    )


def mass_matrix(b: Body, q: Vec3) -> Mat3:
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s3, c3 = math.sin(q[2]), math.cos(q[2])
    reach3 = b.l1 * c2 + b.lc3 * s3
    m11 = (b.i1 + b.jr[0] + b.m2 * b.lc2 ** 2 * c2 * c2 + b.i2t * c2 * c2 + b.i2l * s2 * s2
           + b.m3 * reach3 * reach3 + b.i3t * s3 * s3 + b.i3l * c3 * c3)
    m22 = b.m2 * b.lc2 ** 2 + b.i2p + b.m3 * b.l1 ** 2 + b.jr[1]
    m33 = b.m3 * b.lc3 ** 2 + b.i3p + b.jr[2]
    m23 = -b.m3 * b.l1 * b.lc3 * math.sin(q[1] - q[2])
    return ((m11, 0.0, 0.0), (0.0, m22, m23), (0.0, m23, m33))


def _a2_a3_k(b: Body, q: Vec3) -> Vec3:
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s3, c3 = math.sin(q[2]), math.cos(q[2])
    reach3 = b.l1 * c2 + b.lc3 * s3
    a2 = -(b.m2 * b.lc2 ** 2 + b.i2t - b.i2l) * math.sin(2 * q[1]) - 2 * b.m3 * b.l1 * s2 * reach3
    a3 = 2 * b.m3 * b.lc3 * c3 * reach3 + (b.i3t - b.i3l) * math.sin(2 * q[2])
    k = b.m3 * b.l1 * b.lc3 * math.cos(q[1] - q[2])
    return a2, a3, k


def coriolis_matrix(b: Body, q: Vec3, qd: Vec3) -> Mat3:
    a2, a3, k = _a2_a3_k(b, q)
    d1, d2, d3 = qd
    return (
        (0.5 * (a2 * d2 + a3 * d3), 0.5 * a2 * d1, 0.5 * a3 * d1),
        (-0.5 * a2 * d1, 0.0, k * d3),
        (-0.5 * a3 * d1, -k * d2, 0.0),
    )


def gravity(b: Body, q: Vec3) -> Vec3:
    return (0.0, b.g * (b.m2 * b.lc2 + b.m3 * b.l1) * math.cos(q[1]), b.g * b.m3 * b.lc3 * math.sin(q[2]))


def potential_energy(b: Body, q: Vec3) -> float:
    """U with y up; G = ∂U/∂θ."""
    return b.g * (b.m2 * b.lc2 * math.sin(q[1]) + b.m3 * (b.l1 * math.sin(q[1]) - b.lc3 * math.cos(q[2])))


def energy(b: Body, q: Vec3, qd: Vec3) -> float:
    m = mass_matrix(b, q)
    kin = 0.5 * sum(qd[i] * m[i][j] * qd[j] for i in range(3) for j in range(3))
    return kin + potential_energy(b, q)


class Forces(NamedTuple):
    """Dissipative and contact terms, flattened for the hot path."""

    visc: Vec3
    coul: Vec3
    inv_vs: float
    q_min: Vec3
    q_max: Vec3
    k_stop: float
    d_stop: float
    elbow_min: float = -math.inf   # limits of θ3 − θ2
    elbow_max: float = math.inf


def forces(fr: FrictionConfig, hs: HardStopConfig, q_min: Vec3, q_max: Vec3,
           elbow: tuple[float, float] = (-math.inf, math.inf)) -> Forces:
    return Forces(fr.viscous_nm_s_per_rad, fr.coulomb_nm, 1.0 / fr.tanh_velocity_rad_s,
                  q_min, q_max, hs.stiffness_nm_per_rad, hs.damping_nm_s_per_rad, elbow[0], elbow[1])


def _stop(f: Forces, lo: float, hi: float, q: float, v: float) -> float:
    """Unilateral spring-damper beyond [lo, hi]: it pushes out, never pulls in."""
    if q < lo:
        return max(0.0, f.k_stop * (lo - q) - f.d_stop * v)
    if q > hi:
        return min(0.0, f.k_stop * (hi - q) - f.d_stop * v)
    return 0.0


def stop_torque(f: Forces, i: int, q: float, v: float) -> float:
    """The hard stop of joint i alone."""
    return _stop(f, f.q_min[i], f.q_max[i], q, v)


def elbow_stop_torques(f: Forces, q: Vec3, qd: Vec3) -> Vec3:
    """The linkage's stop on θ3 − θ2: a generalized force along ∂(θ3 − θ2)/∂θ = (0, −1, 1)."""
    t = _stop(f, f.elbow_min, f.elbow_max, q[2] - q[1], qd[2] - qd[1])
    return (0.0, -t, t)


def stop_torques(f: Forces, q: Vec3, qd: Vec3) -> Vec3:
    """All hard stops: each joint's and the linkage's."""
    e = elbow_stop_torques(f, q, qd)
    return (stop_torque(f, 0, q[0], qd[0]), stop_torque(f, 1, q[1], qd[1]) + e[1],
            stop_torque(f, 2, q[2], qd[2]) + e[2])


def make_acceleration(b: Body, f: Forces) -> Callable[[Vec3, Vec3, Vec3], Vec3]:
    """θ̈(θ, θ̇, τ) from the full model, including friction and hard stops.

    The integrator's hot path: every parameter product is folded into a constant here,
    once, and the returned closure reads them as locals. tests/device_emulator checks it
    against mass_matrix, coriolis_matrix and gravity above."""
    sin, cos, tanh = math.sin, math.cos, math.tanh
    l1, lc3, m3 = b.l1, b.lc3, b.m3
    m11_const = b.i1 + b.jr[0]
    m11_c2c2 = b.m2 * b.lc2 * b.lc2 + b.i2t
    i2l, i3t, i3l = b.i2l, b.i3t, b.i3l
    m22 = b.m2 * b.lc2 * b.lc2 + b.i2p + m3 * l1 * l1 + b.jr[1]
    m33 = m3 * lc3 * lc3 + b.i3p + b.jr[2]
    kk = m3 * l1 * lc3
    a2_sc = -2.0 * (b.m2 * b.lc2 * b.lc2 + b.i2t - b.i2l)   # × s2 c2
    a2_r = -2.0 * m3 * l1                                    # × s2 reach3
    a3_r = 2.0 * m3 * lc3                                    # × c3 reach3
    a3_sc = 2.0 * (b.i3t - b.i3l)                            # × s3 c3
    g2 = b.g * (b.m2 * b.lc2 + m3 * l1)
    g3 = b.g * m3 * lc3
    (b1, b2, b3), (f1, f2, f3), ivs = f.visc, f.coul, f.inv_vs
    (lo1, lo2, lo3), (hi1, hi2, hi3) = f.q_min, f.q_max
    elo, ehi = f.elbow_min, f.elbow_max

    def acceleration(q: Vec3, qd: Vec3, tau: Vec3) -> Vec3:
        q1, q2, q3 = q
        d1, d2, d3 = qd
        s2, c2 = sin(q2), cos(q2)
        s3, c3 = sin(q3), cos(q3)
        s23, c23 = sin(q2 - q3), cos(q2 - q3)
        reach3 = l1 * c2 + lc3 * s3
        m11 = (m11_const + m11_c2c2 * c2 * c2 + i2l * s2 * s2
               + m3 * reach3 * reach3 + i3t * s3 * s3 + i3l * c3 * c3)
        m23 = -kk * s23
        a2 = a2_sc * s2 * c2 + a2_r * s2 * reach3
        a3 = a3_r * c3 * reach3 + a3_sc * s3 * c3
        k = kk * c23
        rhs1 = tau[0] - (a2 * d2 + a3 * d3) * d1 - b1 * d1 - f1 * tanh(d1 * ivs)
        rhs2 = tau[1] + 0.5 * a2 * d1 * d1 - k * d3 * d3 - g2 * c2 - b2 * d2 - f2 * tanh(d2 * ivs)
        rhs3 = tau[2] + 0.5 * a3 * d1 * d1 + k * d2 * d2 - g3 * s3 - b3 * d3 - f3 * tanh(d3 * ivs)
        if not (lo1 <= q1 <= hi1):
            rhs1 += stop_torque(f, 0, q1, d1)
        if not (lo2 <= q2 <= hi2):
            rhs2 += stop_torque(f, 1, q2, d2)
        if not (lo3 <= q3 <= hi3):
            rhs3 += stop_torque(f, 2, q3, d3)
        if not (elo <= q3 - q2 <= ehi):
            te = _stop(f, elo, ehi, q3 - q2, d3 - d2)
            rhs2 -= te
            rhs3 += te
        det = m22 * m33 - m23 * m23
        return (rhs1 / m11, (m33 * rhs2 - m23 * rhs3) / det, (m22 * rhs3 - m23 * rhs2) / det)

    return acceleration


def from_config(cfg: EmulatorConfig, device: DeviceConfig) -> tuple[Body, Forces]:
    return body(cfg.plant, cfg.mismatch), forces(cfg.friction, cfg.hard_stop, device.joint_min_rad,
                                                 device.joint_max_rad, (device.elbow_min_rad, device.elbow_max_rad))
