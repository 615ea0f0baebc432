"""``omni-hil analyze``: metrics and figures from an MCAP log alone.

metrics.json holds the summary fields, computed with the same accumulator the run used
(omni_hil.control.metrics) over the recorded cycles, plus timing from the recorded receive times,
compute times and device-reported latencies. The figures follow the paper: Fig. 3
operational-space error, Fig. 4 desired against actual trajectory, Fig. 5 torque, Fig. 6
parameter estimates; and one of cycle timing. A truncated log (kill -9) is read up to its
last complete chunk, and the metrics say where it ends.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from omni_hil.recording import schemas
from omni_hil.recording.logs import LogInfo, iter_messages, read_info
from omni_hil.runtime.stats import LatencyStats
from omni_hil.control.metrics import SummaryAccumulator, json_safe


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


def analyze(path: Path, out_dir: Path, show_progress: bool = True) -> dict[str, Any]:
    info = read_info(path)
    cfg = info.config
    acc = SummaryAccumulator(cfg)
    s = Series()
    latency, compute = LatencyStats(), LatencyStats()
    misses: list[float] = []
    faults: list[dict[str, Any]] = []
    seq_gaps = 0
    last_seq_by_run: dict[int, int] = {}
    t0_log: int | None = None
    total = _total_messages(info)

    progress = None
    if show_progress:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        progress = Progress(TextColumn("analyzing"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                            transient=True)
        task = progress.add_task("messages", total=total)
        progress.start()
    try:
        for n, (topic, log_ns, data) in enumerate(iter_messages(info, [schemas.TOPIC_CYCLE, schemas.TOPIC_LOG])):
            if progress is not None and n % 2000 == 0:
                progress.update(task, completed=n)
            if t0_log is None:
                t0_log = log_ns
            if topic == schemas.TOPIC_LOG:
                m = orjson.loads(data)
                if m["message"].startswith("deadline miss"):
                    misses.append((log_ns - t0_log) * 1e-9)
                elif "-> FAULT:" in m["message"]:
                    faults.append({"t_s": (log_ns - t0_log) * 1e-9, "reason": m["message"].split("-> FAULT: ", 1)[1]})
                continue
            m = orjson.loads(data)
            d = schemas.diagnostics_from_cycle(m)
            acc.add(d)
            if d.new_fault is not None and info.kind == "sim":
                faults.append({"t_s": (log_ns - t0_log) * 1e-9, "reason": d.new_fault})
            run, seq = m["run"], m["seq"]
            if run in last_seq_by_run and seq > last_seq_by_run[run] + 1:
                seq_gaps += seq - last_seq_by_run[run] - 1
            last_seq_by_run[run] = seq
            s.t.append((log_ns - t0_log) * 1e-9)
            s.e.append(d.e_m)
            s.x.append(d.x_m)
            s.x_ref.append(d.x_ref_m)
            s.tau.append(d.torque_nm)
            s.phi.append(d.phi_hat_m)
            timing = m.get("timing") or {}
            s.rx_ns.append(timing.get("rx_ns", 0))
            if timing.get("latency_ns") is not None:
                latency.add_ns(timing["latency_ns"])
            if timing.get("compute_ns") is not None:
                compute.add_ns(timing["compute_ns"])
    finally:
        if progress is not None:
            progress.stop()

    metrics = acc.result()
    metrics["faults"] = faults
    metrics.update({
        "source": str(path), "kind": info.kind, "software": info.software,
        "truncated": info.truncated, "end_note": info.end_note or None,
        "config_defaults_filled": info.defaults_filled,
        "log_ends_at_s": None if info.last_log_time_ns is None or t0_log is None
        else (info.last_log_time_ns - t0_log) * 1e-9,
        "deadline_misses": len(misses) if info.kind != "sim" else 0,
        "seq_gaps": seq_gaps,
        "latency_us": latency.summary(), "compute_us": compute.summary(),
    })
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2, sort_keys=True) + "\n")
    figures = plot_all(cfg, s.arrays(), misses, latency, out_dir, info)
    metrics["figures"] = [str(p) for p in figures]
    return metrics



# --------------------------------------------------------------------------- figures
AXES = ("x", "y", "z")


def plot_all(cfg, a: dict[str, np.ndarray], misses: list[float], latency: LatencyStats, out: Path,
             info: LogInfo) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = a["t"]
    note = " (log truncated)" if info.truncated else ""
    paths = []

    def save(fig, name: str) -> None:
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    def triple(title: str, ylabel: str):
        fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        fig.suptitle(title + note)
        for i, ax in enumerate(axs):
            ax.set_ylabel(ylabel.format(AXES[i], i + 1))
            ax.grid(alpha=0.3)
        axs[-1].set_xlabel("time [s]")
        return fig, axs

    empty = len(t) == 0
    fig, axs = triple("Operational-space tracking error e(t) (paper Fig. 3)", "e_{0} [mm]")
    for i, ax in enumerate(axs):
        if not empty:
            ax.plot(t, a["e"][:, i] * 1e3, lw=0.8)
    save(fig, "fig3_error.png")

    fig, axs = triple("Desired and actual trajectory (paper Fig. 4)", "{0} [mm]")
    for i, ax in enumerate(axs):
        if not empty:
            ax.plot(t, a["x_ref"][:, i] * 1e3, "--", lw=1.0, label="desired x_ref")
            ax.plot(t, a["x"][:, i] * 1e3, lw=0.8, label="actual x")
    axs[0].legend(loc="best", fontsize=8)
    save(fig, "fig4_trajectory.png")

    fig, axs = triple("Control input torque τ(t) (paper Fig. 5)", "τ{1} [mN·m]")
    for i, ax in enumerate(axs):
        lim = cfg.safety.torque_limit_nm[i] * 1e3
        if not empty:
            ax.plot(t, a["tau"][:, i] * 1e3, lw=0.8)
        ax.axhline(lim, color="r", ls=":", lw=0.8)
        ax.axhline(-lim, color="r", ls=":", lw=0.8)
    save(fig, "fig5_torque.png")

    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    fig.suptitle("Estimates of the uncertain parameters φ̂ (paper Fig. 6)" + note)
    from omni_hil.control import laws

    bounds = laws.make(cfg).estimate_bounds()
    true = (cfg.emulator.plant.l1_m, cfg.emulator.plant.l2_m) if cfg.emulator is not None else None
    for i, ax in enumerate(axs):
        if not empty:
            ax.plot(t, a["phi"][:, i] * 1e3, lw=1.0, label="φ̂")
        if true is not None:
            ax.axhline(true[i] * 1e3, color="k", ls="--", lw=0.8, label="emulator value")
        if bounds is not None:
            ax.axhline(bounds[0][i] * 1e3, color="r", ls=":", lw=0.8)
            ax.axhline(bounds[1][i] * 1e3, color="r", ls=":", lw=0.8, label="projection bounds")
        ax.set_ylabel(f"φ̂{i + 1} = l{i + 1} [mm]")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    save(fig, "fig6_phi_hat.png")

    fig, axs = plt.subplots(2, 1, figsize=(8, 6))
    fig.suptitle("Cycle timing" + note)
    period_ms = 1e3 / cfg.loop.rate_hz
    rx = a["rx_ns"]
    if info.kind == "sim" or len(rx) < 2:
        for ax in axs:
            ax.text(0.5, 0.5, "no timing: simulated time", ha="center", va="center", transform=ax.transAxes)
    else:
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
    save(fig, "timing.png")
    return paths
