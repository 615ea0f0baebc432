"""The paper's law (Eq. 9, 19-22), in discrete time at the loop rate: robust feedback on
the auxiliary error r, with the Jacobian's lengths φ̂ adapted and projected."""

from __future__ import annotations

from typing import NamedTuple

from omni_hil.control import kinematics as kin
from omni_hil.config import KinematicsConfig, RobustAdaptiveConfig
from omni_hil.control.laws.base import EstimateSpec, Law, LawInput, LawOutput, Vec2
from omni_hil.control.faults import Fault
from omni_hil.types import Vec3, ZERO3

NAME = "robust_adaptive"


class RobustAdaptiveState(NamedTuple):
    started: bool
    r0: Vec3                 # r(0), so that τ(0) = 0
    int_r: Vec3              # ∫r dt, up to the previous cycle [rad]
    int_sgn_r: Vec3          # ∫Sgn(r) dt, up to the previous cycle [s]
    phi_hat_m: Vec2          # φ̂_j = estimates of (l1, l2) [m]


def init(cfg: RobustAdaptiveConfig) -> RobustAdaptiveState:
    return RobustAdaptiveState(False, ZERO3, ZERO3, ZERO3, cfg.phi_hat0_m)


def _sgn(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def _proj(mu: float, phi: float, lo: float, hi: float) -> float:
    """Eq. 22: the update is stopped only when it would push φ̂ out across a bound."""
    if (phi <= lo and mu < 0.0) or (phi >= hi and mu > 0.0):
        return 0.0
    return mu


def step(cfg: RobustAdaptiveConfig, kcfg: KinematicsConfig, state: RobustAdaptiveState,
         q: Vec3, qd: Vec3, e: Vec3, xd_ref: Vec3, dt_s: float) -> tuple[RobustAdaptiveState, LawOutput]:
    """One cycle. τ_k uses the integrals up to cycle k−1 (left rectangle), so τ_0 = 0
    exactly; φ̂ is advanced by forward Euler and clipped to its bounds (discrete Eq. 22)."""
    phi = state.phi_hat_m
    j_hat = kin.jacobian(q, phi[0], phi[1])
    j_inv, _det = kin.inverse(j_hat)
    cond = kin.condition_frobenius(j_hat, j_inv)
    if not (cond <= kcfg.max_condition_number):  # also catches inf and NaN
        return state, LawOutput(ZERO3, ZERO3, cond, Fault.SINGULAR_JACOBIAN)

    al = cfg.alpha_per_s
    v = (xd_ref[0] + al[0] * e[0], xd_ref[1] + al[1] * e[1], xd_ref[2] + al[2] * e[2])
    w = kin.mat_vec(j_inv, v)
    r = (w[0] - qd[0], w[1] - qd[1], w[2] - qd[2])

    r0 = state.r0 if state.started else r
    ir, isg = state.int_r, state.int_sgn_r
    k, g, b, unit = cfg.k, cfg.gamma_per_s, cfg.beta, cfg.torque_unit_nm
    tau = (
        unit * ((k[0] + 1.0) * (r[0] - r0[0] + g[0] * ir[0]) + b[0] * isg[0]),
        unit * ((k[1] + 1.0) * (r[1] - r0[1] + g[1] * ir[1]) + b[1] * isg[1]),
        unit * ((k[2] + 1.0) * (r[2] - r0[2] + g[2] * ir[2]) + b[2] * isg[2]),
    )

    # Adaptation, Eq. 20-21: dφ̂/dt = proj{Γ W_jᵀ e}, forward Euler, clipped to the bounds.
    (w00, w01), (w10, w11), (w20, w21) = kin.regressor(q, qd)
    gam, lo, hi = cfg.adaptation_gain, cfg.phi_min_m, cfg.phi_max_m
    mu0 = gam[0] * (w00 * e[0] + w10 * e[1] + w20 * e[2])
    mu1 = gam[1] * (w01 * e[0] + w11 * e[1] + w21 * e[2])
    p0 = min(max(phi[0] + dt_s * _proj(mu0, phi[0], lo[0], hi[0]), lo[0]), hi[0])
    p1 = min(max(phi[1] + dt_s * _proj(mu1, phi[1], lo[1], hi[1]), lo[1]), hi[1])

    new_state = RobustAdaptiveState(
        True,
        r0,
        (ir[0] + r[0] * dt_s, ir[1] + r[1] * dt_s, ir[2] + r[2] * dt_s),
        (isg[0] + _sgn(r[0]) * dt_s, isg[1] + _sgn(r[1]) * dt_s, isg[2] + _sgn(r[2]) * dt_s),
        (p0, p1),
    )
    return new_state, LawOutput(tau, r, cond, None)


def freeze_integrals(old: RobustAdaptiveState, new: RobustAdaptiveState, r: Vec3, torque_raw_nm: Vec3,
                     torque_cmd_nm: Vec3, limited: tuple[bool, bool, bool]) -> RobustAdaptiveState:
    """Anti-windup by conditional integration: on a joint whose command was limited
    (slew or saturation), keep ∫r and ∫Sgn(r) where they were if this cycle's increment
    would push the law's torque further past the limit. The increment of the integral
    part, u[(K+I)γ r + β Sgn(r)] dt, has the sign of r; the excess, τ_raw − τ_cmd, says
    which way the limit lies. φ̂ is not touched: it adapts kinematics, not effort."""
    if not (limited[0] or limited[1] or limited[2]):
        return new
    ir, isg = list(new.int_r), list(new.int_sgn_r)
    for i in range(3):
        excess = torque_raw_nm[i] - torque_cmd_nm[i]
        if limited[i] and r[i] * excess > 0.0:
            ir[i], isg[i] = old.int_r[i], old.int_sgn_r[i]
    return new._replace(int_r=(ir[0], ir[1], ir[2]), int_sgn_r=(isg[0], isg[1], isg[2]))


class RobustAdaptive(Law):
    """The Law interface (laws/base.py) over the functions above."""

    Config = RobustAdaptiveConfig
    name = NAME
    config: RobustAdaptiveConfig

    def init(self) -> RobustAdaptiveState:
        return init(self.config)

    def step(self, state: RobustAdaptiveState, inp: LawInput) -> tuple[RobustAdaptiveState, LawOutput]:
        return step(self.config, self.model.kinematics, state, inp.q_rad, inp.qd_rad_s, inp.e_m, inp.xd_ref_m_s,
                    inp.dt_s)

    def hold_integrals(self, old, new, out, command_nm, limited):
        return freeze_integrals(old, new, out.r, out.torque_nm, command_nm, limited)

    def estimates(self, state: RobustAdaptiveState) -> Vec2:
        return state.phi_hat_m

    def estimate_spec(self) -> EstimateSpec:
        c = self.config
        return EstimateSpec(("l1", "l2"), "m", c.phi_min_m, c.phi_max_m, ("l1_m", "l2_m"), "mm", 1e3, "phi_hat")

    def state_to_dict(self, s: RobustAdaptiveState) -> dict:
        return {"started": s.started, "r0": list(s.r0), "int_r": list(s.int_r), "int_sgn_r": list(s.int_sgn_r),
                "phi_hat_m": list(s.phi_hat_m)}

    def state_from_dict(self, d: dict | None) -> RobustAdaptiveState:
        if not d or "phi_hat_m" not in d:
            return self.init()
        return RobustAdaptiveState(d["started"], tuple(d["r0"]), tuple(d["int_r"]), tuple(d["int_sgn_r"]),
                                   tuple(d["phi_hat_m"]))  # type: ignore[arg-type]
