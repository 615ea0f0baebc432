"""Kinematics of the Omni's first three joints in the paper's convention (Eq. 40-41).

θ1 turret about the vertical, θ2 upper arm from horizontal, θ3 forearm absolute (from the
downward vertical); y up. Pure functions over tuples of floats: at 3×3 this is several
times faster than numpy and bit-reproducible, which the replay relies on.
"""

from __future__ import annotations

import math
from omni_hil.types import Vec3

Mat3 = tuple[Vec3, Vec3, Vec3]


def forward(q: Vec3, l1: float, l2: float, ly: float, lz: float) -> Vec3:
    """Tip position x = f(θ), Eq. 40 [m]."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s3, c3 = math.sin(q[2]), math.cos(q[2])
    reach = l1 * c2 + l2 * s3
    return (-s1 * reach, l1 * s2 - l2 * c3 + ly, c1 * reach - lz)


def jacobian(q: Vec3, l1: float, l2: float) -> Mat3:
    """J(θ) = ∂f/∂θ with link lengths (l1, l2); Ĵ is this with φ̂ in their place."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s3, c3 = math.sin(q[2]), math.cos(q[2])
    reach = l1 * c2 + l2 * s3
    return (
        (-c1 * reach, s1 * l1 * s2, -s1 * l2 * c3),
        (0.0, l1 * c2, l2 * s3),
        (-s1 * reach, -c1 * l1 * s2, c1 * l2 * c3),
    )


def regressor(q: Vec3, qd: Vec3) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """W_j(θ, θ̇) of Eq. 41, so that J θ̇ = W_j [l1, l2]ᵀ."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s3, c3 = math.sin(q[2]), math.cos(q[2])
    d1, d2, d3 = qd
    return (
        (-c1 * c2 * d1 + s1 * s2 * d2, -c1 * s3 * d1 - s1 * c3 * d3),
        (c2 * d2, s3 * d3),
        (-s1 * c2 * d1 - c1 * s2 * d2, -s1 * s3 * d1 + c1 * c3 * d3),
    )


def mat_vec(a: Mat3, v: Vec3) -> Vec3:
    return (
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    )


def mat_t_vec(a: Mat3, v: Vec3) -> Vec3:
    """aᵀ v."""
    return (
        a[0][0] * v[0] + a[1][0] * v[1] + a[2][0] * v[2],
        a[0][1] * v[0] + a[1][1] * v[1] + a[2][1] * v[2],
        a[0][2] * v[0] + a[1][2] * v[1] + a[2][2] * v[2],
    )


def inverse(a: Mat3) -> tuple[Mat3, float]:
    """(a⁻¹, det a) by the adjugate. det == 0 gives an all-inf inverse, never an exception."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0:
        inf = math.inf
        return ((inf, inf, inf), (inf, inf, inf), (inf, inf, inf)), 0.0
    k = 1.0 / det
    return (
        (c00 * k, (a02 * a21 - a01 * a22) * k, (a01 * a12 - a02 * a11) * k),
        (c01 * k, (a00 * a22 - a02 * a20) * k, (a02 * a10 - a00 * a12) * k),
        (c02 * k, (a01 * a20 - a00 * a21) * k, (a00 * a11 - a01 * a10) * k),
    ), det


def frobenius(a: Mat3) -> float:
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    return math.sqrt(a00 * a00 + a01 * a01 + a02 * a02 + a10 * a10 + a11 * a11 + a12 * a12
                     + a20 * a20 + a21 * a21 + a22 * a22)


def condition_frobenius(a: Mat3, a_inv: Mat3) -> float:
    """‖a‖_F ‖a⁻¹‖_F: an upper bound of the 2-norm condition number (at most 3× it), cheap
    once the inverse is known; inf or NaN when a is singular."""
    return frobenius(a) * frobenius(a_inv)
