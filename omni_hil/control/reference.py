"""The desired operational-space trajectory: the paper's x_d(t) (Eq. 42), and a smooth
blend into it from the pose the device has when the run starts. Both are analytic, so
the reference's velocity and acceleration are exact, not differenced."""

from __future__ import annotations

import math

from omni_hil.config import ReferenceConfig
from omni_hil.types import Vec3


def paper_trajectory_with_acceleration(cfg: ReferenceConfig, t_s: float) -> tuple[Vec3, Vec3, Vec3]:
    """(x_d, ẋ_d, ẍ_d) of Eq. 42 at time t [m, m/s, m/s²]."""
    a, k = cfg.x_amplitude_m, cfg.x_rate_per_s
    cy, cz = cfg.circle_center_yz_m
    rho, w = cfg.circle_radius_m, cfg.circle_rate_rad_s
    ex = math.exp(-k * t_s)
    cw, sw = math.cos(w * t_s), math.sin(w * t_s)
    return ((a * (1.0 - ex), cy + rho * cw, cz + rho * sw), (a * k * ex, -rho * w * sw, rho * w * cw),
            (-a * k * k * ex, -rho * w * w * cw, -rho * w * w * sw))


def paper_trajectory(cfg: ReferenceConfig, t_s: float) -> tuple[Vec3, Vec3]:
    """(x_d, ẋ_d) of Eq. 42 at time t [m, m/s]."""
    x, v, _ = paper_trajectory_with_acceleration(cfg, t_s)
    return x, v


def _quintic2(u: float) -> tuple[float, float, float]:
    """s(u) = 10u³ − 15u⁴ + 6u⁵, ds/du and d²s/du²: zero velocity and acceleration at both ends."""
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    u2 = u * u
    return (u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (1.0 - u) * (1.0 - u),
            60.0 * u * (1.0 - u) * (1.0 - 2.0 * u))


def _quintic(u: float) -> tuple[float, float]:
    """s(u) = 10u³ − 15u⁴ + 6u⁵ and ds/du: zero velocity and acceleration at both ends."""
    s, ds_du, _ = _quintic2(u)
    return s, ds_du


def reference_with_acceleration(cfg: ReferenceConfig, t_s: float, x_start: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """Blended reference: x_start + s(t/T)(x_d(t) − x_start), and its first and second time
    derivatives [m, m/s, m/s²].

    With T = blend_s = 0 it is x_d itself (a step, as in the paper)."""
    xd, vd, ad = paper_trajectory_with_acceleration(cfg, t_s)
    if cfg.blend_s <= 0.0 or t_s >= cfg.blend_s:
        return xd, vd, ad
    s, ds_du, dds_du = _quintic2(t_s / cfg.blend_s)
    ds = ds_du / cfg.blend_s
    dds = dds_du / (cfg.blend_s * cfg.blend_s)
    x = tuple(x0 + s * (xdi - x0) for x0, xdi in zip(x_start, xd))
    v = tuple(ds * (xdi - x0) + s * vdi for x0, xdi, vdi in zip(x_start, xd, vd))
    acc = tuple(dds * (xdi - x0) + 2.0 * ds * vdi + s * adi for x0, xdi, vdi, adi in zip(x_start, xd, vd, ad))
    return x, v, acc  # type: ignore[return-value]


def reference(cfg: ReferenceConfig, t_s: float, x_start: Vec3) -> tuple[Vec3, Vec3]:
    """Blended reference and its time derivative (reference_with_acceleration without ẍ)."""
    x, v, _ = reference_with_acceleration(cfg, t_s, x_start)
    return x, v
