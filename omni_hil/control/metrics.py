"""Run metrics, accumulated cycle by cycle from the control step's diagnostics.

One accumulator serves every way of running the loop (sim now; daemon and log analysis
later), so a figure means the same thing wherever it is printed. Memory is bounded: the
error window is a ring of the last ``error_window_s`` of cycles.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from omni_hil.config import OmniConfig
from omni_hil.control.cycle import Diagnostics
from omni_hil.types import Vec3


class ErrorWindow:
    """‖e‖² of the last ``loop.error_window_s`` of cycles, and the rms and largest ‖e‖ over it."""

    def __init__(self, cfg: OmniConfig):
        self._w: deque[float] = deque(maxlen=max(1, round(cfg.loop.error_window_s * cfg.loop.rate_hz)))

    def add(self, e: Vec3) -> None:
        self._w.append(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])

    def __len__(self) -> int:
        return len(self._w)

    def rms(self) -> float:
        w = self._w
        return math.sqrt(sum(w) / len(w)) if w else math.nan

    def max(self) -> float:
        return math.sqrt(max(self._w)) if self._w else math.nan


class SummaryAccumulator:
    def __init__(self, cfg: OmniConfig):
        self.cfg = cfg
        self.rate_hz = cfg.loop.rate_hz
        self._window = ErrorWindow(cfg)
        self.cycles = 0
        self.t_last_s = 0.0
        self.max_abs_torque_nm = [0.0, 0.0, 0.0]
        self.after_blend = 0
        self.saturated_after_blend = 0
        from omni_hil.control import laws

        law = laws.make(cfg)
        self.tracks_reference = law.tracks_reference            # the law declares what the table shows
        self.estimate_spec = law.estimate_spec()                # None: a law without estimates
        n = 0 if self.estimate_spec is None else len(self.estimate_spec.names)
        self.phi_min = [math.inf] * n
        self.phi_max = [-math.inf] * n
        self.phi_final: tuple[float, ...] | None = None
        self.faults: list[dict[str, Any]] = []

    def add(self, d: Diagnostics) -> None:
        self.cycles += 1
        self.t_last_s = d.t_s
        self._window.add(d.e_m)
        for i in range(3):
            a = abs(d.torque_nm[i])
            if a > self.max_abs_torque_nm[i]:
                self.max_abs_torque_nm[i] = a
        if d.t_s >= self.cfg.reference.blend_s:
            self.after_blend += 1
            self.saturated_after_blend += d.saturated
        if self.estimate_spec is not None:
            phi, lo, hi = d.phi_hat_m, self.phi_min, self.phi_max
            for i in range(min(len(lo), len(phi))):
                lo[i] = min(lo[i], phi[i])
                hi[i] = max(hi[i], phi[i])
            self.phi_final = d.phi_hat_m
        if d.new_fault is not None:
            self.faults.append({"cycle": d.cycle, "t_s": d.t_s, "reason": d.new_fault})

    def result(self) -> dict[str, Any]:
        w = self._window
        rms, mx = w.rms(), w.max()
        spec = self.estimate_spec
        adaptive = self.phi_final is not None
        bounded = adaptive and spec.lower is not None and spec.upper is not None
        return {
            "law": self.cfg.controller.law,
            "tracks_reference": self.tracks_reference,
            "duration_s": self.cycles / self.rate_hz,
            "rate_hz": self.rate_hz,
            "cycles": self.cycles,
            "error_window_s": len(w) / self.rate_hz,
            "rms_error_m": rms,
            "max_abs_error_m": mx,
            "max_abs_torque_nm": list(self.max_abs_torque_nm),
            "saturated_fraction": (self.saturated_after_blend / self.after_blend) if self.after_blend else 0.0,
            "phi_hat_final": list(self.phi_final) if adaptive else None,
            "phi_hat_min": list(self.phi_min) if adaptive else None,
            "phi_hat_max": list(self.phi_max) if adaptive else None,
            "phi_hat_within_bounds": (all(lo <= mn and mx <= hi for lo, hi, mn, mx in zip(
                spec.lower, spec.upper, self.phi_min, self.phi_max)) if bounded else None),
            "estimates": None if spec is None else {
                "names": list(spec.names), "unit": spec.unit, "label": spec.label,
                "display_unit": spec.display_unit or spec.unit, "display_scale": spec.display_scale},
            "faults": list(self.faults),
        }


def json_safe(obj: Any) -> Any:
    """JSON has no NaN or Inf: such floats (percentiles of an empty series, ...) become null."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def estimate_display(s: dict[str, Any]) -> tuple[str, float]:
    """(unit, scale) the estimates of a summary are shown in (summary's ``estimates``)."""
    e = s.get("estimates") or {}
    if "display_unit" not in e:
        return ("mm", 1e3) if s.get("law") == "robust_adaptive" else ("", 1.0)   # a summary before plugins
    return e["display_unit"] or "", e["display_scale"]


