"""The classical baseline: operational-space PD with gravity compensation from a nominal
model, τ = Jᵀ(Kp e + Kd (ẋ_ref − J θ̇)) + Ĝ(θ). It has no state."""

from __future__ import annotations

import math

from omni_hil.control import kinematics as kin
from omni_hil.config import KinematicsConfig, PdGravityConfig
from omni_hil.control.laws.base import Law, LawInput, LawOutput
from omni_hil.types import Vec3, ZERO3

NAME = "pd_gravity"


def gravity_nm(coeffs: tuple[float, float], q: Vec3) -> Vec3:
    """The nominal model's gravity torque Ĝ(θ) = (0, g2 cos θ2, g3 sin θ3) [N·m]."""
    g2, g3 = coeffs
    return (0.0, g2 * math.cos(q[1]), g3 * math.sin(q[2]))


def step(cfg: PdGravityConfig, kcfg: KinematicsConfig, q: Vec3, qd: Vec3, e: Vec3, xd_ref: Vec3) -> LawOutput:
    """J uses the nominal lengths; no inverse."""
    j = kin.jacobian(q, kcfg.l1_m, kcfg.l2_m)
    xdot = kin.mat_vec(j, qd)
    kp, kd = cfg.kp_n_per_m, cfg.kd_n_s_per_m
    f = tuple(kp[i] * e[i] + kd[i] * (xd_ref[i] - xdot[i]) for i in range(3))
    t = kin.mat_t_vec(j, f)  # type: ignore[arg-type]
    g = gravity_nm(cfg.gravity_nm, q)
    return LawOutput((t[0], t[1] + g[1], t[2] + g[2]), ZERO3, math.nan, None)


class PdGravity(Law):
    """The Law interface (laws/base.py): no state, no estimates."""

    Config = PdGravityConfig
    name = NAME
    config: PdGravityConfig

    def step(self, state: None, inp: LawInput) -> tuple[None, LawOutput]:
        return None, step(self.config, self.model.kinematics, inp.q_rad, inp.qd_rad_s, inp.e_m, inp.xd_ref_m_s)
