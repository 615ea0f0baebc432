"""The HD joint convention ↔ the paper's frame, for angles and for torques.

θ = L q + o, with q the HD joint angles and θ the paper's (θ3 absolute). L = S A: A is the
identity when the HD elbow angle is absolute, and adds the shoulder to it when the
device reports the elbow relative to the shoulder (θ3 = q2 + q3); S holds one sign per
joint. Torques map by the dual: τ_hd = Lᵀ τ, so that τ_hdᵀ q̇ = τᵀ θ̇ for every mapping
(the same power flows whichever frame computes it; tests/omni_bridge/test_joint_map.py
checks it). Angles only go HD → paper and torques only paper → HD: the bridge needs no
inverse but ``to_hd`` for the emulated checks."""

from __future__ import annotations

from typing import NamedTuple
from omni_hil.types import Vec3


class JointMap(NamedTuple):
    sign: tuple[int, int, int]
    offset_rad: Vec3
    elbow_relative: bool

    def matrix(self) -> tuple[Vec3, Vec3, Vec3]:
        s1, s2, s3 = self.sign
        return ((float(s1), 0.0, 0.0), (0.0, float(s2), 0.0),
                (0.0, float(s3) if self.elbow_relative else 0.0, float(s3)))

    def to_paper(self, q_hd: Vec3) -> Vec3:
        s1, s2, s3 = self.sign
        o1, o2, o3 = self.offset_rad
        q1, q2, q3 = q_hd
        return (s1 * q1 + o1, s2 * q2 + o2, s3 * (q3 + q2 if self.elbow_relative else q3) + o3)

    def to_hd(self, theta: Vec3) -> Vec3:
        """The inverse of ``to_paper``."""
        s1, s2, s3 = self.sign
        o1, o2, o3 = self.offset_rad
        q1, q2, q3abs = (theta[0] - o1) * s1, (theta[1] - o2) * s2, (theta[2] - o3) * s3
        return (q1, q2, q3abs - q2 if self.elbow_relative else q3abs)

    def torque_to_hd(self, tau: Vec3) -> Vec3:
        """τ_hd = Lᵀ τ."""
        s1, s2, s3 = self.sign
        t1, t2, t3 = tau
        return (s1 * t1, s2 * t2 + (s3 * t3 if self.elbow_relative else 0.0), s3 * t3)

    def torque_to_paper(self, tau_hd: Vec3) -> Vec3:
        """The inverse of ``torque_to_hd``: what an HD-frame torque is in the paper's frame."""
        s1, s2, s3 = self.sign
        t1, t2, t3 = tau_hd
        tau3 = s3 * t3
        return (s1 * t1, s2 * (t2 - (s3 * tau3 if self.elbow_relative else 0.0)), tau3)
