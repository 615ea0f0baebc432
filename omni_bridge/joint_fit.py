"""The joint map from a sweep: which sign, offset and elbow convention make the device's own
tip position agree with the paper's kinematics.

The Omni reports two things about one pose: its joint angles q (the HD convention) and its
tip position p (HD_CURRENT_POSITION, mm, in its own frame). With the right joint map
(omni_bridge/joint_map.py, θ = S A q + o) the paper's forward kinematics (Eq. 40,
omni_hil/control/kinematics.py) gives that same position up to a fixed shift of frame t:

    p_mm = 1000 · f(S A q + o) + t_mm.

A wrong turret sign, a relative elbow taken for absolute or an offset shows as a mismatch
of millimetres to centimetres before any torque flows. This module decides the map from a
hand-moved sweep of (q, p) samples: for each of the 8 sign choices and each elbow
convention it fits o (3) and t (3) by least squares and keeps the best; the best rms of any
other choice (``runner_up_rms_mm``) says how clearly the sweep determines it.

The fit: t enters linearly, so for given o it is the mean of p − 1000 f (variable
projection); Levenberg-Marquardt runs on o alone with the analytic Jacobian, centred the
same way, from o = 0. f has one exact symmetry, (θ1, θ2, θ3) → (θ1 + π, π − θ2, −θ3): a
map with sign (s1, s2, s3) and offset o is indistinguishable from (s1, −s2, −s3) with
(o1 + π, π − o2, −o3). Of the two, the one with |o1| ≤ π/2 is reported (a turret mounted
the right way round); the other is the same map, not a runner-up.

Pure functions over numpy; no IO and no HD calls. The sweep must move every joint by at
least ``MIN_RANGE_RAD`` and hold at least ``MIN_SAMPLES`` samples, or the fit refuses.
"""

from __future__ import annotations

import itertools
import math
from typing import Iterable, NamedTuple

import numpy as np

from omni_hil.control.kinematics import forward
from omni_hil.control.metrics import no_negative_zero
from omni_hil.types import Vec3

from .joint_map import JointMap

MIN_SAMPLES = 20
MIN_RANGE_RAD = 0.2
JOINT_NAMES = ("turret (HD joint 1)", "shoulder (HD joint 2)", "elbow (HD joint 3)")
ELBOWS = ("absolute", "relative")
_MAX_ITER = 40


class Geometry(NamedTuple):
    """The kinematics section's lengths [m], as forward() takes them."""

    l1_m: float
    l2_m: float
    ly_m: float
    lz_m: float

    @classmethod
    def from_kinematics(cls, k) -> "Geometry":
        """From cfg.kinematics (anything with l1_m, l2_m, ly_m, lz_m)."""
        return cls(float(k.l1_m), float(k.l2_m), float(k.ly_m), float(k.lz_m))


class Fit(NamedTuple):
    sign: tuple[int, int, int]
    offset_rad: Vec3                # wrapped into (−π, π]
    hd_elbow: str                   # "absolute" or "relative"
    frame_offset_mm: Vec3           # t: p_device = 1000 f(θ) + t
    rms_mm: float                   # sqrt(mean |residual|²) over the samples
    max_mm: float                   # largest |residual|
    n: int                          # samples
    runner_up_rms_mm: float         # best rms of any other sign/elbow choice (inf: none)

    def joint_map(self) -> JointMap:
        return JointMap(self.sign, self.offset_rad, self.hd_elbow == "relative")


def wrap_angle(x):
    """Into (−π, π]."""
    return math.pi - np.mod(math.pi - np.asarray(x, dtype=float), 2.0 * math.pi)


def pose_error_mm(jmap: JointMap, geometry: Geometry, frame_offset_mm: Vec3,
                  q_hd: Vec3, position_mm: Vec3) -> float:
    """|1000 f(jmap.to_paper(q)) + t − p| [mm] for one sample."""
    g = geometry
    x = forward(jmap.to_paper(tuple(float(v) for v in q_hd)), g.l1_m, g.l2_m, g.ly_m, g.lz_m)
    return math.sqrt(sum((1000.0 * xi + ti - pi) ** 2
                         for xi, ti, pi in zip(x, frame_offset_mm, position_mm)))


