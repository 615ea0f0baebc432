"""``omni-hil identify LOG [LOG ...] [--validate LOG] --out DIR``: the unit's dynamics from
its own logs, by weighted least squares on the regressor (omni_hil.control.regressor).

From each log: the encoder counts of every state, and the torque the device applied over
each period: the command the next state names (applied_cmd_seq), held from its arrival
(applied_cmd_latency_ns after the state) to the next state, the previous one before it.
Periods whose closing state says the device zeroed (WATCHDOG), clamped (CLAMPED) or
faulted, or that follow a gap in the sequence, are left out, with a margin of the
filter's length around them.

Then: a zero-phase Butterworth low-pass (scipy.signal.filtfilt) on θ and on τ alike, θ̇
and θ̈ by central differences of the filtered θ; a joint's equation where it moves slower
than --min-speed is left out (Coulomb friction switches there, smeared by the filter). A
log with too few samples of some joint moving that fast cannot be used: it says which
joint and which parameters only that joint's motion shows.

The fit is weighted least squares with bounds (scipy.optimize.lsq_linear: friction ≥ 0,
M's diagonal terms and the gravity terms ≥ 0), each joint's rows weighted by the inverse
of its residual's spread in a first pass. The arm's lengths are the config's (kinematics,
not identified): k is fitted as (l1 / g) g3 (regressor.tied_k), so the twin has the
config's l1 and l2; a second fit with k free gives the l1 the torques alone would imply,
for the report. Each parameter's standard error comes from σ²(AᵀWA)⁻¹; cond(Y) is that of
the weighted regressor, columns scaled to unit norm. No twin is written unless the fit
determines every parameter: cond(Y) at most Options.max_cond and every standard error at
most Options.max_relative_standard_error of the parameter's nominal value. M(θ) is
checked positive definite over the fitting poses and a grid of the joint ranges.

One module of some 430 lines, over the 400 of the others: the method above, in its order
(read, prepare, check the motion, fit, residuals, the twin and its figures), reads top to
bottom; the command's report is omni_hil.commands.identify."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from omni_hil.config import OmniConfig, emulator_or_default, load_config
from omni_hil.control import regressor
from omni_hil.protocol import wire
from omni_hil.recording.logs import LogError, LogInfo, iter_io, read_info
from omni_hil.tools.excite import nominal_parameters


class IdentifyError(Exception):
    """A log that cannot be used, or data that cannot identify: one line for the user."""


@dataclass
class Samples:
    """The usable samples of one or more logs, at the states' times."""

    t_s: np.ndarray            # (N,)
    q: np.ndarray              # (N, 3) filtered [rad]
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray            # (N, 3) filtered applied torque [N·m]
    rows: np.ndarray           # (N, 3) bool: joint j's equation of sample n is used (the joint moves)
    sources: list[str] = field(default_factory=list)


def read_log(info: LogInfo) -> dict[str, np.ndarray]:
    """Per state (in seq order): seq, time, θ, the torque applied over the period that
    ends at it, and whether that period is usable."""
    cfg = info.config
    rad = 2.0 * math.pi / cfg.device.counts_per_rev
    states: dict[int, wire.StateMsg] = {}
    commands: dict[int, tuple[float, float, float]] = {}
    for msg, cmd in iter_io(info):
        states[msg.seq] = msg
        if cmd is not None:
            commands[cmd.answers_seq] = cmd.torque_nm if cmd.enable else (0.0, 0.0, 0.0)
    if len(states) < 10:
        raise IdentifyError(f"{info.path}: {len(states)} states: too few to identify from")
    seqs = np.array(sorted(states))
    period_ns = cfg.loop.period_ns
    n = len(seqs)
    t = np.array([states[s].device_time_ns for s in seqs], dtype=np.int64)
    q = np.array([states[s].counts for s in seqs], dtype=float) * rad
    tau = np.zeros((n, 3))
    ok = np.zeros(n, dtype=bool)
    bad_flags = wire.FLAG_WATCHDOG | wire.FLAG_CLAMPED
    for i in range(1, n):
        st, prev = states[seqs[i]], states[seqs[i - 1]]
        if seqs[i] != seqs[i - 1] + 1 or st.flags & bad_flags or st.faults or prev.faults:
            continue
        new = commands.get(st.applied_cmd_seq)
        if new is None:
            continue
        # the command arrived `lat` after the state it answers; the period began at state
        # seqs[i - 1]: before the arrival the previous command held
        lat, behind = st.applied_cmd_latency_ns, seqs[i - 1] - st.applied_cmd_seq
        frac = (min(max((lat - behind * period_ns) / period_ns, 0.0), 1.0)
                if lat is not None and lat >= 0 else 0.0)
        old = commands.get(st.applied_cmd_seq - 1, new) if frac > 0 else new
        tau[i] = (1.0 - frac) * np.array(new) + frac * np.array(old)
        ok[i] = True
    return {"seq": seqs, "t_s": (t - t[0]) * 1e-9, "q": q, "tau_interval": tau, "ok": ok,
            "dt_s": period_ns * 1e-9}


