"""``omni-hil compare``: runs side by side, from their logs alone.

Each RUN is a log (.mcap) or a run directory holding one. A run is read whole: its first
file and, when the recorder rotated, the continuations beside it (``stem-001.mcap`` ...)
in order, as one scan, so the figures cover the whole run as the run's own summary did. A
continuation named on its own is read alone. A directory with more than one run in it
(two daemon starts into one --out, a what-if beside its log) is refused: name the file.

The metrics are analyze's (``analyze.LogScan``, the summary accumulator over the recorded
cycles), so sim, demo and daemon logs compare alike and each column equals its run's
summary.json. The config differences come from each log's recorded config (metadata
``omni_hil.config``, as loaded: fields a log predates take today's defaults and a note says
so), as dotted paths whose value differs from the first run's.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from omni_hil.control.metrics import json_safe, no_negative_zero
from omni_hil.recording.logs import LogError, LogInfo, iter_messages, read_info
from omni_hil.tools.analyze import REAL_TIME_KIND, SCAN_TOPICS, LogScan


class CompareError(Exception):
    """A RUN that is not a log or a run directory: one line for the user."""


# --------------------------------------------------------------------------- reading runs
@dataclass
class Run:
    name: str
    given: Path
    files: list[Path]
    info: LogInfo              # the first file's, with truncation and end of the whole run
    metrics: dict[str, Any]
    series: dict[str, np.ndarray]
    notes: list[str] = field(default_factory=list)


def _continuations(first: Path) -> list[tuple[int, Path]]:
    """The rotation's later files beside ``first`` (``stem-NNN.mcap``), by index."""
    pattern = re.compile(re.escape(first.stem) + r"-(\d{3,})\.mcap")
    out = []
    for p in first.parent.iterdir():
        m = pattern.fullmatch(p.name)
        if m and p.is_file():
            out.append((int(m.group(1)), p))
    return sorted(out)


def _info(path: Path) -> LogInfo:
    try:
        return read_info(path)
    except LogError as exc:
        raise CompareError(str(exc)) from None


def run_files(path: Path) -> tuple[list[Path], list[str]]:
    """The files of the run ``path`` names, in order, and notes on what was read."""
    if not path.exists():
        raise CompareError(f"{path}: no such file or directory")
    notes: list[str] = []
    if path.is_dir():
        logs = sorted(p for p in path.glob("*.mcap") if p.is_file())
        if not logs:
            raise CompareError(f"{path}: no .mcap log in this directory")
        firsts = [p for p in logs if _info(p).file_index == 0]
        if len(firsts) != 1:
            what = (f"{len(firsts)} runs ({', '.join(p.name for p in firsts)})" if firsts
                    else f"no run's first file, only continuations ({', '.join(p.name for p in logs)})")
            raise CompareError(f"{path}: {what} in this directory: name one of the files")
        first = firsts[0]
    else:
        first = path
        info = _info(first)
        if info.file_index != 0:
            notes.append(f"{path.name} is file {info.file_index} of a rotated run: read alone")
            return [path], notes
    files = [first]
    expected = 1
    for n, p in _continuations(first):
        if _info(p).file_index != n:
            continue
        if n != expected:
            notes.append(f"file {expected} of the rotation is missing: read on from {p.name}")
        files.append(p)
        expected = n + 1
    if len(files) > 1:
        notes.append(f"{len(files)} files of one rotated run, read in order: {', '.join(p.name for p in files)}")
    return files, notes


def load(path: Path, name: str) -> Run:
    """Scan the run's files with analyze's LogScan, as one log."""
    files, notes = run_files(path)
    info = _info(files[0])
    scan = LogScan(info)
    damaged = []
    for i, f in enumerate(files):
        part = info if i == 0 else _info(f)
        for topic, log_ns, data in iter_messages(part, SCAN_TOPICS):
            scan.add(topic, log_ns, data)
        if part.truncated:
            damaged.append(f"{f.name}: {part.end_note}")
        if part is not info:
            info.messages += part.messages
            info.last_log_time_ns = part.last_log_time_ns if part.last_log_time_ns is not None else info.last_log_time_ns
    info.truncated = bool(damaged)
    info.end_note = "; ".join(damaged) if len(files) > 1 else info.end_note
    metrics = scan.metrics(path)
    metrics["files"] = [str(f) for f in files]
    a = scan.series.arrays()
    e = a["e"].reshape(-1, 3)
    series = {"t": a["t"], "e_norm": np.sqrt((e * e).sum(axis=1)), "tau": a["tau"].reshape(-1, 3)}
    if info.defaults_filled:
        notes.append(info.defaults_note())
    if metrics["faults"]:
        notes.append(f"faulted ({_first_fault(metrics)}): its error and saturation figures include the arm "
                     f"after the fault, not only its tracking")
    if info.truncated:
        end = metrics["log_ends_at_s"]
        notes.append(f"TRUNCATED: {info.end_note}" + (f"; read to {end:.3f} s" if end is not None else ""))
    return Run(name, path, files, info, metrics, series, notes)


