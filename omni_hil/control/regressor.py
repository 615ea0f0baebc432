"""The Omni's 3-DOF dynamics linear in a minimal set of base parameters, in the emulator's
form and the paper's frame (θ3 absolute):

    τ = Y(θ, θ̇, θ̈) p

with M(θ) θ̈ + C(θ, θ̇) θ̇ + G(θ) + b θ̇ + f_c tanh(θ̇ / v_s) as device_emulator/dynamics.py
writes it. Of the emulator's 15 rigid-body numbers only these 8 combinations reach the
torques (the others are not identifiable from any motion):

    p0 m11_const  i1 + j_r1 + i2l + i3l          M11's constant part
    p1 c2sq       m2 lc2² + i2t + m3 l1² − i2l   M11 ∝ cos²θ2
    p2 s3sq       m3 lc3² + i3t − i3l            M11 ∝ sin²θ3
    p3 k          m3 l1 lc3                      M11 ∝ 2 cosθ2 sinθ3, M23 = −k sin(θ2 − θ3)
    p4 m22        m2 lc2² + i2p + m3 l1² + j_r2
    p5 m33        m3 lc3² + i3p + j_r3
    p6 g2         g (m2 lc2 + m3 l1)             G2 = g2 cos θ2
    p7 g3         g m3 lc3                       G3 = g3 sin θ3

then viscous b1..b3 and Coulomb f1..f3 per joint [N·m·s/rad, N·m] (v_s is the config's,
not identified), and optionally a constant torque offset per joint. A payload at the tip
is merged into the forearm first, as the emulator does.

The arm's lengths l1 and l2 are its kinematics (measured, and what the controller and the
pose use), not identified: in this form k and g3 share m3 lc3 (k = l1 · g3 / g), so with
l1 known the rigid-body dynamics have 7 free numbers, not 8 (``tied_k``).

``plant_from_base`` maps base parameters back to one emulator plant (``emulator.plant`` and
``emulator.friction``) with the same dynamics, keeping the lengths l1, l2 and gravity of the
plant it is given: the unidentifiable splits are chosen (rotor inertias carry what the links
do not), and the centres of mass lc2, lc3 chosen so that every inertia is non-negative.

``joint_only`` names the parameters only a joint's own equation shows, where that joint
moves: with it at rest they reach no other joint's torque."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

RIGID = ("m11_const", "c2sq", "s3sq", "k", "m22", "m33", "g2", "g3")
FRICTION = ("b1", "b2", "b3", "f1", "f2", "f3")
OFFSETS = ("o1", "o2", "o3")
UNITS = {"m11_const": "kg·m²", "c2sq": "kg·m²", "s3sq": "kg·m²", "k": "kg·m²", "m22": "kg·m²", "m33": "kg·m²",
         "g2": "N·m", "g3": "N·m", "b1": "N·m·s/rad", "b2": "N·m·s/rad", "b3": "N·m·s/rad",
         "f1": "N·m", "f2": "N·m", "f3": "N·m", "o1": "N·m", "o2": "N·m", "o3": "N·m"}


def names(offsets: bool = False) -> tuple[str, ...]:
    return RIGID + FRICTION + (OFFSETS if offsets else ())


def regressor(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tanh_velocity_rad_s: float,
              offsets: bool = False) -> np.ndarray:
    """Y for N samples: shape (N, 3, P); τ[n] = Y[n] @ p."""
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
    n = q.shape[0]
    s2, c2, s3, c3 = np.sin(q[:, 1]), np.cos(q[:, 1]), np.sin(q[:, 2]), np.cos(q[:, 2])
    s23, c23 = np.sin(q[:, 1] - q[:, 2]), np.cos(q[:, 1] - q[:, 2])
    d1, d2, d3 = qd[:, 0], qd[:, 1], qd[:, 2]
    a1, a2, a3 = qdd[:, 0], qdd[:, 1], qdd[:, 2]
    y = np.zeros((n, 3, len(names(offsets))))
    # row 1: m11 θ̈1 + (a2 θ̇2 + a3 θ̇3) θ̇1, with a_j = ∂m11/∂θj
    y[:, 0, 0] = a1
    y[:, 0, 1] = c2 * c2 * a1 - 2.0 * s2 * c2 * d2 * d1
    y[:, 0, 2] = s3 * s3 * a1 + 2.0 * s3 * c3 * d3 * d1
    y[:, 0, 3] = 2.0 * c2 * s3 * a1 + (-2.0 * s2 * s3 * d2 + 2.0 * c2 * c3 * d3) * d1
    # row 2: m22 θ̈2 + m23 θ̈3 − ½ a2 θ̇1² + k θ̇3² + g2 cos θ2
    y[:, 1, 1] = s2 * c2 * d1 * d1
    y[:, 1, 3] = -s23 * a3 + s2 * s3 * d1 * d1 + c23 * d3 * d3
    y[:, 1, 4] = a2
    y[:, 1, 6] = c2
    # row 3: m23 θ̈2 + m33 θ̈3 − ½ a3 θ̇1² − k θ̇2² + g3 sin θ3
    y[:, 2, 2] = -s3 * c3 * d1 * d1
    y[:, 2, 3] = -s23 * a2 - c2 * c3 * d1 * d1 - c23 * d2 * d2
    y[:, 2, 5] = a3
    y[:, 2, 7] = s3
    for j in range(3):
        y[:, j, 8 + j] = qd[:, j]
        y[:, j, 11 + j] = np.tanh(qd[:, j] / tanh_velocity_rad_s)
        if offsets:
            y[:, j, 14 + j] = 1.0
    return y


def _merged(plant: dict[str, Any], payload_kg: float) -> dict[str, float]:
    """The forearm with a point payload at its tip merged in (as dynamics.body does)."""
    m3, lc3, l2 = plant["m3_kg"], plant["lc3_m"], plant["l2_m"]
    m3p = m3 + payload_kg
    lc3p = (m3 * lc3 + payload_kg * l2) / m3p
    shift = m3 * (lc3 - lc3p) ** 2 + payload_kg * (l2 - lc3p) ** 2
    return {**plant, "m3_kg": m3p, "lc3_m": lc3p, "i3p_kgm2": plant["i3p_kgm2"] + shift,
            "i3t_kgm2": plant["i3t_kgm2"] + shift}


def base_from_plant(plant: dict[str, Any], friction: dict[str, Any], payload_kg: float = 0.0,
                    offsets: bool = False) -> np.ndarray:
    """The base parameters of an emulator plant (the ``emulator.plant``, ``.friction``
    sections as dicts, and ``emulator.mismatch.payload_kg``)."""
    p = _merged(plant, payload_kg)
    l1, g = p["l1_m"], p["gravity_mps2"]
    m2, lc2, m3, lc3 = p["m2_kg"], p["lc2_m"], p["m3_kg"], p["lc3_m"]
    jr = p["rotor_inertia_kgm2"]
    rigid = [
        p["i1_kgm2"] + jr[0] + p["i2l_kgm2"] + p["i3l_kgm2"],
        m2 * lc2 ** 2 + p["i2t_kgm2"] + m3 * l1 ** 2 - p["i2l_kgm2"],
        m3 * lc3 ** 2 + p["i3t_kgm2"] - p["i3l_kgm2"],
        m3 * l1 * lc3,
        m2 * lc2 ** 2 + p["i2p_kgm2"] + m3 * l1 ** 2 + jr[1],
        m3 * lc3 ** 2 + p["i3p_kgm2"] + jr[2],
        g * (m2 * lc2 + m3 * l1),
        g * m3 * lc3,
    ]
    out = rigid + list(friction["viscous_nm_s_per_rad"]) + list(friction["coulomb_nm"])
    return np.array(out + ([0.0, 0.0, 0.0] if offsets else []))


class MappingError(ValueError):
    """Base parameters no physical plant of the emulator's form has (a negative mass...)."""


