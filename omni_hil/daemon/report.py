"""What the daemon reports: its status (``ctl status``, the status channel, at 10 Hz)
and its summary (``summary.json`` at exit), both read off the decision parts' counters.
Strict JSON once through ``summary.json_safe``: no NaN."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from omni_hil import __version__
from omni_hil.config import OmniConfig
from omni_hil.daemon.core import DaemonCore
from omni_hil.control.metrics import json_safe
from omni_hil.daemon.supervisor import Mode
from omni_hil.provenance import provenance


def _uptime_s(t_ns: int, start_ns: int) -> float:
    return (t_ns - start_ns) * 1e-9


def faults(core: DaemonCore, start_ns: int) -> list[dict[str, Any]]:
    return [{"t_s": round(_uptime_s(t, start_ns), 6), "t_mono_s": t * 1e-9, "reason": r} for t, r in core.faults]


def status(core: DaemonCore, cfg: OmniConfig, now_ns: int, start_ns: int, device_alive: bool, rec) -> dict[str, Any]:
    t, m = core.timing, core.modes
    return {
        "version": 1,
        "software": __version__,
        "device_id": cfg.transport.device_id,
        "mode": m.mode.value,
        "fault": m.fault_reason,
        "link_up": core.link_up(now_ns),
        "bridge_alive": device_alive,     # the status name, kept: the device side (emulator or bridge) is up
        "rate_hz": cfg.loop.rate_hz,
        "samples_handled": core.samples_handled,
        "cycles": core.acc.cycles,
        "cycles_this_run": m.running_cycles,
        "deadline_misses": t.deadline_misses,
        "deadline_misses_by_kind": dict(t.misses_by_kind),
        "seq_gaps": t.seq_gaps,
        "max_sample_gap_ms": t.max_gap_ns / 1e6,
        "stalls": t.stalls.summary(),
        "recovering": t.recovering,
        "rejected": dict(core.rejected),
        "latency_us": t.latency.summary(),
        "compute_us": t.compute.summary(),
        "recording": None if rec is None else {
            "files": [p.name for p in rec.files], "dropped": rec.dropped, "error": rec.error},
        "uptime_s": round(_uptime_s(now_ns, start_ns), 3),
        "last_sample_mono_s": core.gate.last_rx_ns * 1e-9 if core.gate.last_seq is not None else None,
        "faults": faults(core, start_ns)[-10:],
        "arming": m.arming(now_ns),
    }


def summary(core: DaemonCore, start_ns: int, mode_at_stop: Mode | None, rec) -> dict[str, Any]:
    t = core.timing
    s = core.acc.result()
    s["faults"] = faults(core, start_ns)    # every latched fault, the control step's included (t_s: daemon uptime)
    s.update({
        "samples_handled": core.samples_handled,   # every valid state, answered (zero torque outside RUNNING)
        "deadline_misses": t.deadline_misses,
        "deadline_misses_by_kind": dict(t.misses_by_kind),
        "seq_gaps": t.seq_gaps,
        "max_sample_gap_ms": t.max_gap_ns / 1e6,
        "stale_after_ms": t.stale_ns / 1e6,
        "stalls": t.stalls.summary(),
        "rejected": dict(core.rejected),
        "latency_us": t.latency.summary(),
        "compute_us": t.compute.summary(),
        "period_us": t.period.summary(),
        "mode_at_stop": (mode_at_stop or core.modes.mode).value,
        "recording": rec.counters() if rec is not None else None,
        "transitions": [{"t_s": round(_uptime_s(e.t_ns, start_ns), 6), "from": e.old.value, "to": e.new.value,
                         "reason": e.reason} for e in core.modes.events],
        "provenance": provenance(core.cfg),        # version, git_commit (a checkout's), config_sha256
    })
    return s


def write_summary(s: dict[str, Any], out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "summary.json"
    path.write_text(json.dumps(json_safe(s), indent=2, sort_keys=True, allow_nan=False) + "\n", encoding="utf-8")
    return path
