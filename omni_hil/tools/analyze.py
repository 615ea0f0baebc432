"""``omni-hil analyze``: metrics and figures from an MCAP log alone.

metrics.json holds the summary fields, computed with the same accumulator the run used
(omni_hil.control.metrics) over the recorded cycles, plus timing from the recorded receive times,
compute times and device-reported latencies, and the daemon's own timing counters (the
largest sample gap, the stalls) from its last recorded status. The figures follow the
paper: Fig. 3 operational-space error, Fig. 4 desired against actual trajectory, Fig. 5
torque, Fig. 6 parameter estimates; and, for a daemon's log, one of cycle timing (a sim or
an open-loop replay has no wall-clock timing to draw: metrics.json says so). A truncated log
(kill -9) is read up to its last complete chunk, and the metrics say where it ends.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from omni_hil.recording import schemas
from omni_hil.tools import progress
from omni_hil.recording.logs import LogInfo, iter_messages, read_info
from omni_hil.runtime.stats import LatencyStats
from omni_hil.control.metrics import SummaryAccumulator, json_safe

# What a scan reads: the cycles, the log lines (misses, faults) and the daemon's status.
SCAN_TOPICS = [schemas.TOPIC_CYCLE, schemas.TOPIC_LOG, schemas.TOPIC_STATUS]
# The kind of log whose timing is the wall clock's: the daemon's (run, demo). A sim runs in
# simulated time and a what-if replay open loop, neither against a deadline.
REAL_TIME_KIND = "daemon"
NO_TIMING = "no wall-clock timing in a {kind} log (simulated time or an open-loop replay): nothing to draw"


class Series:
    """Columns of the recorded cycles, for the figures."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.e: list[tuple] = []
        self.x: list[tuple] = []
        self.x_ref: list[tuple] = []
        self.tau: list[tuple] = []
        self.phi: list[tuple] = []
        self.rx_ns: list[int] = []
        self.latency_ns: list[int] = []
        self.compute_ns: list[int] = []

    def arrays(self) -> dict[str, np.ndarray]:
        f = lambda v: np.array(v, dtype=float)  # noqa: E731
        return {"t": f(self.t), "e": f(self.e), "x": f(self.x), "x_ref": f(self.x_ref), "tau": f(self.tau),
                "phi": f(self.phi), "rx_ns": np.array(self.rx_ns, dtype=np.int64)}


def _total_messages(info: LogInfo) -> int | None:
    from mcap.reader import make_reader

    try:
        with open(info.path, "rb") as f:
            summary = make_reader(f).get_summary()
            return summary.statistics.message_count if summary and summary.statistics else None
    except Exception:
        return None


class LogScan:
    """What analysis gathers in one pass over a log's cycles and log lines: the summary
    accumulator, the figures' series, timing, deadline misses, faults and sequence gaps."""

    def __init__(self, info: LogInfo) -> None:
        self.info = info
        self.acc = SummaryAccumulator(info.config)
        self.series = Series()
        self.latency, self.compute = LatencyStats(), LatencyStats()
        self.misses: list[float] = []
        self.faults: list[dict[str, Any]] = []
        self.seq_gaps = 0
        self._last_seq_by_run: dict[int, int] = {}
        self.t0_log: int | None = None
        self.status: dict[str, Any] | None = None     # the daemon's last recorded status
        self.status_t_s: float | None = None

    def add(self, topic: str, log_ns: int, data: bytes) -> None:
        if topic == schemas.TOPIC_STATUS:     # before the first cycle too, so it sets no t0
            self.status = orjson.loads(data)
            self.status_t_s = None if self.t0_log is None else (log_ns - self.t0_log) * 1e-9
            return
        if self.t0_log is None:
            self.t0_log = log_ns
        t_s = (log_ns - self.t0_log) * 1e-9
        if topic == schemas.TOPIC_LOG:
            self._log_line(t_s, orjson.loads(data)["message"])
        else:
            self._cycle(t_s, orjson.loads(data))

    def _log_line(self, t_s: float, message: str) -> None:
        if message.startswith("deadline miss"):
            self.misses.append(t_s)
        elif "-> FAULT:" in message:
            self.faults.append({"t_s": t_s, "reason": message.split("-> FAULT: ", 1)[1]})

    def _cycle(self, t_s: float, m: dict[str, Any]) -> None:
        d = schemas.diagnostics_from_cycle(m)
        self.acc.add(d)
        if d.new_fault is not None and self.info.kind == "sim":
            self.faults.append({"t_s": t_s, "reason": d.new_fault})
        run, seq, last = m["run"], m["seq"], self._last_seq_by_run
        if run in last and seq > last[run] + 1:
            self.seq_gaps += seq - last[run] - 1
        last[run] = seq
        s = self.series
        s.t.append(t_s)
        s.e.append(d.e_m)
        s.x.append(d.x_m)
        s.x_ref.append(d.x_ref_m)
        s.tau.append(d.torque_nm)
        s.phi.append(d.phi_hat_m)
        timing = m.get("timing") or {}
        s.rx_ns.append(timing.get("rx_ns", 0))
        if timing.get("latency_ns") is not None:
            self.latency.add_ns(timing["latency_ns"])
        if timing.get("compute_ns") is not None:
            self.compute.add_ns(timing["compute_ns"])

    def metrics(self, path: Path) -> dict[str, Any]:
        info = self.info
        metrics = self.acc.result()
        metrics["faults"] = self.faults
        real_time = info.kind == REAL_TIME_KIND
        st = self.status or {}
        metrics.update({
            "source": str(path), "kind": info.kind, "software": info.software,
            "truncated": info.truncated, "end_note": info.end_note or None,
            "config_defaults_filled": info.defaults_filled,
            "log_ends_at_s": None if info.last_log_time_ns is None or self.t0_log is None
            else (info.last_log_time_ns - self.t0_log) * 1e-9,
            "deadline_misses": len(self.misses) if real_time else None,    # a replay or a sim has no deadline
            "seq_gaps": self.seq_gaps,
            "latency_us": self.latency.summary(), "compute_us": self.compute.summary(),
            # the daemon's own counters, as of its last status (every 1/daemon.status_rate_hz):
            # what the summary has, unless something happened after that status
            "max_sample_gap_ms": st.get("max_sample_gap_ms"), "stalls": st.get("stalls"),
            "timing_status_at_s": self.status_t_s if self.status is not None else None,
        })
        return metrics