def tied_k(like: dict[str, Any]) -> float | None:
    """k per g3 of a plant with ``like``'s upper arm and gravity (an emulator.plant section):
    k = m3 l1 lc3 and g3 = g m3 lc3, so k = (l1 / g) g3; None without gravity."""
    g = like["gravity_mps2"]
    return like["l1_m"] / g if g > 0.0 else None


def joint_only(j: int, offsets: bool = False) -> tuple[str, ...]:
    """The parameters that, while joint j (0-based) is at rest, reach no other joint's
    torque: only joint j's equation, where it moves, identifies them."""
    rng = np.random.default_rng(0)
    q, qd, qdd = (rng.uniform(0.2, 1.0, (8, 3)) for _ in range(3))
    qd[:, j] = qdd[:, j] = 0.0
    y = regressor(q, qd, qdd, 1.0, offsets)
    reach = np.abs(np.delete(y, j, axis=1)).max(axis=(0, 1))
    return tuple(n for n, r in zip(names(offsets), reach) if r == 0.0 and n not in OFFSETS)


def plant_from_base(p: np.ndarray, like: dict[str, Any], tanh_velocity_rad_s: float) -> dict[str, Any]:
    """An emulator ``plant`` and ``friction`` section with the dynamics of base parameters
    p. ``like`` (an emulator.plant section) gives what the torques cannot tell: the lengths
    l1 and l2 (the arm's kinematics: kept as they are), gravity, and the centre-of-mass
    positions to start from. p's k must be (l1 / g) g3 with ``like``'s l1 (``tied_k``; a
    fit by omni_hil.tools.identify is). Offsets, if any, are not part of the plant (the
    emulator has none)."""
    m11c, c2sq, s3sq, k, m22, m33, g2, g3 = (float(v) for v in p[:8])
    g = like["gravity_mps2"]
    if g <= 0.0 or g3 <= 0.0 or k <= 0.0 or g2 <= 0.0 or m22 <= 0.0 or m33 <= 0.0:
        raise MappingError(f"no plant of the emulator's form has g2 {g2:.4g}, g3 {g3:.4g}, k {k:.4g}, "
                           f"m22 {m22:.4g}, m33 {m33:.4g} (each must be positive)")
    l1 = like["l1_m"]                     # the arm's geometry is the config's, not the fit's
    m3lc3 = g3 / g                        # k = m3 l1 lc3 and g3 = g m3 lc3
    if not math.isclose(k, l1 * m3lc3, rel_tol=1e-9):
        raise MappingError(f"k {k:.6g} kg·m² is not l1 g3 / g = {l1 * m3lc3:.6g} with the upper arm's l1 "
                           f"{l1:.6g} m: no plant of the emulator's form with that l1 has both")
    # lc3 (with m3 = m3lc3 / lc3): as `like`'s, but long enough that m3 l1² leaves room in
    # m22, and short enough that m3 lc3² leaves room in m33
    lo3, hi3 = 1.05 * m3lc3 * l1 * l1 / m22, 0.9 * m33 / m3lc3
    if lo3 > hi3:
        raise MappingError(f"m22 {m22:.4g} and m33 {m33:.4g} kg·m² leave no forearm centre of mass with k {k:.4g} "
                           f"and g3 {g3:.4g}")
    lc3 = min(max(like["lc3_m"], lo3), hi3)
    m3 = m3lc3 / lc3
    m2lc2 = g2 / g - m3 * l1
    if m2lc2 <= 0.0:
        raise MappingError(f"g2 {g2:.4g} N·m is less than the forearm's share g m3 l1 = {g * m3 * l1:.4g}")
    room2 = m22 - m3 * l1 * l1            # m2 lc2² + i2p + j_r2
    if room2 <= 0.0:
        raise MappingError(f"m22 {m22:.4g} kg·m² is less than the forearm's share m3 l1² = {m3 * l1 * l1:.4g}")
    lc2 = min(like["lc2_m"], 0.9 * room2 / m2lc2)
    m2 = m2lc2 / lc2
    x2 = m2 * lc2 * lc2 + m3 * l1 * l1
    d2 = c2sq - x2                         # i2t − i2l
    d3 = s3sq - m3 * lc3 * lc3             # i3t − i3l
    i2t, i2l = max(d2, 0.0), max(-d2, 0.0)
    i3t, i3l = max(d3, 0.0), max(-d3, 0.0)
    jr1 = m11c - i2l - i3l
    if jr1 < 0.0:
        raise MappingError(f"m11_const {m11c:.4g} kg·m² is less than the link inertias it must hold ({i2l + i3l:.4g})")
    plant = {
        "l1_m": like["l1_m"], "l2_m": like["l2_m"], "m2_kg": m2, "lc2_m": lc2,
        "i2p_kgm2": 0.0, "i2t_kgm2": i2t, "i2l_kgm2": i2l,
        "m3_kg": m3, "lc3_m": lc3, "i3p_kgm2": 0.0, "i3t_kgm2": i3t, "i3l_kgm2": i3l,
        "i1_kgm2": 0.0, "rotor_inertia_kgm2": [jr1, m22 - x2, m33 - m3 * lc3 * lc3],
        "gravity_mps2": g,
    }
    friction = {"viscous_nm_s_per_rad": [max(float(v), 0.0) for v in p[8:11]],
                "coulomb_nm": [max(float(v), 0.0) for v in p[11:14]], "tanh_velocity_rad_s": tanh_velocity_rad_s}
    return {"plant": plant, "friction": friction}