def run_names(paths: list[Path]) -> list[str]:
    """A directory's name, a file's stem; where two collide, parent/stem; where that still
    collides, stem#1, stem#2 ... in order."""
    bases = [p.name if p.is_dir() else p.stem for p in paths]
    names = [f"{p.resolve().parent.name}/{b}" if bases.count(b) > 1 else b for p, b in zip(paths, bases)]
    if len(set(names)) == len(names):
        return names
    seen: dict[str, int] = {}
    out = []
    for n, b in zip(names, bases):
        if names.count(n) > 1:
            seen[b] = seen.get(b, 0) + 1
            n = f"{b}#{seen[b]}"
        out.append(n)
    return out


# --------------------------------------------------------------------------- the rows
@dataclass
class Row:
    key: str
    label: str
    unit: str                                # of the values in --json (the summary's: SI, a fraction, µs)
    get: Callable[[dict[str, Any]], Any]     # metrics -> value (None: not applicable)
    fmt: Callable[[Any], str]
    delta_fmt: Callable[[float], str] | None = None


def _num(v: Any) -> float | None:
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v


def _first_fault(m: dict[str, Any]) -> str:
    f = m["faults"]
    return f"{f[0]['reason']} at {f[0]['t_s']:.2f} s" if f else "none"


def _timing(key: str, which: str) -> Callable[[dict[str, Any]], Any]:
    return lambda m: None if m["kind"] != REAL_TIME_KIND else _num(m[key].get(which))


def _not_sim(key: str) -> Callable[[dict[str, Any]], Any]:
    return lambda m: None if m["kind"] != REAL_TIME_KIND else m[key]


def _error(key: str) -> Callable[[dict[str, Any]], Any]:
    """The error against x_ref, for a law that tracks it (Law.tracks_reference, in the metrics)."""
    return lambda m: _num(m[key]) if m.get("tracks_reference", True) else None


def _fixed(digits: int, scale: float = 1.0) -> Callable[[Any], str]:
    return lambda v: no_negative_zero(v * scale, f"{{:.{digits}f}}")


def _signed(digits: int, scale: float = 1.0) -> Callable[[float], str]:
    return lambda d: no_negative_zero(d * scale, f"{{:+.{digits}f}}")


ROWS = [
    Row("law", "law", "", lambda m: m["law"], str),
    Row("kind", "kind", "", lambda m: m["kind"], str),
    Row("duration_s", "duration [s]", "s", lambda m: m["duration_s"], lambda v: f"{v:g}", lambda d: f"{d:+g}"),
    Row("error_window_s", "error window, last [s]", "s", lambda m: m["error_window_s"], lambda v: f"{v:g}"),
    Row("rms_error_m", "rms error [mm]", "m", _error("rms_error_m"), _fixed(4, 1e3), _signed(4, 1e3)),
    Row("max_abs_error_m", "max error [mm]", "m", _error("max_abs_error_m"), _fixed(4, 1e3), _signed(4, 1e3)),
    Row("max_abs_torque_nm", "max |torque| [mN·m]", "N·m", lambda m: m["max_abs_torque_nm"],
        lambda v: "[" + ", ".join(f"{x * 1e3:.1f}" for x in v) + "]"),
    Row("saturated_fraction", "saturated after blend [%]", "fraction", lambda m: m["saturated_fraction"],
        _fixed(2, 100), _signed(2, 100)),
    Row("faults", "faults", "count", lambda m: len(m["faults"]), str, lambda d: f"{d:+d}"),
    Row("first_fault", "first fault", "", _first_fault, str),
    Row("deadline_misses", "deadline misses", "count", lambda m: m["deadline_misses"], str, lambda d: f"{d:+d}"),
    Row("seq_gaps", "sequence gaps", "count", _not_sim("seq_gaps"), str, lambda d: f"{d:+d}"),
    Row("latency_p50_us", "reply latency p50 [µs]", "µs", _timing("latency_us", "p50"), _fixed(0), _signed(0)),
    Row("latency_p99_us", "reply latency p99 [µs]", "µs", _timing("latency_us", "p99"), _fixed(0), _signed(0)),
    Row("latency_max_us", "reply latency max [µs]", "µs", _timing("latency_us", "max"), _fixed(0), _signed(0)),
    Row("compute_p99_us", "compute p99 [µs]", "µs", _timing("compute_us", "p99"), _fixed(0), _signed(0)),
]


