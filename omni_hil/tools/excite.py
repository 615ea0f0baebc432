"""``omni-hil excite``: design an excitation trajectory (controller.law: excitation) for
identification, and write it as a config fragment that extends the given config.

The design: Fourier coefficients (a few harmonics per joint) that minimise the condition
number of the stacked regressor Y (omni_hil.control.regressor, columns scaled to unit
norm) along the trajectory, subject to: every joint within its range less a margin, the
elbow θ3 − θ2 within its range less the margin, joint speeds below a fraction of
safety.max_joint_velocity_rad_s, and the torque the nominal plant would need below a
fraction of safety.torque_limit_nm. A penalty method over scipy's Powell search, from
seeded random starts: the same inputs give the same design."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from omni_hil.config import OmniConfig, emulator_or_default
from omni_hil.control import regressor
from omni_hil.control.laws.excitation import ExcitationConfig, trajectory


@dataclass(frozen=True)
class Design:
    """What the design may use, and the margins it keeps."""

    duration_s: float = 60.0
    harmonics: int = 5
    base_frequency_hz: float = 0.1
    ramp_s: float = 3.0
    joint_margin_rad: float = 0.12
    speed_fraction: float = 0.3           # of safety.max_joint_velocity_rad_s
    torque_fraction: float = 0.6          # of safety.torque_limit_nm
    torque_rms_goal_nm: float = 0.004     # each joint's torque should stand this far above the noise floor
    kp_nm_per_rad: tuple[float, float, float] = (0.6, 0.8, 0.6)
    kd_nm_s_per_rad: tuple[float, float, float] = (0.012, 0.015, 0.012)
    starts: int = 4
    evaluations_per_start: int = 1500     # Powell's maxfev: the search's length, and its progress's unit
    seed: int = 1
    sample_hz: float = 20.0


def _config(cfg: OmniConfig, d: Design, coeffs: np.ndarray) -> ExcitationConfig:
    h = d.harmonics
    c = coeffs.reshape(2, 3, h)
    center = cfg.emulator.initial_q_rad if cfg.emulator is not None else cfg.require("bridge").inkwell_theta_rad
    return ExcitationConfig(kp_nm_per_rad=d.kp_nm_per_rad, kd_nm_s_per_rad=d.kd_nm_s_per_rad,
                            center_rad=tuple(center), base_frequency_hz=d.base_frequency_hz, ramp_s=d.ramp_s,
                            duration_s=d.duration_s, sine_rad=c[0].tolist(), cosine_rad=c[1].tolist())


def check(cfg: OmniConfig, d: Design) -> None:
    """A ValueError, one line, when no trajectory of d can exist (a --duration shorter than
    its two ramps), before any search."""
    from pydantic import ValidationError

    from omni_hil.config import format_validation_error

    try:
        _config(cfg, d, np.zeros(2 * 3 * d.harmonics))
    except ValidationError as err:
        raise ValueError(format_validation_error(err).removeprefix("<root>: ")) from None


def nominal_parameters(cfg: OmniConfig, offsets: bool = False) -> np.ndarray:
    """The base parameters of the config's emulated plant (else the shipped default's)."""
    emu = emulator_or_default(cfg)
    return regressor.base_from_plant(emu.plant.model_dump(), emu.friction.model_dump(), emu.mismatch.payload_kg,
                                     offsets)


def evaluate(cfg: OmniConfig, d: Design, ec: ExcitationConfig, p_nominal: np.ndarray) -> dict[str, Any]:
    """cond(Y), the peaks, and how far each limit is exceeded (0: within)."""
    t = np.arange(0.0, d.duration_s, 1.0 / d.sample_hz)
    q, qd, qdd = trajectory(ec, t)
    vs = emulator_or_default(cfg).friction.tanh_velocity_rad_s
    y3 = regressor.regressor(q, qd, qdd, vs)                     # (N, 3, P), once per evaluation
    y = y3.reshape(-1, y3.shape[2])
    norms = np.linalg.norm(y, axis=0)
    cond = float(np.linalg.cond(y / np.where(norms > 0, norms, 1.0))) if np.all(norms > 0) else math.inf
    tau = np.einsum("nij,j->ni", y3, p_nominal)
    dev, s = cfg.device, cfg.safety
    lo, hi = np.array(dev.joint_min_rad) + d.joint_margin_rad, np.array(dev.joint_max_rad) - d.joint_margin_rad
    elbow = q[:, 2] - q[:, 1]
    over = {
        "joints": float(np.max(np.maximum(q - hi, lo - q).clip(0))),
        "elbow": float(max((elbow - (dev.elbow_max_rad - d.joint_margin_rad)).max(initial=0),
                           ((dev.elbow_min_rad + d.joint_margin_rad) - elbow).max(initial=0), 0.0)),
        "speed": float(np.max((np.abs(qd) - d.speed_fraction * s.max_joint_velocity_rad_s).clip(0))),
        "torque": float(np.max((np.abs(tau) - d.torque_fraction * np.array(s.torque_limit_nm)).clip(0))),
    }
    rigid = p_nominal.copy()
    rigid[8:] = 0.0                     # the torque the motion itself needs, without the friction
    tau_rigid = np.einsum("nij,j->ni", y3, rigid)
    return {"cond": cond, "torque_rms_nm": np.sqrt(np.mean(tau_rigid ** 2, axis=0)).tolist(),
            "peak_speed_rad_s": np.abs(qd).max(axis=0).tolist(),
            "peak_torque_nm": np.abs(tau).max(axis=0).tolist(), "q_min_rad": q.min(axis=0).tolist(),
            "q_max_rad": q.max(axis=0).tolist(), "over": over, "within_limits": all(v == 0 for v in over.values())}


def design(cfg: OmniConfig, d: Design = Design(),
           progress: Callable[[int, int], None] | None = None) -> tuple[ExcitationConfig, dict[str, Any]]:
    """The designed trajectory and its evaluation. progress(done, total), if given, after
    each evaluation of the search: ``total`` is d.starts × d.evaluations_per_start, and a
    start that ends early jumps ``done`` to its end (done == total at the last)."""
    from scipy.optimize import minimize

    p_nom = nominal_parameters(cfg)
    rng = np.random.default_rng(d.seed)
    n = 2 * 3 * d.harmonics
    per, total = d.evaluations_per_start, d.starts * d.evaluations_per_start
    evaluations = [0, 0]             # the start's index, its evaluations so far

    def cost(x: np.ndarray) -> float:
        if progress is not None:
            evaluations[1] += 1
            progress(evaluations[0] * per + min(evaluations[1], per), total)
        e = evaluate(cfg, d, _config(cfg, d, x), p_nom)
        o = e["over"]
        # well conditioned, and every joint's torque well above the noise floor (a joint that
        # barely moves is identified by its small torques alone, relative to that floor)
        weak = sum(max(0.0, math.log10(d.torque_rms_goal_nm / max(v, 1e-9))) for v in e["torque_rms_nm"])
        return (math.log10(e["cond"]) + weak
                + 100.0 * (o["joints"] + o["elbow"] + o["speed"] / 10.0 + o["torque"] * 10.0))

    best = None
    for i in range(d.starts):
        evaluations[:] = [i, 0]
        x0 = rng.normal(0.0, 0.08, n) / np.tile(np.arange(1, d.harmonics + 1), 6)
        res = minimize(cost, x0, method="Powell", options={"maxfev": per, "xtol": 1e-4, "ftol": 1e-6})
        if best is None or res.fun < best.fun:
            best = res
        if progress is not None:
            progress((i + 1) * per, total)
    assert best is not None
    ec = _config(cfg, d, best.x)
    ev = evaluate(cfg, d, ec, p_nom)
    if not ev["within_limits"]:     # shrink until it is (excite writes no design outside its limits)
        for _ in range(30):
            best.x *= 0.95
            ec = _config(cfg, d, best.x)
            ev = evaluate(cfg, d, ec, p_nom)
            if ev["within_limits"]:
                break
    return ec, ev


def write(path: Path, config_ref: str, ec: ExcitationConfig, ev: dict[str, Any],
          overrides: dict[str, Any] | None = None) -> None:
    """The config fragment: extends config_ref (with the design's --set overrides in it),
    and runs the excitation law with the design."""
    import yaml

    body: dict[str, Any] = {"extends": config_ref}
    for dotted, value in (overrides or {}).items():
        node = body
        *parents, leaf = dotted.split(".")
        for k in parents:
            node = node.setdefault(k, {})
        node[leaf] = value
    body.setdefault("controller", {}).update({"law": "excitation", "excitation": ec.model_dump(mode="json")})
    head = (f"# omni-hil excite: an excitation trajectory for `omni-hil identify`. cond(Y) {ev['cond']:.1f};\n"
            f"# peak speeds {', '.join(f'{v:.2f}' for v in ev['peak_speed_rad_s'])} rad/s; peak nominal torques "
            f"{', '.join(f'{v * 1e3:.0f}' for v in ev['peak_torque_nm'])} mN·m.\n"
            f"# Run it for {ec.duration_s:g} s: omni-hil run --config {path.name} (or sim --duration {ec.duration_s:g})\n")
    path.write_text(head + yaml.safe_dump(body, sort_keys=False, width=110), encoding="utf-8")