def mass_matrix(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """M(θ) of base parameters p at poses q (N, 3) -> (N, 3, 3)."""
    q = np.atleast_2d(q)
    s2, c2, s3 = np.sin(q[:, 1]), np.cos(q[:, 1]), np.sin(q[:, 2])
    m = np.zeros((q.shape[0], 3, 3))
    m[:, 0, 0] = p[0] + p[1] * c2 * c2 + p[2] * s3 * s3 + 2.0 * p[3] * c2 * s3
    m[:, 1, 1] = p[4]
    m[:, 2, 2] = p[5]
    m[:, 1, 2] = m[:, 2, 1] = -p[3] * np.sin(q[:, 1] - q[:, 2])
    return m


def gravity(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """G(θ) of base parameters p at poses q (N, 3) -> (N, 3) [N·m]."""
    q = np.atleast_2d(q)
    return np.stack([np.zeros(q.shape[0]), p[6] * np.cos(q[:, 1]), p[7] * np.sin(q[:, 2])], axis=1)


def min_eigenvalue(p: np.ndarray, q: np.ndarray) -> float:
    """The smallest eigenvalue of M(θ) over poses q: > 0 where M is positive definite."""
    return float(np.linalg.eigvalsh(mass_matrix(p, q)).min()) if len(q) else math.nan
