"""The desired operational-space trajectory: the paper's x_d(t) (Eq. 42), and a smooth
blend into it from the pose the device has when the run starts."""

from __future__ import annotations

import math

from omni_hil.config import ReferenceConfig
from omni_hil.types import Vec3


def paper_trajectory(cfg: ReferenceConfig, t_s: float) -> tuple[Vec3, Vec3]:
    """(x_d, ẋ_d) of Eq. 42 at time t [m, m/s]."""
    a, k = cfg.x_amplitude_m, cfg.x_rate_per_s
    cy, cz = cfg.circle_center_yz_m
    rho, w = cfg.circle_radius_m, cfg.circle_rate_rad_s
    ex = math.exp(-k * t_s)
    cw, sw = math.cos(w * t_s), math.sin(w * t_s)
    return (a * (1.0 - ex), cy + rho * cw, cz + rho * sw), (a * k * ex, -rho * w * sw, rho * w * cw)


def _quintic(u: float) -> tuple[float, float]:
    """s(u) = 10u³ − 15u⁴ + 6u⁵ and ds/du: zero velocity and acceleration at both ends."""
    if u >= 1.0:
        return 1.0, 0.0
    if u <= 0.0:
        return 0.0, 0.0
    u2 = u * u
    return u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (1.0 - u) * (1.0 - u)


def reference(cfg: ReferenceConfig, t_s: float, x_start: Vec3) -> tuple[Vec3, Vec3]:
    """Blended reference: x_start + s(t/T)(x_d(t) − x_start), and its time derivative.

    With T = blend_s = 0 it is x_d itself (a step, as in the paper)."""
    xd, vd = paper_trajectory(cfg, t_s)
    if cfg.blend_s <= 0.0 or t_s >= cfg.blend_s:
        return xd, vd
    s, ds_du = _quintic(t_s / cfg.blend_s)
    ds = ds_du / cfg.blend_s
    x = tuple(x0 + s * (xdi - x0) for x0, xdi in zip(x_start, xd))
    v = tuple(ds * (xdi - x0) + s * vdi for x0, xdi, vdi in zip(x_start, xd, vd))
    return x, v  # type: ignore[return-value]