# --------------------------------------------------------------------------- numpy kinematics
def _forward_mm(theta: np.ndarray, g: Geometry) -> np.ndarray:
    """1000 f(θ) for θ (N, 3) → (N, 3) [mm]; Eq. 40 as kinematics.forward."""
    s, c = np.sin(theta), np.cos(theta)
    reach = g.l1_m * c[:, 1] + g.l2_m * s[:, 2]
    return 1000.0 * np.stack((-s[:, 0] * reach,
                              g.l1_m * s[:, 1] - g.l2_m * c[:, 2] + g.ly_m,
                              c[:, 0] * reach - g.lz_m), axis=1)


def _jacobian_mm(theta: np.ndarray, g: Geometry) -> np.ndarray:
    """1000 ∂f/∂θ (N, 3, 3) [mm/rad]; as kinematics.jacobian."""
    s, c = np.sin(theta), np.cos(theta)
    s1, s2, s3 = s.T
    c1, c2, c3 = c.T
    reach = g.l1_m * c2 + g.l2_m * s3
    zero = np.zeros_like(s1)
    j = np.stack((np.stack((-c1 * reach, s1 * g.l1_m * s2, -s1 * g.l2_m * c3), axis=1),
                  np.stack((zero, g.l1_m * c2, g.l2_m * s3), axis=1),
                  np.stack((-s1 * reach, -c1 * g.l1_m * s2, c1 * g.l2_m * c3), axis=1)), axis=1)
    return 1000.0 * j


def _base(q: np.ndarray, sign: tuple[int, int, int], relative: bool) -> np.ndarray:
    """S A q (N, 3): θ less the offset."""
    a = q.copy()
    if relative:
        a[:, 2] = q[:, 1] + q[:, 2]
    return a * np.asarray(sign, dtype=float)


def _solve(base: np.ndarray, p: np.ndarray, g: Geometry) -> tuple[np.ndarray, np.ndarray, float]:
    """LM on the offsets, t projected out. → (o, t, sum of squared residuals)."""

    def residual(o):
        e = _forward_mm(base + o, g) - p
        t = -e.mean(axis=0)
        r = e + t
        return r, t, float(np.einsum("ij,ij->", r, r))

    o = np.zeros(3)
    r, t, cost = residual(o)
    lam = 1e-3
    for _ in range(_MAX_ITER):
        jac = _jacobian_mm(base + o, g)
        jac = (jac - jac.mean(axis=0)).reshape(-1, 3)      # ∂r/∂o with t = t*(o)
        jtj = jac.T @ jac
        grad = jac.T @ r.reshape(-1)
        improved = False
        while lam < 1e12:
            try:
                step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-9), -grad)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            r_new, t_new, cost_new = residual(o + step)
            if cost_new <= cost:
                o, r, t = o + step, r_new, t_new
                converged = cost - cost_new <= 1e-12 * (cost + 1e-12) or np.max(np.abs(step)) < 1e-10
                cost = cost_new
                lam = max(lam / 3.0, 1e-12)
                improved = True
                break
            lam *= 4.0
        if not improved or converged:
            break
    return o, t, cost


def _canonical(sign: tuple[int, int, int], o: np.ndarray) -> tuple[tuple[int, int, int], np.ndarray]:
    """Of the two equivalent maps (the symmetry in the module docstring), the one with |o1| ≤ π/2."""
    o = wrap_angle(o)
    if abs(o[0]) > math.pi / 2:
        sign = (sign[0], -sign[1], -sign[2])
        o = wrap_angle(np.array([o[0] - math.pi, math.pi - o[1], -o[2]]))
    return sign, o