# The labels' column of the tables sim, demo and analyze print (format_table, format_timing,
# and the lines cli.py adds under them: `speed`, `stall`), so that their values line up.
LABEL_WIDTH = 24


def no_negative_zero(v: float, fmt: str) -> str:
    """fmt of v, where a negative value that rounds to zero shows as zero: 0.000, not -0.000."""
    return fmt.format(0.0 if fmt.format(abs(v)) == fmt.format(0.0) else v)


def format_table(s: dict[str, Any]) -> str:
    """A short human-readable table of a summary, with the rows the run's law declared
    (``Law.tracks_reference``, ``Law.estimate_spec``; recorded in the summary): the error
    against x_ref only for a law that tracks it, the estimates under the law's own label
    and unit, their bounds only where it has them."""

    def vec(v: Any, scale: float = 1.0, fmt: str = "{:.4g}") -> str:
        return "—" if v is None else "[" + ", ".join(no_negative_zero(x * scale, fmt) for x in v) + "]"

    def num(v: Any, scale: float, fmt: str) -> str:
        """A scalar, or a dash where the run has none (null in summary.json: no cycle ran,
        e.g. a fault at the first one)."""
        return "—" if v is None or v != v else no_negative_zero(v * scale, fmt)

    faults = ", ".join(f"{f['reason']} at {f['t_s']:.2f} s" for f in s["faults"]) or "none"
    rows = [("law", s["law"]),
            ("duration", f"{s['duration_s']:g} s, {s['cycles']} cycles at {s['rate_hz']:g} Hz")]
    if s.get("tracks_reference", True):
        rows += [(f"rms error (last {s['error_window_s']:g} s)", num(s["rms_error_m"], 1e3, "{:.4f} mm")),
                 (f"max error (last {s['error_window_s']:g} s)", num(s["max_abs_error_m"], 1e3, "{:.4f} mm"))]
    else:
        rows.append(("error against x_ref", f"— ({s['law']} tracks a reference of its own)"))
    rows += [("max |torque|", vec(s["max_abs_torque_nm"], 1e3, "{:.1f}") + " mN·m"),
             ("saturated after blend", num(s["saturated_fraction"], 100, "{:.2f} %"))]
    est = s.get("estimates")
    if est is None and s.get("phi_hat_final") is not None:     # a summary before `estimates`: the paper's law
        est = {"label": "phi_hat", "names": []}
    if est is not None:
        unit, scale = estimate_display(s)
        label = est.get("label", "estimates")
        names = f" ({', '.join(est['names'])})" if est.get("names") else ""
        rows.append((f"{label}{names} final", vec(s["phi_hat_final"], scale, "{:.3f}") + (f" {unit}" if unit else "")))
        if s.get("phi_hat_within_bounds") is not None:
            rows.append((f"{label} within bounds", str(s["phi_hat_within_bounds"])))
    rows.append(("faults", faults))
    width = max([LABEL_WIDTH] + [len(k) for k, _ in rows])
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def format_timing(s: dict[str, Any]) -> str:
    """The timing rows of a daemon's summary (or of analyze's metrics of its log); a dash
    for a figure the run or the log has not got (a replay has no deadline; a log without
    the daemon's status, no stalls)."""

    def pct(d: dict | None) -> str:
        if not d or d.get("p50") is None:
            return "—"
        return f"p50 {d['p50']:.0f}  p99 {d['p99']:.0f}  max {d['max']:.0f} µs"

    def count(v: Any) -> str:
        return "—" if v is None else str(v)

    gap, st = s.get("max_sample_gap_ms"), s.get("stalls")
    rows = [("deadline misses", count(s.get("deadline_misses"))), ("sequence gaps", count(s.get("seq_gaps"))),
            ("largest sample gap", "—" if gap is None else f"{gap:.1f} ms"),
            ("stalls ridden through", "—" if st is None else (f"{st['count']} (longest {st['max_ms']:.1f} ms, "
                                                              f"{st['watchdog_zeroed']} zeroed by the device)")),
            ("reply latency", pct(s.get("latency_us"))), ("compute", pct(s.get("compute_us")))]
    return "\n".join(f"  {k:<{LABEL_WIDTH}}  {v}" for k, v in rows)