def analyze(path: Path, out_dir: Path, show_progress: bool = True) -> dict[str, Any]:
    info = read_info(path)
    scan = LogScan(info)
    with progress.bar(show_progress, _total_messages(info) if show_progress else None, "analyzing") as update:
        for n, (topic, log_ns, data) in enumerate(iter_messages(info, SCAN_TOPICS)):
            if n % 2000 == 0:
                update(n)
            scan.add(topic, log_ns, data)
    metrics = scan.metrics(path)
    metrics["figures_not_drawn"] = {} if info.kind == REAL_TIME_KIND else {"timing.png": NO_TIMING.format(kind=info.kind)}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2, sort_keys=True) + "\n")
    figures = plot_all(info.config, scan.series.arrays(), scan.misses, scan.latency, out_dir, info)
    metrics["figures"] = [str(p) for p in figures]
    return metrics


# --------------------------------------------------------------------------- figures
AXES = ("x", "y", "z")


def plot_all(cfg, a: dict[str, np.ndarray], misses: list[float], latency: LatencyStats, out: Path,
             info: LogInfo) -> list[Path]:
    """The figures, each drawn and saved in turn: their paths. timing.png only for a log
    with wall-clock timing (a daemon's): a sim's or a replay's would be two empty plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    note = " (log truncated)" if info.truncated else ""
    figures = [("fig3_error.png", lambda: error_figure(plt, a, note)),
               ("fig4_trajectory.png", lambda: trajectory_figure(plt, a, note)),
               ("fig5_torque.png", lambda: torque_figure(plt, cfg, a, note)),
               ("fig6_phi_hat.png", lambda: phi_hat_figure(plt, cfg, a, note))]
    if info.kind == REAL_TIME_KIND:
        figures.append(("timing.png", lambda: timing_figure(plt, cfg, a, misses, latency, note)))
    paths = []
    for name, draw in figures:
        fig = draw()
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        paths.append(out / name)
    return paths


def _triple(plt, title: str, ylabel: str):
    """Three stacked axes, one per axis or joint, sharing time."""
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    fig.suptitle(title)
    for i, ax in enumerate(axs):
        ax.set_ylabel(ylabel.format(AXES[i], i + 1))
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time [s]")
    return fig, axs


def error_figure(plt, a: dict[str, np.ndarray], note: str):
    """Paper Fig. 3: the operational-space tracking error."""
    fig, axs = _triple(plt, "Operational-space tracking error e(t) (paper Fig. 3)" + note, "e_{0} [mm]")
    for i, ax in enumerate(axs):
        if len(a["t"]):
            ax.plot(a["t"], a["e"][:, i] * 1e3, lw=0.8)
    return fig


def trajectory_figure(plt, a: dict[str, np.ndarray], note: str):
    """Paper Fig. 4: the desired trajectory and the actual one."""
    fig, axs = _triple(plt, "Desired and actual trajectory (paper Fig. 4)" + note, "{0} [mm]")
    for i, ax in enumerate(axs):
        if len(a["t"]):
            ax.plot(a["t"], a["x_ref"][:, i] * 1e3, "--", lw=1.0, label="desired x_ref")
            ax.plot(a["t"], a["x"][:, i] * 1e3, lw=0.8, label="actual x")
    axs[0].legend(loc="best", fontsize=8)
    return fig


def torque_figure(plt, cfg, a: dict[str, np.ndarray], note: str):
    """Paper Fig. 5: the control input torque, with the safety limits."""
    fig, axs = _triple(plt, "Control input torque τ(t) (paper Fig. 5)" + note, "τ{1} [mN·m]")
    for i, ax in enumerate(axs):
        lim = cfg.safety.torque_limit_nm[i] * 1e3
        if len(a["t"]):
            ax.plot(a["t"], a["tau"][:, i] * 1e3, lw=0.8)
        ax.axhline(lim, color="r", ls=":", lw=0.8)
        ax.axhline(-lim, color="r", ls=":", lw=0.8)
    return fig


def phi_hat_figure(plt, cfg, a: dict[str, np.ndarray], note: str):
    """Paper Fig. 6: the law's estimates, as many as it has (Law.estimate_spec), each with the
    emulator's true value where the law names the plant field it estimates, and the law's
    projection bounds where it has them."""
    from omni_hil.control import laws

    spec = laws.make(cfg).estimate_spec()
    n = 0 if spec is None else len(spec.names)
    fig, axs = plt.subplots(max(n, 1), 1, figsize=(8, 5 if n <= 2 else 2.2 * n), sharex=True, squeeze=False)
    axs = axs[:, 0]
    fig.suptitle("Estimates of the uncertain parameters φ̂ (paper Fig. 6)" + note)
    if spec is None:
        axs[0].text(0.5, 0.5, f"no estimates: the law {cfg.controller.law} has none", ha="center", va="center",
                    transform=axs[0].transAxes)
        axs[0].set_xlabel("time [s]")
        return fig
    unit, scale = spec.display_unit or spec.unit, spec.display_scale
    phi = a["phi"]
    plant = cfg.emulator.plant if cfg.emulator is not None else None
    for i, ax in enumerate(axs):
        if len(a["t"]) and phi.ndim == 2 and phi.shape[1] > i:
            ax.plot(a["t"], phi[:, i] * scale, lw=1.0, label="φ̂")
        field = spec.plant_fields[i] if spec.plant_fields is not None and i < len(spec.plant_fields) else None
        if plant is not None and field is not None and isinstance(getattr(plant, field, None), (int, float)):
            ax.axhline(getattr(plant, field) * scale, color="k", ls="--", lw=0.8, label="emulator value")
        if spec.lower is not None and spec.upper is not None:
            ax.axhline(spec.lower[i] * scale, color="r", ls=":", lw=0.8)
            ax.axhline(spec.upper[i] * scale, color="r", ls=":", lw=0.8, label="projection bounds")
        ax.set_ylabel(f"φ̂{i + 1} = {spec.names[i]} [{unit}]")
        ax.grid(alpha=0.3)
    if axs[0].get_legend_handles_labels()[0]:
        axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    return fig


def timing_figure(plt, cfg, a: dict[str, np.ndarray], misses: list[float], latency: LatencyStats, note: str):
    """Cycle timing of a daemon's log: the periods between samples, and the reply latency
    against the deadline."""
    fig, axs = plt.subplots(2, 1, figsize=(8, 6))
    fig.suptitle("Cycle timing" + note)
    period_ms = 1e3 / cfg.loop.rate_hz
    rx = a["rx_ns"]
    if len(rx) < 2:
        for ax in axs:
            ax.text(0.5, 0.5, "no timing: fewer than two cycles", ha="center", va="center", transform=ax.transAxes)
        return fig
    periods = np.diff(rx) * 1e-6
    periods = periods[(periods > 0) & (periods < 20 * period_ms)]
    axs[0].hist(periods, bins=100, color="tab:blue")
    axs[0].axvline(period_ms, color="k", ls="--", lw=0.8, label=f"nominal {period_ms:g} ms")
    axs[0].axvline(cfg.daemon.stale_after_periods * period_ms, color="r", ls=":", lw=0.8, label="stale threshold")
    axs[0].set_xlabel("period between samples [ms]")
    axs[0].set_yscale("log")
    axs[0].legend(fontsize=8)
    if latency.count:
        edges, counts = latency.histogram()
        keep = counts > 0
        axs[1].bar(edges[keep], counts[keep], width=max(1.0, latency.max_ns / 1e3 / 400), color="tab:green")
        axs[1].set_yscale("log")
    deadline_us = cfg.daemon.reply_deadline_periods * period_ms * 1e3
    axs[1].axvline(deadline_us, color="r", ls=":", lw=0.8, label=f"deadline {deadline_us:.0f} µs")
    axs[1].set_xlabel("reply latency, state sent → command received [µs]")
    axs[1].set_title(f"deadline misses: {len(misses)}", fontsize=9, color="r" if misses else "k")
    axs[1].legend(fontsize=8)
    return fig