TIMING_ROWS = ("deadline_misses", "seq_gaps", "latency_p50_us", "latency_p99_us", "latency_max_us", "compute_p99_us")


def table_rows(runs: list[Run]) -> list[dict[str, Any]]:
    """Each row's values per run, the deltas against the first run (None where either
    value is missing or the row has none), and the cells as printed."""
    out = []
    for row in ROWS:
        values = [row.get(r.metrics) for r in runs]
        deltas: list[Any] = [None] * len(runs)
        cells = []
        for i, v in enumerate(values):
            cell = "—" if v is None else row.fmt(v)
            if row.delta_fmt is not None and i > 0 and v is not None and values[0] is not None:
                deltas[i] = v - values[0]
                cell += f" ({row.delta_fmt(deltas[i])})"
            cells.append(cell)
        out.append({"key": row.key, "label": row.label, "unit": row.unit, "values": values,
                    "deltas": deltas if row.delta_fmt is not None else None, "cells": cells})
    return out


# --------------------------------------------------------------------------- config differences
_ABSENT = object()


def differences(trees: list[Any], prefix: str = "") -> list[dict[str, Any]]:
    """The dotted paths where some tree's value differs from the first tree's: one entry
    per path with every tree's value (None and ``absent`` true where a tree has no such
    path). Dicts are walked; anything else (a list, a number, a section null in one) is a
    value."""
    if any(isinstance(t, dict) for t in trees) and all(isinstance(t, dict) or t is _ABSENT for t in trees):
        keys: list[str] = []
        for t in trees:
            if isinstance(t, dict):
                keys += [k for k in t if k not in keys]
        out = []
        for k in keys:
            out += differences([t.get(k, _ABSENT) if isinstance(t, dict) else _ABSENT for t in trees], f"{prefix}{k}.")
        return out
    if all(t is not _ABSENT and t == trees[0] for t in trees[1:]) and trees[0] is not _ABSENT:
        return []
    return [{"path": prefix[:-1], "values": [None if t is _ABSENT else t for t in trees],
             "absent": [t is _ABSENT for t in trees]}]


def show_value(v: Any, absent: bool = False) -> str:
    if absent:
        return "(absent)"
    if isinstance(v, dict):
        return f"{{{len(v)} fields}}"
    return json.dumps(v, ensure_ascii=False)


# --------------------------------------------------------------------------- the whole comparison
def compare(paths: list[Path], out_dir: Path | None = None) -> dict[str, Any]:
    """Everything compare prints and writes, as one dict (``to_json`` for --json)."""
    runs = [load(p, n) for p, n in zip(paths, run_names(paths))]
    result: dict[str, Any] = {
        "runs": [{"name": r.name, "source": str(r.given), "files": [str(f) for f in r.files], "kind": r.info.kind,
                  "software": r.info.software, "notes": r.notes, "metrics": r.metrics} for r in runs],
        "baseline": runs[0].name,
        "rows": table_rows(runs),
        "config_differences": differences([r.info.config.model_dump(mode="json") for r in runs]),
        # the software, and the commit it ran from where the log knows it (a checkout's run)
        "software_differences": differences([{**r.info.software, **{k: v for k, v in r.info.provenance.items()
                                                                     if k == "git_commit"}} for r in runs]),
        "figures": [],
    }
    if out_dir is not None:
        result["figures"] = [str(p) for p in plot(runs, out_dir)]
    return result


