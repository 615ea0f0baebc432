"""``omni-hil twin LOG --plant DIR/twin.yaml [--out DIR]``: the sim-to-real gap, as numbers.

The recorded run's controller (its recorded config, reference and start pose) re-runs in
lock-step on the identified plant, and again on the nominal emulator (the recorded
config's own emulator section), each as long as the run. Each is compared with the log,
cycle by cycle: the rms difference of θ and of x over the run, and the tracking summary
(rms error over the summary's window) of the log and of the sim side by side. What
identification closed is the nominal's gap minus the twin's.

The run compared is the log's first controller run, from its cycle 0 (a sim log, or a
daemon log from the enable on)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
import orjson

from omni_hil.config import ConfigError, OmniConfig, emulator_or_default, load_config, with_overrides
from omni_hil.control.metrics import SummaryAccumulator
from omni_hil.protocol import wire
from omni_hil.recording import schemas
from omni_hil.recording.logs import LogError, iter_io, iter_messages, read_info
from omni_hil.tools import sim


class TwinError(Exception):
    """A log or plant file that cannot be compared: one line for the user."""


def logged_run(path: Path) -> tuple[OmniConfig, list, list[float]]:
    """The recorded config, the first run's diagnostics from cycle 0 on, and when in it the
    device applied zero (device_zeroed)."""
    try:
        info = read_info(path)
    except LogError as exc:
        raise TwinError(str(exc)) from None
    diags, seqs, run = [], [], None
    for _topic, _t, data in iter_messages(info, [schemas.TOPIC_CYCLE]):
        m = orjson.loads(data)
        if run is None:
            if m["cycle"] != 0:
                continue
            run = m["run"]
        if m["run"] != run:
            break
        diags.append(schemas.diagnostics_from_cycle(m))
        seqs.append(m["seq"])
    if not diags:
        raise TwinError(f"{path}: no controller run from its first cycle in this log")
    zeroed = device_zeroed(info, seqs[0], seqs[-1])
    return info.config, diags, zeroed


def device_zeroed(info, first_seq: int, last_seq: int) -> list[float]:
    """The device times [s from the run's start] of the run's states that say the device
    applied zero torque (its watchdog: a stall of this host or the link). The lock-step
    re-runs have none, so a run with them differs there by more than the plant."""
    t0, out = None, []
    for msg, _cmd in iter_io(info):
        if not first_seq <= msg.seq <= last_seq:
            continue
        t0 = msg.device_time_ns if t0 is None else t0
        if msg.flags & wire.FLAG_WATCHDOG:
            out.append((msg.device_time_ns - t0) * 1e-9)
    return out


def plant_sections(path: Path) -> dict[str, Any]:
    """The emulator sections of a plant file (twin.yaml), validated."""
    try:
        cfg = load_config(path)
    except ConfigError as exc:
        raise TwinError(f"--plant: {exc}") from None
    emu = cfg.require("emulator")
    return {"emulator.plant": emu.plant.model_dump(), "emulator.friction": emu.friction.model_dump(),
            "emulator.mismatch": emu.mismatch.model_dump()}


def start_pose(cfg: OmniConfig, first_q: tuple[float, float, float]) -> list[float]:
    """Where the re-run starts: the recorded emulator's initial pose if the log's first
    reading is that pose's (a sim, or the emulator docked in its inkwell), else the first
    reading itself (within a count of the truth)."""
    if cfg.emulator is not None:
        per_rad = cfg.device.counts_per_rev / (2.0 * math.pi)
        q0 = cfg.emulator.initial_q_rad
        if all(abs(math.floor(a * per_rad + 0.5) / per_rad - b) < 1e-9 for a, b in zip(q0, first_q)):
            return list(q0)
    return list(first_q)


def rerun(cfg: OmniConfig, logged: list, plant: dict[str, Any] | None,
          progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """The recorded controller on `plant` (None: the recorded emulator), compared with the log."""
    over: dict[str, Any] = {"emulator.initial_q_rad": start_pose(cfg, logged[0].q_rad), "sim.plant": "emulator",
                            "sim.command_delay_periods": 0.0}
    if plant is not None:
        over.update(plant)
        over["emulator.noise.encoder_sigma_counts"] = 0.0
    if cfg.emulator is None:      # a real unit's config: the nominal plant is the default's
        cfg = with_overrides(cfg, {"emulator": emulator_or_default(cfg).model_dump()})
    run_cfg = with_overrides(cfg, over)
    q_sim, x_sim = [], []

    def on_cycle(_sample, d) -> None:
        q_sim.append(d.q_rad)
        x_sim.append(d.x_m)
        if progress is not None and len(q_sim) % 500 == 0:
            progress(len(q_sim))

    summary = sim.run(run_cfg, len(logged) / cfg.loop.rate_hz, on_cycle=on_cycle)
    n = min(len(q_sim), len(logged))
    ql, xl = np.array([d.q_rad for d in logged[:n]]), np.array([d.x_m for d in logged[:n]])
    qs, xs = np.array(q_sim[:n]), np.array(x_sim[:n])
    return {"cycles": n, "rms_theta_difference_rad": float(np.sqrt(np.mean(np.sum((qs - ql) ** 2, axis=1)))),
            "rms_x_difference_m": float(np.sqrt(np.mean(np.sum((xs - xl) ** 2, axis=1)))),
            "max_x_difference_m": float(np.sqrt(np.max(np.sum((xs - xl) ** 2, axis=1)))),
            "sim_rms_error_m": summary["rms_error_m"], "sim_faults": [str(f["reason"]) for f in summary["faults"]],
            "x_difference_m_series": np.sqrt(np.sum((xs - xl) ** 2, axis=1)),
            "sim_error_m_series": np.array([math.dist(a, b) for a, b in zip(xs, [d.x_ref_m for d in logged[:n]])])}


def logged_tracking(cfg: OmniConfig, logged: list) -> tuple[float, bool]:
    """The log's rms error against x_ref, and whether its law tracks x_ref at all
    (``Law.tracks_reference``: an excitation's error against x_ref means nothing)."""
    acc = SummaryAccumulator(cfg)
    for d in logged:
        acc.add(d)
    s = acc.result()
    return s["rms_error_m"], s.get("tracks_reference", True)


def compare(log: Path, plant_file: Path, progress: Callable[[int], None] | None = None,
            run: tuple[OmniConfig, list, list[float]] | None = None) -> dict[str, Any]:
    """Both re-runs against the log (`run`: the log's logged_run, if read already);
    `progress(done)` every 500 simulated cycles, counting both re-runs."""
    cfg, logged, zeroed = run or logged_run(log)
    plant = plant_sections(plant_file)
    twin = rerun(cfg, logged, plant, progress)
    nominal = rerun(cfg, logged, None, None if progress is None else (lambda done: progress(len(logged) + done)))
    rms_log, tracks = logged_tracking(cfg, logged)
    out = {"log": str(log), "plant": str(plant_file), "cycles": len(logged), "logged_rms_error_m": rms_log,
           "tracks_reference": tracks,
           "twin": twin, "nominal": nominal, "device_zeroed_periods": len(zeroed),
           "device_zeroed_first_s": zeroed[0] if zeroed else None}
    for k in ("twin", "nominal"):
        r = out[k]
        r["tracking_rms_relative_difference"] = (r["sim_rms_error_m"] - rms_log) / rms_log if rms_log else None
    out["logged_error_m_series"] = np.array([math.dist(d.x_m, d.x_ref_m) for d in logged])
    out["t_s"] = np.array([d.t_s for d in logged])
    return out


def body(r: dict[str, Any]) -> dict[str, Any]:
    """twin.json: the figures without the series."""
    strip = lambda d: {k: v for k, v in d.items() if not k.endswith("_series")}   # noqa: E731
    return {"log": r["log"], "plant": r["plant"], "cycles": r["cycles"], "logged_rms_error_m": r["logged_rms_error_m"],
            "tracks_reference": r["tracks_reference"],
            "device_zeroed_periods": r["device_zeroed_periods"], "device_zeroed_first_s": r["device_zeroed_first_s"],
            "twin": strip(r["twin"]), "nominal": strip(r["nominal"])}


def format_report(r: dict[str, Any]) -> str:
    rows = [("", "twin", "nominal emulator")]
    t, n = r["twin"], r["nominal"]
    mm = lambda v: f"{v * 1e3:.4f} mm"   # noqa: E731
    if r.get("tracks_reference", True):
        rows += [("rms tracking error, log", mm(r["logged_rms_error_m"]), mm(r["logged_rms_error_m"])),
                 ("rms tracking error, sim", mm(t["sim_rms_error_m"]), mm(n["sim_rms_error_m"])),
                 ("  relative to the log", f"{t['tracking_rms_relative_difference'] * 100:+.1f} %",
                  f"{n['tracking_rms_relative_difference'] * 100:+.1f} %")]
    else:   # the law tracks a reference of its own (an excitation): the θ and x rows are the gap
        rows += [("rms tracking error", "—", "—")]
    rows += [("rms θ difference", f"{t['rms_theta_difference_rad'] * 1e3:.3f} mrad",
              f"{n['rms_theta_difference_rad'] * 1e3:.3f} mrad"),
             ("rms x difference", mm(t["rms_x_difference_m"]), mm(n["rms_x_difference_m"])),
             ("max x difference", mm(t["max_x_difference_m"]), mm(n["max_x_difference_m"])),
             ("faults in the sim", ",".join(t["sim_faults"]) or "none", ",".join(n["sim_faults"]) or "none")]
    text = "\n".join(f"  {a:<26}  {b:>18}  {c:>18}" for a, b, c in rows)
    if r["device_zeroed_periods"]:
        text += (f"\n  note: in {r['device_zeroed_periods']} of the log's periods (the first at "
                 f"{r['device_zeroed_first_s']:.2f} s) the device applied zero torque (its watchdog: a stall of the "
                 f"host or the link); the re-runs have no such stall, so from there the gap is not the plant's alone")
    return text


def draw(r: dict[str, Any], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = r["t_s"]
    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    a.plot(t, r["logged_error_m_series"] * 1e3, label="log", lw=1)
    for k, style in (("twin", "-"), ("nominal", "--")):
        s = r[k]["sim_error_m_series"]
        a.plot(t[:len(s)], s * 1e3, style, label=f"sim on the {k}", lw=1)
        d = r[k]["x_difference_m_series"]
        b.plot(t[:len(d)], d * 1e3, style, label=f"{k} − log", lw=1)
    a.set_ylabel("|x_ref − x| [mm]")
    a.set_yscale("log")
    a.legend(fontsize=8)
    b.set_ylabel("|x_sim − x_log| [mm]")
    b.set_xlabel("t [s]")
    b.legend(fontsize=8)
    fig.suptitle("twin: the logged run against its re-run on the twin and on the nominal emulator")
    fig.tight_layout()
    p = out / "twin.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return p
