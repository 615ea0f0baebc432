"""``omni-hil bench``'s figures as rows beside their targets: what omni_hil.tools.bench
measured (its ``run`` or ``profile``), turned into the table it prints. The daemon against
the floor over the interleaved pairs (``pair_ratios``), the derived figures (misses per 10k,
the ratios, the recording's cost, the soak's memory growth) and one function of rows per
section (a. to h.), then the table (``print_table``). Pure functions of the measurements;
nothing here starts a process."""

from __future__ import annotations

import collections
import math
import statistics
from typing import Any


def _per10k(s: dict) -> float:
    return s["deadline_misses"] / max(1, s["cycles"]) * 10_000


def pair_ratios(ps: list[dict[str, Any]]) -> dict[str, Any]:
    """The daemon against the floor over the pairs: misses pooled over all cycles, the
    latency percentiles as the median of each run's, and each pair's own ratios."""
    def pooled(side: str) -> float:
        return sum(p[side]["deadline_misses"] for p in ps) / max(1, sum(p[side]["cycles"] for p in ps)) * 10_000

    def measured(side: str, pct: str) -> list[float]:
        """The runs' percentiles; a run whose device side applied none of its commands has
        none (NaN in process, null once through JSON), and is left out."""
        return [v for p in ps if (v := p[side]["latency_us"][pct]) is not None and v == v]

    def median(side: str, pct: str) -> float:
        v = measured(side, pct)
        return statistics.median(v) if v else math.nan

    r: dict[str, Any] = {"pairs": len(ps)}
    for side in ("standin", "daemon"):
        r[side] = {"misses_per_10k": pooled(side), "p50_us": median(side, "p50"), "p99_us": median(side, "p99"),
                   "faults": sum(len(p[side]["faults"]) for p in ps),
                   "runs_without_latency": len(ps) - len(measured(side, "p50")),
                   # which (the pairs' directories are gone when the bench ends)
                   "fault_reasons": sorted({str(f["reason"]) for p in ps for f in p[side]["faults"]})}
    f, d = r["standin"], r["daemon"]
    # no miss on either side: the ratio is 1 (nothing to tell them apart); none on the floor's only: inf
    r["ratio"] = {"misses": (d["misses_per_10k"] / f["misses_per_10k"] if f["misses_per_10k"]
                             else 1.0 if not d["misses_per_10k"] else math.inf),
                  "p50": d["p50_us"] / f["p50_us"], "p99": d["p99_us"] / f["p99_us"]}
    r["each"] = [{"standin_per_10k": _per10k(p["standin"]), "daemon_per_10k": _per10k(p["daemon"]),
                  "p50": _over(p["daemon"]["latency_us"]["p50"], p["standin"]["latency_us"]["p50"]),
                  "p99": _over(p["daemon"]["latency_us"]["p99"], p["standin"]["latency_us"]["p99"])} for p in ps]
    return r


def _over(a: float | None, b: float | None) -> float:
    """a / b, NaN where either has no figure (None once through JSON, or 0)."""
    return a / b if a and b else math.nan


def _f(v: Any, fmt: str = "{:.0f}") -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def _lat(d: dict) -> str:
    return f"{_f(d.get('p50'))} / {_f(d.get('p99'))} / {_f(d.get('max'))}"


def _faults(summary: dict) -> str:
    """'none', or the count of each fault reason: '2 stale_input, 1 deadline_misses'."""
    counts = collections.Counter(f["reason"] for f in summary["faults"])
    return ", ".join(f"{n} {reason}" for reason, n in counts.items()) or "none"


def _growth_mb(rss: list) -> float | None:
    if len(rss) < 3:
        return None
    first = [kb for t, kb in rss if t >= min(10.0, rss[-1][0] / 2)][:3]
    return (statistics.mean(kb for _, kb in rss[-3:]) - statistics.mean(first)) / 1024.0 if first else None


Row = tuple[str, str, str]     # figure, measured value, target