# --------------------------------------------------------------------------- the fit
def fit_joint_map(q_hd, position_mm, geometry: Geometry,
                  elbows: Iterable[str] = ELBOWS) -> Fit:
    """The sign, offset, elbow convention and frame offset that best explain the sweep.

    q_hd (N, 3) HD joint angles [rad], position_mm (N, 3) HD_CURRENT_POSITION [mm]. Every
    sign combination and each elbow convention in ``elbows`` is fitted; the best is
    returned with the best rms of any other choice. ValueError when the sweep cannot
    determine the map (too few samples, a joint that did not move, bad shapes)."""
    q = np.asarray(q_hd, dtype=float)
    p = np.asarray(position_mm, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3 or p.shape != q.shape:
        raise ValueError(f"q_hd and position_mm must both be (N, 3); got {q.shape} and {p.shape}")
    n = q.shape[0]
    if n < MIN_SAMPLES:
        raise ValueError(f"{n} samples are too few to fit the joint map; need at least {MIN_SAMPLES}")
    if not (np.isfinite(q).all() and np.isfinite(p).all()):
        raise ValueError("the sweep holds a non-finite angle or position")
    ranges = np.ptp(q, axis=0)
    for name, rng in zip(JOINT_NAMES, ranges):
        if rng < MIN_RANGE_RAD:
            raise ValueError(f"the {name} moved only {rng:.3f} rad in the sweep; move it through at least "
                             f"{MIN_RANGE_RAD} rad (better: most of its range) to determine the map")
    elbows = tuple(elbows)
    if not elbows or any(e not in ELBOWS for e in elbows):
        raise ValueError(f"elbows must be a non-empty selection of {ELBOWS}; got {elbows}")
    g = Geometry(*(float(v) for v in geometry))
    if not (g.l1_m > 0 and g.l2_m > 0):
        raise ValueError(f"link lengths must be positive; got {g}")

    best_by_map: dict[tuple, tuple[float, np.ndarray, np.ndarray]] = {}
    for elbow in dict.fromkeys(elbows):
        for sign in itertools.product((1, -1), repeat=3):
            o, t, cost = _solve(_base(q, sign, elbow == "relative"), p, g)
            key_sign, o = _canonical(sign, o)
            key = (key_sign, elbow)
            if key not in best_by_map or cost < best_by_map[key][0]:
                best_by_map[key] = (cost, o, t)
    ranked = sorted(best_by_map.items(), key=lambda kv: kv[1][0])
    (sign, elbow), (cost, o, _t) = ranked[0]
    jm = JointMap(sign, tuple(float(v) for v in o), elbow == "relative")
    # the residual of the reported (canonical) map, with its own t
    e = _forward_mm(_base(q, sign, jm.elbow_relative) + o, g) - p
    t = -e.mean(axis=0)
    norms = np.linalg.norm(e + t, axis=1)
    runner_up = math.sqrt(ranked[1][1][0] / n) if len(ranked) > 1 else math.inf
    return Fit(sign=tuple(int(s) for s in sign), offset_rad=jm.offset_rad, hd_elbow=elbow,
               frame_offset_mm=tuple(float(v) for v in t),
               rms_mm=float(math.sqrt(np.mean(norms ** 2))), max_mm=float(norms.max()), n=n,
               runner_up_rms_mm=float(runner_up))


def fit_to_yaml(fit: Fit) -> str:
    """The ``joint_map`` block for bridge.devices[].joint_map, with a comment line on the fit."""

    def vec(v, digits):
        return "[" + ", ".join(no_negative_zero(float(x), f"{{:.{digits}f}}") for x in v) + "]"

    return (f"# fitted to n = {fit.n} samples: rms {fit.rms_mm:.3f} mm, max {fit.max_mm:.3f} mm; "
            f"next best map rms {fit.runner_up_rms_mm:.3f} mm\n"
            "joint_map:\n"
            f"  sign: [{', '.join(str(int(s)) for s in fit.sign)}]\n"
            f"  offset_rad: {vec(fit.offset_rad, 6)}\n"
            f"  hd_elbow: {fit.hd_elbow}\n"
            f"  frame_offset_mm: {vec(fit.frame_offset_mm, 3)}\n")
