"""joint_pd: a control law for omni-hil that lives in a package of its own.

Joint-space PD toward the inverse kinematics of the reference, with the nominal model's
gravity compensation and an integral estimate d̂ of the torque that model misses:

    θ_d = f⁻¹(x_ref),   θ̇_d = J(θ_d)⁻¹ ẋ_ref   (no feed-forward near a singularity)
    τ = Kp (θ_d − θ) + Kd (θ̇_d − θ̇) + Ĝ(θ) + d̂
    d̂ ← clip(d̂ + Ki (θ_d − θ) dt, ±d_max)     (held on a joint whose command safety limited)

Registered in its pyproject.toml under the entry-point group ``omni_hil.laws`` as
``joint_pd``; ``controller.law: joint_pd`` selects it and ``controller.joint_pd`` is
``JointPdConfig`` (joint_pd.yaml). omni_hil.testing.check_law(JointPd, ...) checks it.
"""

from __future__ import annotations

import math

from pydantic import Field

from omni_hil.control import kinematics as kin
from omni_hil.control.laws import EstimateSpec, Law, LawConfig, LawInput, LawOutput

Vec3 = tuple[float, float, float]
Gains = tuple[float, float, float]


class JointPdConfig(LawConfig):
    kp_nm_per_rad: Gains = Field(description="joint stiffness per joint [N·m/rad]")
    kd_nm_s_per_rad: Gains = Field(description="joint damping per joint [N·m·s/rad]")
    ki_nm_per_rad_s: Gains = Field(description="gain of the integral estimate d̂ per joint [N·m/(rad·s)]")
    max_disturbance_nm: tuple[float, float, float] = Field(description="bound |d̂| per joint [N·m]")


def inverse_kinematics(x: Vec3, l1: float, l2: float, ly: float, lz: float) -> Vec3:
    """θ with f(θ) = x (paper Eq. 40), elbow as on the Omni; out of reach: stretched toward x."""
    px, py, pz = x[0], x[1] - ly, x[2] + lz
    reach = math.hypot(px, pz)
    d = max(math.hypot(reach, py), 1e-9)
    c = min(1.0, max(-1.0, (d * d + l1 * l1 - l2 * l2) / (2.0 * l1 * d)))
    a = math.atan2(py, reach) + math.acos(c)                  # θ2, the upper arm from horizontal
    b = math.atan2(py - l1 * math.sin(a), reach - l1 * math.cos(a))
    return (math.atan2(-px, pz), a, b + 0.5 * math.pi)        # θ3 absolute, from the downward vertical


class JointPd(Law):
    Config = JointPdConfig
    name = "joint_pd"

    def __init__(self, config: JointPdConfig, model):
        if model.gravity_nm is None:
            raise ValueError("joint_pd needs the nominal gravity coefficients (controller.pd_gravity.gravity_nm)")
        super().__init__(config, model)

    def init(self) -> Vec3:
        return (0.0, 0.0, 0.0)                                # d̂ [N·m]

    def step(self, d_hat: Vec3, inp: LawInput) -> tuple[Vec3, LawOutput]:
        c, k = self.config, self.model.kinematics
        q_d = inverse_kinematics(inp.x_ref_m, k.l1_m, k.l2_m, k.ly_m, k.lz_m)
        j = self.model.jacobian(q_d)
        j_inv, _ = kin.inverse(j)
        cond = kin.condition_frobenius(j, j_inv)
        qd_d = kin.mat_vec(j_inv, inp.xd_ref_m_s) if cond <= k.max_condition_number else (0.0, 0.0, 0.0)
        g = self.model.gravity(inp.q_rad)
        err = [q_d[i] - inp.q_rad[i] for i in range(3)]
        tau = tuple(c.kp_nm_per_rad[i] * err[i] + c.kd_nm_s_per_rad[i] * (qd_d[i] - inp.qd_rad_s[i]) + g[i] + d_hat[i]
                    for i in range(3))
        m = c.max_disturbance_nm
        new = tuple(min(max(d_hat[i] + c.ki_nm_per_rad_s[i] * err[i] * inp.dt_s, -m[i]), m[i]) for i in range(3))
        return new, LawOutput(tau, (0.0, 0.0, 0.0), cond, None)  # type: ignore[arg-type]

    def hold_integrals(self, old, new, out, command_nm, limited):
        return tuple(old[i] if limited[i] else new[i] for i in range(3))

    def estimates(self, d_hat: Vec3) -> Vec3:
        return d_hat

    def estimate_spec(self) -> EstimateSpec:
        m = self.config.max_disturbance_nm
        return EstimateSpec(("d1", "d2", "d3"), "N·m", tuple(-v for v in m), m,
                            display_unit="mN·m", display_scale=1e3)

    def state_to_dict(self, d_hat: Vec3) -> dict:
        return {"d_hat_nm": list(d_hat)}

    def state_from_dict(self, d) -> Vec3:
        return tuple(d["d_hat_nm"]) if d and "d_hat_nm" in d else self.init()  # type: ignore[return-value]