def prepare(raw: dict[str, np.ndarray], cutoff_hz: float, min_speed_rad_s: float, source: str) -> Samples:
    """Filtered θ, θ̇, θ̈ and τ at the states' times, on the usable stretches only."""
    from scipy.signal import butter, filtfilt

    dt = raw["dt_s"]
    nyq = 0.5 / dt
    if not 0 < cutoff_hz < nyq:
        raise IdentifyError(f"filter cutoff {cutoff_hz} Hz must be below the log's Nyquist rate {nyq:g} Hz")
    b, a = butter(4, cutoff_hz / nyq)
    pad = 3 * max(len(a), len(b))
    ok = raw["ok"]
    out = {k: [] for k in ("t", "q", "qd", "qdd", "tau")}
    # stretches of consecutive usable periods
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2]):
        lo = start - 1                       # the state that opens the first usable period
        if stop - lo < 4 * pad + 10:
            continue
        q = raw["q"][lo:stop]
        # τ at a state's time: the mean of the periods on either side of it
        ti = raw["tau_interval"][lo:stop]    # ti[k]: the period ending at state lo + k
        tau = np.empty_like(q)
        tau[:-1] = 0.5 * (ti[:-1] + ti[1:])
        tau[0] = ti[1]
        tau[-1] = ti[-1]
        qf = filtfilt(b, a, q, axis=0)
        tf = filtfilt(b, a, tau, axis=0)
        qd = np.gradient(qf, dt, axis=0)
        qdd = np.gradient(qd, dt, axis=0)
        keep = slice(2 * pad, len(q) - 2 * pad)
        out["t"].append(raw["t_s"][lo:stop][keep])
        for k, v in (("q", qf), ("qd", qd), ("qdd", qdd), ("tau", tf)):
            out[k].append(v[keep])
    if not out["t"]:
        raise IdentifyError(f"{source}: no stretch of usable periods long enough to filter")
    arrays = {k: np.concatenate(v) for k, v in out.items()}
    # a joint's equation near its reversals is left out: Coulomb friction switches there,
    # and the filter smears the switch over tens of milliseconds
    rows = np.abs(arrays["qd"]) >= min_speed_rad_s
    return Samples(arrays["t"], arrays["q"], arrays["qd"], arrays["qdd"], arrays["tau"], rows, [source])


def _joints(js: list[int]) -> str:
    return ("joint " if len(js) == 1 else "joints ") + ", ".join(str(j + 1) for j in js)


def check_motion(s: Samples, min_speed_rad_s: float, min_samples: int) -> None:
    """Refuse samples in which some joint moves at min_speed_rad_s or faster fewer than
    min_samples times: they cannot identify that joint's own parameters."""
    counts = s.rows.sum(axis=0)
    lacking = [j for j in range(3) if counts[j] < min_samples]
    if not lacking:
        return
    peaks = np.abs(s.qd).max(axis=0)
    params = [n for j in lacking for n in regressor.joint_only(j)]
    raise IdentifyError(
        f"{', '.join(s.sources)}: samples where each joint moves at {min_speed_rad_s:g} rad/s or faster "
        f"(--min-speed): {', '.join(str(int(n)) for n in counts)} of {len(s.t_s)}, {min_samples} needed per "
        f"joint; {_joints(lacking)} at most {', '.join(f'{peaks[j]:.2g}' for j in lacking)} rad/s, so "
        f"{'this log' if len(s.sources) == 1 else 'these logs'} cannot identify {', '.join(params)}. A slow "
        f"motion (the paper's law's) identifies no twin: run an excitation (omni-hil excite)")