def report(r: dict[str, Any]) -> tuple[list[Row], dict[str, Any]]:
    """Rows (figure, value, target) and the derived figures."""
    derived: dict[str, Any] = {}
    rows = _echo_rows(r["echo"]["100"], r["echo"]["1000"], derived)
    for name, ps in (("100 Hz", r["pairs_100"]), ("1 kHz", r["pairs_1k"])):
        rows += _pair_rows(name, pair_ratios(ps), derived)
    for name, loop, echo in (("100 Hz", r["loop_100"], r["echo"]["100"]), ("1 kHz", r["loop_1k"], r["echo"]["1000"])):
        rows += _loop_rows(name, loop, echo, derived)
    rows += _scheduling_rows(r["scheduling"]) + _compute_rows(r["compute"])
    rows += _recording_rows(r["loop_1k"], r["loop_1k_norec"], derived)
    if "replay" in r:
        rows.append(("f. replay", f"{r['replay']['cycles_per_s']:,.0f} cycles/s"
                     + ("" if r["replay"]["identical"] else " (DIVERGED)"), "≥ 20,000, identical"))
    tr = r["tracking"]
    rows.append(("g. tracking rms, 100 Hz / 1 kHz (sim) mm", f"{tr['100'] * 1e3:.4f} / {tr['1000'] * 1e3:.4f}",
                 "1 kHz lower"))
    for hz, b in r.get("bridge", {}).items():
        rows += _bridge_rows(hz, b)
    if "soak" in r:
        rows += _soak_rows(r["soak"], derived)
    return rows, derived


def _echo_rows(e100: dict, e1k: dict, derived: dict[str, Any]) -> list[Row]:
    floor10k = e1k["over_period"] / max(1, e1k["sent"]) * 10_000
    derived["echo_over_1ms_per_10k"] = floor10k
    return [("a. echo 100 Hz, RTT p50/p99/max µs", _lat(e100), ""),
            ("a. echo 1 kHz, RTT p50/p99/max µs", _lat(e1k), ""),
            ("a. echo 1 kHz: round trips over 1 ms (per 10k)", f"{e1k['over_period']} ({floor10k:.1f})",
             "not the daemon's rule (b's stand-in is)")]


def _pair_rows(name: str, pr: dict[str, Any], derived: dict[str, Any], section: str = "b") -> list[Row]:
    """The daemon against the stand-in in its place (the floor), over interleaved pairs."""
    f, d, x = pr["standin"], pr["daemon"], pr["ratio"]
    derived[f"floor_ratios_{name}"] = x
    target = ("" if section != "b" else "misses ≤ 1.5×, p50 ≤ 1.15×, p99 ≤ 1.5×, no fault" if name == "1 kHz"
              else "0 misses, p50 ≤ 1.25×, no fault")
    each = "; ".join(f"{e['standin_per_10k']:.0f}/{e['daemon_per_10k']:.0f}" for e in pr["each"])
    return [(f"{section}. {name} floor (stand-in) and daemon: misses per 10k, latency p50, p99 µs",
             f"{f['misses_per_10k']:.1f}, {_f(f['p50_us'])}, {_f(f['p99_us'])} | "
             f"{d['misses_per_10k']:.1f}, {_f(d['p50_us'])}, {_f(d['p99_us'])}", f"{pr['pairs']} pairs: {each} per 10k"),
            (f"{section}. {name} daemon ÷ floor: misses, p50, p99; faults",
             f"{x['misses']:.2f}×, {x['p50']:.2f}×, {x['p99']:.2f}×; {d['faults']}"
             + (f" ({', '.join(d['fault_reasons'])})" if d["fault_reasons"] else ""), target)]


def _loop_rows(name: str, l: dict, e: dict, derived: dict[str, Any]) -> list[Row]:
    """One full loop (b) against the echo at its rate; the targets are the 1 kHz loop's."""
    target = name == "1 kHz"
    per10k = l["deadline_misses"] / max(1, l["cycles"]) * 10_000
    derived[f"misses_per_10k_{name}"] = per10k
    by_kind = l.get("deadline_misses_by_kind") or {}
    ratio = _over(l["latency_us"]["p50"], e["p50"])
    ratio99 = _over(l["latency_us"]["p99"], e["p99"])
    derived[f"latency_ratio_p50_{name}"] = ratio
    return [(f"b. loop {name}: reply latency p50/p99/max µs", _lat(l["latency_us"]), "p99 ≤ 1000" if target else ""),
            (f"b. loop {name}: period p50/p99/max µs", _lat(l.get("period_us", {})), ""),
            (f"b. loop {name}: cycles, misses (per 10k), gaps, faults re-armed",
             f"{l['cycles']}, {l['deadline_misses']} ({per10k:.1f}), {l['seq_gaps']}, {_faults(l)}",
             "no fault; the misses against the floor's: above" if target else ""),
            (f"b. loop {name}: misses by kind", ", ".join(f"{n} {k}" for k, n in by_kind.items() if n) or "none",
             "after_next_tick: the reply came after the device's next tick" if target else ""),
            (f"b. loop {name}: latency ÷ bare echo, p50 and p99", f"{ratio:.2f}×, {ratio99:.2f}×",
             "the echo has no device side: the stand-in is the floor" if target else "")]