def to_json(result: dict[str, Any]) -> str:
    return json.dumps(json_safe(result), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def _grid(header: list[str], body: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]
    return ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [header] + body]


def format_report(result: dict[str, Any]) -> str:
    runs = result["runs"]
    names = [r["name"] for r in runs]
    lines = [f"omni-hil compare: {len(runs)} run{'s' if len(runs) > 1 else ''}"
             + (f", deltas against {names[0]}" if len(runs) > 1 else "")]
    w = max(len(n) for n in names)
    for r in runs:
        more = f" and {len(r['files']) - 1} more" if len(r["files"]) > 1 else ""
        lines.append(f"  {r['name']:<{w}}  {r['files'][0]}{more} ({r['kind']}, "
                     f"omni-hil {r['software'].get('omni_hil', '?')})")
    lines.append("")
    none_real_time = all(r["kind"] != REAL_TIME_KIND for r in runs)
    shown = [row for row in result["rows"] if not (none_real_time and row["key"] in TIMING_ROWS)]
    lines += _grid([""] + names, [[row["label"]] + row["cells"] for row in shown])
    if none_real_time:
        lines.append("  (no deadline misses, gaps, latency or compute times: simulated time or an open-loop replay)")
    for r in runs:
        lines += [f"  note: {r['name']}: {n}" for n in r["notes"]]
    for title, diffs in (("config", result["config_differences"]), ("software", result["software_differences"])):
        if len(runs) < 2:
            break
        lines.append("")
        if not diffs:
            lines.append(f"  {title}: the same in every run")
            continue
        lines.append(f"  {title} differences from {names[0]} (= as in {names[0]}):")
        body = [[d["path"]] + [show_value(d["values"][0], d["absent"][0])]
                + ["=" if not a and not d["absent"][0] and v == d["values"][0] else show_value(v, a)
                   for v, a in zip(d["values"][1:], d["absent"][1:])] for d in diffs]
        lines += ["  " + s for s in _grid([title] + names, body)]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures
def plot(runs: list[Run], out: Path) -> list[Path]:
    """compare_error.png (‖e‖ over time, log scale) and compare_torque.png (τ per joint,
    with the torque limits), one line per run labelled by its name. The error's axis starts
    at half the 0.5th percentile of every run's ‖e‖: the first cycles, at the start pose
    (‖e‖ ~ 1e-5 mm), would otherwise take half the plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    colors = [f"C{i % 10}" for i in range(len(runs))]
    paths = []

    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.set_title("Operational-space error ‖e(t)‖, one line per run")
    for r, c in zip(runs, colors):
        t, e = r.series["t"], r.series["e_norm"] * 1e3
        keep = e > 0
        ax.plot(t[keep], e[keep], lw=0.8, color=c, label=r.name)
    ax.set_yscale("log")
    shown = np.concatenate([r.series["e_norm"] * 1e3 for r in runs] + [np.zeros(0)])
    if (shown > 0).any():
        ax.set_ylim(bottom=0.5 * float(np.percentile(shown[shown > 0], 0.5)))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("‖e‖ [mm]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    paths.append(_save(plt, fig, out / "compare_error.png"))

    fig, axs = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    fig.suptitle("Control input torque τ(t) per joint, one line per run")
    limits = [tuple(r.info.config.safety.torque_limit_nm) for r in runs]
    for j, ax in enumerate(axs):
        for r, c in zip(runs, colors):
            if len(r.series["t"]):
                ax.plot(r.series["t"], r.series["tau"][:, j] * 1e3, lw=0.8, color=c, label=r.name)
        for k, (r, c) in enumerate(zip(runs, colors)):
            if k == 0 or limits[k] != limits[0]:    # one pair of lines when the limits agree
                lim = limits[k][j] * 1e3
                lc = "r" if len(set(limits)) == 1 else c
                ax.axhline(lim, color=lc, ls=":", lw=0.8, label="torque limit" if k == 0 else None)
                ax.axhline(-lim, color=lc, ls=":", lw=0.8)
        ax.set_ylabel(f"τ{j + 1} [mN·m]")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    paths.append(_save(plt, fig, out / "compare_torque.png"))
    return paths


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