def merge(parts: list[Samples]) -> Samples:
    return Samples(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("t_s", "q", "qd", "qdd", "tau", "rows")),
                   sources=[s for p in parts for s in p.sources])


def _lower_bounds(offsets: bool) -> np.ndarray:
    lo = np.full(len(regressor.names(offsets)), -np.inf)
    for name in ("m11_const", "m22", "m33", "k", "g2", "g3", "b1", "b2", "b3", "f1", "f2", "f3"):
        lo[regressor.names(offsets).index(name)] = 0.0
    return lo


def fit(s: Samples, tanh_velocity_rad_s: float, offsets: bool = False,
        k_per_g3: float | None = None) -> dict[str, Any]:
    """Weighted, bounded least squares; the parameters with their standard errors.
    ``k_per_g3``: fit k as this times g3 (regressor.tied_k: the arm's l1 / g), not as a
    parameter of its own; None: k free."""
    from scipy.optimize import lsq_linear

    names = regressor.names(offsets)
    y = regressor.regressor(s.q, s.qd, s.qdd, tanh_velocity_rad_s, offsets)      # (N, 3, P)
    npar = y.shape[2]
    # p = T r: r the fitted parameters, T ties k to g3
    t = np.eye(npar)
    ik, ig3 = names.index("k"), names.index("g3")
    if k_per_g3 is not None:
        t[ik, ig3] = k_per_g3
        t = np.delete(t, ik, axis=1)
    yr = y @ t                                 # (N, 3, R)
    nr = t.shape[1]
    weights = np.ones(3)
    lo = _lower_bounds(offsets) if k_per_g3 is None else np.delete(_lower_bounds(offsets), ik)
    used = s.rows.reshape(-1)
    for _ in range(2):                        # 1: unweighted; 2: each joint by 1/σ of its residual
        a = (yr * weights[None, :, None]).reshape(-1, nr)[used]
        b = (s.tau * weights[None, :]).reshape(-1)[used]
        scale = np.linalg.norm(a, axis=0)
        scale[scale == 0] = 1.0
        sol = lsq_linear(a / scale, b, bounds=(lo * scale, np.full(nr, np.inf)), method="bvls")
        r = sol.x / scale
        p = t @ r
        res = np.where(s.rows, s.tau - np.einsum("nij,j->ni", y, p), np.nan)
        sigma = np.nanstd(res, axis=0)
        weights = 1.0 / np.where(sigma > 0, sigma, 1.0)
    an = a / scale
    dof = max(a.shape[0] - nr, 1)
    s2 = float(np.sum((b - a @ r) ** 2) / dof)
    try:
        cov_r = s2 * np.linalg.inv(an.T @ an) / np.outer(scale, scale)
        se = np.sqrt(np.clip(np.diag(t @ cov_r @ t.T), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(npar, np.nan)
    return {"p": p, "se": se, "cond": float(np.linalg.cond(an)), "weights": weights.tolist(),
            "samples": int(len(s.t_s)), "equations": int(used.sum()),
            "equations_per_joint": [int(n) for n in s.rows.sum(axis=0)], "names": names,
            "k_per_g3": k_per_g3}


def residuals(s: Samples, p: np.ndarray, tanh_velocity_rad_s: float, offsets: bool = False) -> dict[str, Any]:
    pred = np.einsum("nij,j->ni", regressor.regressor(s.q, s.qd, s.qdd, tanh_velocity_rad_s, offsets), p)
    res = np.where(s.rows, s.tau - pred, np.nan)       # over the equations the fit uses
    tau = np.where(s.rows, s.tau, np.nan)
    n = s.rows.sum(axis=0)                             # a joint with none (a slow validation log): NaN
    rms_tau = np.sqrt(np.where(n > 0, np.nansum(tau ** 2, axis=0) / np.maximum(n, 1), np.nan))
    rms_res = np.sqrt(np.where(n > 0, np.nansum(res ** 2, axis=0) / np.maximum(n, 1), np.nan))
    return {"residual_rms_nm": rms_res.tolist(), "torque_rms_nm": rms_tau.tolist(),
            "relative_error": (rms_res / np.where(rms_tau > 0, rms_tau, np.nan)).tolist(),
            "relative_error_all": float(np.sqrt(np.nanmean(res ** 2)) / np.sqrt(np.nanmean(tau ** 2))),
            "predicted": pred}


def workspace_grid(cfg: OmniConfig, n: int = 9) -> np.ndarray:
    d = cfg.device
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(d.joint_min_rad, d.joint_max_rad)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    elbow = g[:, 2] - g[:, 1]
    return g[(elbow >= d.elbow_min_rad) & (elbow <= d.elbow_max_rad)]


@dataclass
class Options:
    cutoff_hz: float = 6.0
    min_speed_rad_s: float = 0.1      # a joint's equation is used where it moves at least this fast
    offsets: bool = False
    min_samples_per_joint: int = 50   # fewer samples of a joint moving that fast: the log cannot be used
    # the twin is written only from a fit that determines every parameter: cond(Y) at most
    # this, and each parameter's standard error at most this fraction of its nominal value
    max_cond: float = 100.0
    max_relative_standard_error: float = 0.10
    # the parameters a plant of the emulator's form needs positive (gravity, coupling, the
    # diagonal inertias) must be this many standard errors above zero: a value positive by
    # noise alone (an arm with no gravity, the tests' fake) places no mass
    min_positive_z: float = 3.0


# what regressor.plant_from_base divides by or takes a root of: positive, beyond the noise
MUST_BE_POSITIVE = ("g2", "g3", "k", "m22", "m33")


def load(paths: list[Path], opts: Options, what: str = "fitting") -> tuple[Samples, OmniConfig]:
    parts, cfg = [], None
    for path in paths:
        try:
            info = read_info(path)
        except LogError as exc:       # it names the file
            raise IdentifyError(str(exc)) from None
        cfg = cfg or info.config
        parts.append(prepare(read_log(info), opts.cutoff_hz, opts.min_speed_rad_s, str(path)))
    if cfg is None:
        raise IdentifyError(f"no {what} log given")
    s = merge(parts)
    if what == "fitting":          # a validation log identifies nothing: a slow one is only judged
        check_motion(s, opts.min_speed_rad_s, opts.min_samples_per_joint)
    elif not s.rows.any():
        raise IdentifyError(f"{', '.join(s.sources)}: no sample where a joint moves at {opts.min_speed_rad_s:g} "
                            f"rad/s or faster (--min-speed): nothing to validate on")
    return s, cfg


def _tanh_velocity(cfg: OmniConfig) -> float:
    """v_s of the friction model the fit uses: the config's emulator's, else the default's."""
    return emulator_or_default(cfg).friction.tanh_velocity_rad_s


def nominal(cfg: OmniConfig, offsets: bool = False) -> np.ndarray:
    """The base parameters of the config's emulated plant (else the shipped default's), each
    zero one the shipped default's: the scale each standard error is judged against."""
    p = nominal_parameters(cfg, offsets)
    return np.where(p != 0.0, p, nominal_parameters(load_config("default"), offsets))


def undetermined(f: dict[str, Any], scale: np.ndarray, opts: Options) -> dict[str, float]:
    """The parameters the fit does not determine: standard error above
    opts.max_relative_standard_error of the nominal value (offsets are not judged: the twin
    has none)."""
    out = {}
    for n, e, s in zip(f["names"], f["se"], np.abs(scale)):
        if n in regressor.OFFSETS or s == 0.0:
            continue
        rel = e / s if np.isfinite(e) else math.inf
        if rel > opts.max_relative_standard_error:
            out[n] = float(rel)
    return out


def _not_significantly_positive(f: dict[str, Any], opts: Options) -> str:
    """'g3 0.0001 ± 0.0002 N·m, ...' for each parameter of MUST_BE_POSITIVE not
    opts.min_positive_z standard errors above zero; '' when none."""
    out = []
    for n in MUST_BE_POSITIVE:
        i = f["names"].index(n)
        v, e = float(f["p"][i]), float(f["se"][i])
        if not (np.isfinite(e) and v > opts.min_positive_z * e):
            out.append(f"{n} {v:.3g} ± {e:.2g}")
    return ", ".join(out)


def _no_twin_reason(f: dict[str, Any], weak: dict[str, float], opts: Options) -> str | None:
    """Why the fit is not good enough for a twin, or None."""
    why = []
    if not f["cond"] <= opts.max_cond:
        why.append(f"cond(Y) is {f['cond']:.0f} (at most {opts.max_cond:g})")
    if weak:
        pct = ", ".join(f"{v * 100:.0f}" if v >= 0.1 else f"{v * 100:.1f}" for v in weak.values())
        why.append(f"the standard errors of {', '.join(weak)} are {pct} % of their nominal values "
                   f"(at most {opts.max_relative_standard_error * 100:g} %)")
    if not why:
        return None
    return (f"the fitting logs do not determine the dynamics: {'; '.join(why)}. Their motion does not show "
            f"these parameters (a slow one, such as the paper's law's, does not): run an excitation (omni-hil excite)")


def like_plant(cfg: OmniConfig) -> dict[str, Any]:
    """The plant the twin is mapped like: the config's emulated plant (else the shipped
    default's), with the config's geometry: the emulated arm's lengths, or for a config
    without an emulator (a real unit's) its kinematics, the lengths the controller uses."""
    like = emulator_or_default(cfg).plant.model_dump()
    if cfg.emulator is None:
        like.update(l1_m=cfg.kinematics.l1_m, l2_m=cfg.kinematics.l2_m)
    return like


def identify(logs: list[Path], validate: list[Path], opts: Options = Options()) -> dict[str, Any]:
    """Everything identify reports (and what it needs to write the twin)."""
    fitting, cfg = load(logs, opts)
    vs = _tanh_velocity(cfg)
    like = like_plant(cfg)
    # the arm's lengths are the config's (its kinematics): k is fitted as l1 g3 / g
    f = fit(fitting, vs, opts.offsets, regressor.tied_k(like))
    free = fit(fitting, vs, opts.offsets)     # k free: what l1 the torques alone would say
    k_free, g3_free = (float(free["p"][free["names"].index(n)]) for n in ("k", "g3"))
    geometry = {"l1_m": like["l1_m"], "l2_m": like["l2_m"],
                "l1_from_torques_m": like["gravity_mps2"] * k_free / g3_free if g3_free > 0 else None}
    fit_res = residuals(fitting, f["p"], vs, opts.offsets)
    val = None
    if validate:
        vsamples, _ = load(validate, opts, "validation")
        val = residuals(vsamples, f["p"], vs, opts.offsets)
        val["samples"] = int(len(vsamples.t_s))
    poses = np.concatenate([fitting.q, workspace_grid(cfg)])
    min_eig = regressor.min_eigenvalue(f["p"], poses)
    p_nominal = nominal(cfg, opts.offsets)
    weak = undetermined(f, p_nominal, opts)
    mapped, mapping_error = None, None
    no_twin = _no_twin_reason(f, weak, opts)
    if no_twin is None:
        flat = _not_significantly_positive(f, opts)
        if flat:
            mapping_error = no_twin = (f"{flat}: not {opts.min_positive_z:g} standard errors above zero, and no plant "
                                       f"of the emulator's form has them so (an arm without gravity is not an Omni)")
    if no_twin is None:
        try:
            mapped = regressor.plant_from_base(f["p"], like, vs)
        except regressor.MappingError as exc:
            mapping_error = no_twin = str(exc)
    return {"config": cfg, "fit": f, "fitting": fitting, "fit_residuals": fit_res, "validation": val,
            "validation_samples": vsamples if validate else None,
            "mass_matrix_min_eigenvalue": min_eig, "mass_matrix_positive_definite": bool(min_eig > 0),
            "nominal": p_nominal, "undetermined": weak, "geometry": geometry,
            "twin": mapped, "mapping_error": mapping_error, "no_twin_reason": no_twin, "options": opts}


# ------------------------------------------------------------------------------ outputs
def summary(r: dict[str, Any]) -> dict[str, Any]:
    """identification.json's body."""
    f, o = r["fit"], r["options"]
    params = {n: {"value": float(v), "standard_error": float(e), "unit": regressor.UNITS[n],
                  "relative_standard_error": float(e / abs(v)) if v else None, "nominal": float(nom),
                  "determined": n not in r["undetermined"]}
              for n, v, e, nom in zip(f["names"], f["p"], f["se"], r["nominal"])}
    strip = lambda d: None if d is None else {k: v for k, v in d.items() if k != "predicted"}   # noqa: E731
    peaks = np.abs(r["fitting"].qd).max(axis=0)
    return {"parameters": params, "cond_Y": f["cond"], "samples": f["samples"],
            "equations_per_joint": f["equations_per_joint"], "peak_speed_rad_s": peaks.tolist(),
            "joint_weights": f["weights"],
            "fitting": strip(r["fit_residuals"]), "validation": strip(r["validation"]),
            "sources": r["fitting"].sources, "mass_matrix_min_eigenvalue": r["mass_matrix_min_eigenvalue"],
            "mass_matrix_positive_definite": r["mass_matrix_positive_definite"],
            "geometry": r["geometry"], "undetermined": r["undetermined"],
            "twin": r["twin"], "no_twin_reason": r["no_twin_reason"], "mapping_error": r["mapping_error"],
            "options": {"cutoff_hz": o.cutoff_hz, "min_speed_rad_s": o.min_speed_rad_s, "offsets": o.offsets,
                        "min_samples_per_joint": o.min_samples_per_joint, "max_cond": o.max_cond,
                        "max_relative_standard_error": o.max_relative_standard_error},
            "conditioning": ("good" if f["cond"] <= o.max_cond else "poor: the motion excites some parameters "
                             "little; their standard errors say which (omni-hil excite designs a better motion)")}


def write_twin(r: dict[str, Any], path: Path) -> None:
    """A config fragment: the emulator's plant and friction sections, identified."""
    import yaml

    body = {"extends": "default.yaml",
            "emulator": {"plant": r["twin"]["plant"], "friction": r["twin"]["friction"],
                         "mismatch": {"payload_kg": 0.0}}}
    g = r["geometry"]
    head = ("# omni-hil identify: this unit's plant, identified from its logs "
            f"({', '.join(Path(s).name for s in r['fitting'].sources)}).\n"
            "# The dynamics are the identified base parameters (identification.json); the split of\n"
            "# masses and inertias among links and rotors is one choice of many with the same torques.\n"
            f"# l1_m {g['l1_m']:g} and l2_m {g['l2_m']:g} are the config's geometry, not identified (the fit\n"
            "# takes k = l1 g3 / g with this l1): the twin moves no length.\n")
    path.write_text(head + yaml.safe_dump(body, sort_keys=False), encoding="utf-8")


def draw(r: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    sets = [("fitting", r["fitting"], r["fit_residuals"])]
    if r["validation"] is not None:
        sets.append(("validation", r["validation_samples"], r["validation"]))
    for name, s, res in sets:
        fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex="col")
        order = np.argsort(s.t_s, kind="stable")
        for j in range(3):
            ax = axes[j][0]
            ax.plot(s.tau[order, j] * 1e3, ".", ms=1.5, label="measured (applied)")
            ax.plot(res["predicted"][order, j] * 1e3, ".", ms=1.5, label="predicted Y·p")
            ax.set_ylabel(f"τ{j + 1} [mN·m]")
            axr = axes[j][1]
            axr.plot((s.tau[order, j] - res["predicted"][order, j]) * 1e3, ".", ms=1.5, color="tab:red")
            axr.set_ylabel(f"residual {j + 1} [mN·m]")
            axr.set_title(f"rms {res['residual_rms_nm'][j] * 1e3:.2f} mN·m ({res['relative_error'][j] * 100:.1f} %)",
                          fontsize=9)
        axes[0][0].legend(loc="upper right", fontsize=8)
        axes[2][0].set_xlabel("usable sample")
        axes[2][1].set_xlabel("usable sample")
        fig.suptitle(f"identify: measured against predicted torque ({name} data)")
        fig.tight_layout()
        p = out / f"identify_{name}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        written.append(p)
    return written