def _scheduling_rows(sc: dict) -> list[Row]:
    return [("c. naive sleep: drift ms, lateness p50/p99/max µs",
             f"{sc['naive']['drift_ms']:.1f}, {_lat(sc['naive']['late_us'])}", ""),
            ("c. Pacer: drift ms, lateness p50/p99/max µs, skipped",
             f"{sc['pacer']['drift_ms']:.2f}, {_lat(sc['pacer']['late_us'])}, {sc['pacer']['skipped']}", "")]


def _compute_rows(c: dict) -> list[Row]:
    z = c["lockstep_over_zenoh_x"]
    return [("d. control step p50/p99/max µs", _lat(c["step_us"]), "p50 ≤ 30"),
            ("d. lock-step in process, 100 Hz", f"{c['lockstep_in_process_x']:.0f}× real time", "≥ 100×"),
            ("d. lock-step over Zenoh, 100 Hz: loop (end to end)",
             f"{z['loop']:.1f}× ({z['end_to_end']:.1f}×) real time", "≥ 10×")]


def _recording_rows(l1k: dict, l1kn: dict, derived: dict[str, Any]) -> list[Row]:
    on, off = l1k["latency_us"]["p99"], l1kn["latency_us"]["p99"]
    cost = (on - off) / off if on and off else math.nan
    derived["recording_cost_p99"] = cost
    return [("e. 1 kHz p99 latency, recording on / off µs", f"{_f(on)} / {_f(off)} ({cost:+.0%})", "≤ +10%"),
            ("e. recording, bytes per cycle (1 kHz)", f"{l1k['mcap_bytes'] / max(1, l1k['cycles']):.0f}", "")]


def _bridge_rows(hz: str, b: dict) -> list[Row]:
    if "skipped" in b:
        return [(f"h. bridge (fake HD) {hz} Hz", f"not run: {b['skipped']}", "")]
    br = b.get("bridge", {})
    per10k = 1e4 * b["deadline_misses"] / max(1, b["cycles"])
    return _pair_rows(f"bridge {hz} Hz", pair_ratios(b["pairs"]), {}, "h") + [
            (f"h. bridge {hz} Hz: servo callback p50/p99/max µs, overruns",
             f"{_lat(br.get('callback_us', {}))}, {br.get('callback_overruns', '?')} of {br.get('callbacks', '?')}",
             "p99 well under 1000"),
            (f"h. bridge {hz} Hz: loop cycles, misses (per 10k), gaps, faults re-armed",
             f"{b['cycles']}, {b['deadline_misses']} ({per10k:.1f}), {b['seq_gaps']}, {_faults(b)}", "")]


def _soak_rows(s: dict, derived: dict[str, Any]) -> list[Row]:
    g = _growth_mb(s["rss_kb"])
    derived["soak_memory_growth_mb"] = g
    return [("soak 100 Hz: minutes running, misses, faults re-armed",
             f"{s['cycles'] / s['rate_hz'] / 60:.1f}, {s['deadline_misses']}, {_faults(s)}", "no fault"),
            ("soak: daemon memory growth (with its recorder)", _f(g, "{:.2f} MB"), "≤ 5 MB")]


def print_table(rows: list[Row], title: str = "omni-hil bench") -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title)
    t.add_column("figure")
    t.add_column("measured", justify="right")
    t.add_column("target")
    for row in rows:
        t.add_row(*row)
    Console().print(t)


def profile_rows(s: dict[str, Any]) -> list[Row]:
    from omni_hil.daemon.profile import CYCLE_STAGES, MAIN_STAGES

    p = s["profile"]
    rows: list[Row] = [(f"{name} p50/p99/max µs", _lat(p[name]), f"{p[name]['count']} calls")
                       for name in CYCLE_STAGES + MAIN_STAGES]
    rows.append(("main thread busy (GIL held off the receive thread)", f"{_f(p['main_busy_per_s_us'])} µs per s", ""))
    per10k = s["deadline_misses"] / max(1, s["cycles"]) * 10_000
    rows.append(("loop: cycles, misses (per 10k), reply latency p50/p99 µs",
                 f"{s['cycles']}, {s['deadline_misses']} ({per10k:.1f}), {_f(s['latency_us']['p50'])} / "
                 f"{_f(s['latency_us']['p99'])}", "profiling adds its own cost"))
    return rows
