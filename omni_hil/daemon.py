"""The controller daemon, ``omni-hil run``: device-clocked, one torque reply per state.

Each valid state sample runs one control step and sends one command, on the Zenoh thread
that delivered it: the device's clock drives the loop, and no clock of ours fights it.
The main thread serves operator requests (``ctl``), detects stale input, publishes status
at a low rate and pings systemd; a lock keeps the two apart.

Deadline monitoring on every cycle:
- compute time: state received → command sent, on the daemon's clock;
- reply latency: state sent → command received, reported back by the device;
- sequence gaps: samples that never arrived;
- stale input: no sample for ``daemon.stale_after_periods`` periods.
A cycle whose reply is late by either measure, or that follows a gap, is a missed
deadline; ``daemon.max_consecutive_misses`` in a row, any stale input while running, a
device fault bit, or the device's watchdog zeroing our torque, mean FAULT.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path
from typing import Any

from . import __version__, realtime, safety, security, wire
from .config import OmniConfig
from .sdnotify import SdNotify
from .recorder import Recorder
from .schemas import LOG_ERROR, LOG_INFO, LOG_WARNING
from .stats import LatencyStats
from .step import ControlStep, CycleState, Sample
from .summary import SummaryAccumulator, json_safe
from .supervisor import Mode, StillnessGate, Supervisor
from .transport import Link


# On stop, the daemon answers states with zero torque for this many periods before it
# closes its session: a message put just before close may never leave.
STOP_DRAIN_PERIODS = 3

# How a cycle can miss its deadline, as counted in deadline_misses_by_kind:
#   gap              its sample never arrived (a sequence gap)
#   after_next_tick  the reply reached the device after its next tick: it applied an older one
#   reply_latency    the reply reached the device later than reply_deadline_periods
#   compute          the reply left the daemon later than that
MISS_KINDS = ("gap", "after_next_tick", "reply_latency", "compute")


class Daemon:
    def __init__(self, cfg: OmniConfig, out_dir: Path | None = None, notify: SdNotify | None = None,
                 live: bool = False):
        self.cfg = cfg
        self.out_dir = out_dir
        self.notify = notify or SdNotify()
        self.codec = wire.Codec(cfg.transport.device_id, cfg.device.counts_per_rev)
        self.keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
        self.step = ControlStep(cfg)
        self.sup = Supervisor()
        d = cfg.daemon
        window = 0 if d.start_at_rest_window_s == 0 else max(1, round(d.start_at_rest_window_s * cfg.loop.rate_hz))
        self.still = StillnessGate(window, d.start_at_rest_motion_rad / self.step.rad_per_count)
        self.arm_timeout_ns = round(d.start_at_rest_timeout_s * 1e9)
        self.period_ns = cfg.loop.period_ns
        self.stale_ns = round(cfg.daemon.stale_after_periods * self.period_ns)
        self.deadline_ns = round(cfg.daemon.reply_deadline_periods * self.period_ns)
        self._lock = threading.Lock()
        self._send = None
        self._closing = False
        self._stop = False
        self._bridge_alive = False
        self._t_start_ns = time.monotonic_ns()
        # per-run state
        self._ctrl: CycleState | None = None
        self._last_seq: int | None = None
        self._last_rx_ns = 0
        self._last_reply_seq: int | None = None
        self._running_cycles = 0
        self._consecutive_misses = 0
        self._out_of_order = 0               # samples not newer than the last, this run
        self._mode_at_stop: Mode | None = None
        self._run_index = -1                 # increments each time RUNNING starts
        self._recording_error_seen = False
        self._last_missed_seq: int | None = None
        self._last_applied_seq: int | None = None
        self.rec: Recorder | None = None
        self.live = live
        # counters
        self.acc = SummaryAccumulator(cfg)
        self.latency = LatencyStats()
        self.compute = LatencyStats()
        self.period = LatencyStats()         # interval between samples while RUNNING
        self.cycles_total = 0
        self.misses_by_kind = {k: 0 for k in MISS_KINDS}
        self.seq_gaps = 0
        self.max_gap_ns = 0                  # largest interval between samples while RUNNING
        self.rejected: dict[str, int] = {}
        self.faults: list[dict[str, Any]] = []

    # ------------------------------------------------------------------ callbacks
    def _on_state(self, payload: bytes) -> None:
        """Runs on Zenoh's receive thread: the cycle runs right here, with no hand-off to
        another thread (a thread wake-up and a GIL transfer per cycle). The lock keeps it
        apart from the main thread's ctl, status and stale checks."""
        rx_ns = time.monotonic_ns()
        with self._lock:
            if not self._closing:
                self._handle_sample(rx_ns, payload, self._send)

    def _on_bridge(self, alive: bool) -> None:
        self._bridge_alive = alive

    def request_stop(self, *_: object) -> None:
        self._stop = True

    # ------------------------------------------------------------------ helpers
    def _now_s(self, t_ns: int) -> float:
        return (t_ns - self._t_start_ns) * 1e-9

    def link_up(self, now_ns: int) -> bool:
        return self._last_seq is not None and now_ns - self._last_rx_ns <= self.stale_ns

    def _event(self, t_ns: int, level: int, message: str) -> None:
        if self.rec is not None:
            self.rec.event(t_ns, level, message)

    def _transitions_logged(self, before: int) -> None:
        for e in self.sup.events[before:]:
            self._event(e.t_ns, LOG_ERROR if e.new is Mode.FAULT else LOG_INFO,
                        f"{e.old.value} -> {e.new.value}: {e.reason}")

    def _fault(self, t_ns: int, reason: str) -> None:
        n = len(self.sup.events)
        if self.sup.fault(t_ns, reason):
            self._ctrl = None
            self.faults.append({"t_s": round(self._now_s(t_ns), 6), "t_mono_s": t_ns * 1e-9, "reason": reason})
            self._transitions_logged(n)

    def _reject(self, reason: str, rx_ns: int = 0, payload: bytes = b"") -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        if self.rec is not None and payload:
            self.rec.rejected(rx_ns, payload, reason)

    def _miss(self, t_ns: int, seq: int, kind: str, what: str) -> None:
        """Cycle `seq` missed its deadline. A cycle is counted once, whichever checks saw it,
        under the kind that saw it first (MISS_KINDS)."""
        if seq == self._last_missed_seq:
            return
        self._last_missed_seq = seq
        self.misses_by_kind[kind] += 1
        self._consecutive_misses += 1
        self._event(t_ns, LOG_WARNING, f"deadline miss: {what}")
        if self._consecutive_misses >= self.cfg.daemon.max_consecutive_misses:
            self._fault(t_ns, "deadline_misses")

    @property
    def deadline_misses(self) -> int:
        return sum(self.misses_by_kind.values())

    def status(self, now_ns: int | None = None) -> dict[str, Any]:
        now_ns = time.monotonic_ns() if now_ns is None else now_ns
        return {
            "version": 1,
            "software": __version__,
            "device_id": self.cfg.transport.device_id,
            "mode": self.sup.mode.value,
            "fault": self.sup.fault_reason,
            "link_up": self.link_up(now_ns),
            "bridge_alive": self._bridge_alive,
            "rate_hz": self.cfg.loop.rate_hz,
            "cycles": self.cycles_total,
            "running_cycles": self._running_cycles,
            "deadline_misses": self.deadline_misses,
            "deadline_misses_by_kind": dict(self.misses_by_kind),
            "seq_gaps": self.seq_gaps,
            "max_sample_gap_ms": self.max_gap_ns / 1e6,
            "rejected": dict(self.rejected),
            "latency_us": self.latency.summary(),
            "compute_us": self.compute.summary(),
            "recording": None if self.rec is None else {
                "files": [p.name for p in self.rec.files], "dropped": self.rec.dropped, "error": self.rec.error},
            "uptime_s": round(self._now_s(now_ns), 3),
            "last_sample_mono_s": self._last_rx_ns * 1e-9 if self._last_seq is not None else None,
            "faults": self.faults[-10:],
            "arming": None if self.sup.mode is not Mode.ARMED else self._arming(),
        }

    def _arming(self) -> dict[str, Any]:
        """Why ARMED has not started yet: how far each joint moved over the window so far."""
        return {"waiting_for": "the arm to be still",
                "window_samples": [self.still.filled, self.still.samples],
                "moved_rad": [round(c * self.step.rad_per_count, 6) for c in self.still.spans()],
                "max_rad": self.cfg.daemon.start_at_rest_motion_rad,
                "disarms_in_s": round(max(0.0, (self.sup.armed_ns + self.arm_timeout_ns - time.monotonic_ns()) * 1e-9), 3)}

    def _ctl(self, payload: bytes, now_ns: int) -> dict[str, Any]:
        try:
            req = json.loads(payload.decode("utf-8") or "{}")
            cmd = req.get("cmd", "status") if isinstance(req, dict) else None
        except (UnicodeDecodeError, json.JSONDecodeError):
            cmd = None
        n = len(self.sup.events)
        if cmd == "enable":
            ok, msg = self.sup.enable(now_ns, self.link_up(now_ns))
            if len(self.sup.events) > n:     # IDLE → ARMED: stillness counts from here on
                self.still.clear()
        elif cmd == "disable":
            ok, msg = self.sup.disable(now_ns)
            self._ctrl = None
        elif cmd == "reset":
            ok, msg = self.sup.reset(now_ns)
            self._ctrl = None
        elif cmd == "status":
            ok, msg = True, self.sup.mode.value
        else:
            return {"ok": False, "message": "unknown request: expected {\"cmd\": status|enable|disable|reset}"}
        self._transitions_logged(n)
        return {"ok": ok, "message": msg, "status": self.status(now_ns)}

    # ------------------------------------------------------------------ one sample
    def _handle_sample(self, rx_ns: int, payload: bytes, send) -> None:
        try:
            m = self.codec.decode_state(payload)
        except wire.WireError as exc:
            self._reject(str(exc), rx_ns, payload)
            return
        mode = self.sup.mode
        if self._last_seq is not None and m.seq <= self._last_seq:
            if mode is Mode.RUNNING:
                self._reject("old_seq", rx_ns, payload)   # duplicated or reordered: never answered twice
                self._out_of_order += 1
                if self._out_of_order > self.cfg.daemon.max_out_of_order_samples:
                    self._fault(rx_ns, "out_of_order_samples")   # two publishers, or a link replaying
                return
            # outside RUNNING a repeated or restarted sequence is just the device talking
        elif self._last_seq is not None and m.seq > self._last_seq + 1 and mode is Mode.RUNNING:
            self.seq_gaps += m.seq - self._last_seq - 1
            self._miss(rx_ns, m.seq, "gap", f"{m.seq - self._last_seq - 1} samples missing before seq {m.seq}")
        gap_ns = rx_ns - self._last_rx_ns
        first_sample_of_link = self._last_seq is None
        self._last_seq, self._last_rx_ns = m.seq, rx_ns
        self.cycles_total += 1
        if not first_sample_of_link and self.sup.mode is Mode.RUNNING:
            self.max_gap_ns = max(self.max_gap_ns, gap_ns)
            self.period.add_ns(gap_ns)
            if gap_ns > self.stale_ns:
                self._fault(rx_ns, "stale_input")
        self.notify.ready(status="link up, IDLE")

        if self.sup.mode is Mode.RUNNING and self._running_cycles > 0:
            # how the previous reply fared, as the device saw it
            prev = self._last_reply_seq
            if m.applied_cmd_seq != prev:
                self._miss(rx_ns, prev, "after_next_tick", f"the device applied the command for seq {m.applied_cmd_seq}, not {prev}")
            elif m.applied_cmd_latency_ns > self.deadline_ns:
                self._miss(rx_ns, prev, "reply_latency", f"reply latency {m.applied_cmd_latency_ns / 1000:.0f} us for seq {prev}")
            else:
                self._consecutive_misses = 0
            if m.applied_cmd_latency_ns >= 0 and m.applied_cmd_seq != self._last_applied_seq:
                self.latency.add_ns(m.applied_cmd_latency_ns)   # each command once, late ones included
            if m.flags & wire.FLAG_WATCHDOG:
                self._fault(rx_ns, "device_watchdog")
        self._last_applied_seq = m.applied_cmd_seq
        if m.faults and self.sup.mode in (Mode.ARMED, Mode.RUNNING):
            self._fault(rx_ns, f"device_fault_0x{m.faults:x}")

        if self.sup.mode is Mode.ARMED:
            n = len(self.sup.events)
            if self.still.push(m.counts):     # the arm is still: the controller starts here
                self.sup.start(rx_ns)
                self._ctrl = None
                self._running_cycles = 0
                self._consecutive_misses = 0
                self._out_of_order = 0
                self._run_index += 1
            elif rx_ns - self.sup.armed_ns > self.arm_timeout_ns:
                self.sup.disable(rx_ns, reason=f"arm not still within {self.cfg.daemon.start_at_rest_timeout_s:g} s of enable")
            self._transitions_logged(n)

        command = safety.ZERO
        diag = ctrl = None
        if self.sup.mode is Mode.RUNNING:
            ctrl, command, diag = self.step.step(self._ctrl, Sample(m.seq, m.device_time_ns, m.counts))
            self._ctrl = ctrl                # (a fault below drops it; the record keeps this cycle's)
            self._running_cycles += 1
            self.acc.add(diag)
            if diag.new_fault is not None:
                self._fault(rx_ns, diag.new_fault)
                command = safety.ZERO
        out = self.codec.encode_command(m.seq, time.monotonic_ns(), command)
        send(out)
        self._last_reply_seq = m.seq
        done_ns = time.monotonic_ns()
        self.compute.add_ns(done_ns - rx_ns)
        if self.sup.mode is Mode.RUNNING and done_ns - rx_ns > self.deadline_ns:
            self._miss(done_ns, m.seq, "compute", f"compute {(done_ns - rx_ns) / 1000:.0f} us at seq {m.seq}")
        if self.rec is not None:
            self.rec.cycle(m.seq, rx_ns, self._run_index if diag is not None else None, payload, out, diag,
                           ctrl, done_ns - rx_ns,
                           m.applied_cmd_latency_ns if m.applied_cmd_latency_ns >= 0 else None)
            if self.rec.error is not None and not self._recording_error_seen:
                self._recording_error_seen = True
                self._on_recording_error(done_ns)

    def _on_recording_error(self, t_ns: int) -> None:
        """The writer failed (disk full, I/O error). Policy from recording.on_write_error."""
        import sys

        print(f"omni-hil run: recording failed: {self.rec.error}", file=sys.stderr)  # type: ignore[union-attr]
        if self.cfg.recording.on_write_error == "stop":
            self._fault(t_ns, "recording_failed")

    def _open_recorder(self) -> None:
        if not self.cfg.recording.enabled:
            return
        if self.out_dir is None:
            import sys

            print("omni-hil run: no --out directory: not recording", file=sys.stderr)
            return
        stem = "run-" + time.strftime("%Y%m%d-%H%M%S")
        offset = time.time_ns() - time.monotonic_ns()   # MCAP log times are wall-clock ns
        self.rec = Recorder(self.cfg, self.out_dir, stem, "daemon", log_time_offset_ns=offset, live=self.live)

    # ------------------------------------------------------------------ main loop
    def run(self, duration_s: float | None = None) -> int:
        cfg = self.cfg
        login = security.login(cfg, "controller")   # a bad password or certificate fails here, nothing open
        old = {s: signal.signal(s, self.request_stop) for s in (signal.SIGTERM, signal.SIGINT)}
        # a file-size limit (RLIMIT_FSIZE) must fail the write, not kill the controller
        old[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        self._open_recorder()       # before the link: an unwritable log path fails here, with nothing open
        self.os_settings = realtime.apply_os_settings(cfg.realtime, cfg.realtime.daemon_cpus, "omni-hil run")
        try:
            link = Link(cfg.transport, "daemon", login=login).open()
        except Exception:
            if self.rec is not None:
                self.rec.close()
            raise
        try:
            self._send = link.publisher(self.keys.command)
            publish_status = link.publisher(self.keys.status, realtime=False)
            poll_ctl = link.queryable(self.keys.ctl)
            link.watch_liveliness(self.keys.alive_bridge, self._on_bridge)
            link.token(self.keys.alive_controller)
            realtime.prepare_loop()
            link.subscribe(self.keys.state, self._on_state)   # from here on, samples run cycles
            self.notify.status("waiting for the device")
            status_period_ns = round(1e9 / cfg.daemon.status_rate_hz)
            next_status_ns = time.monotonic_ns()
            idle_wait_ns = min(self.stale_ns, 50_000_000)
            end_ns = None if duration_s is None else time.monotonic_ns() + round(duration_s * 1e9)
            drain_until_ns: int | None = None
            while True:
                now_ns = time.monotonic_ns()
                with self._lock:
                    if (self._stop or (end_ns is not None and now_ns >= end_ns)) and drain_until_ns is None:
                        # Stop: disable now, and keep answering every state with zero torque for a
                        # few periods, so the device has our "disabled" before the session goes.
                        self._mode_at_stop = self.sup.mode
                        self.sup.disable(now_ns, reason="stop")
                        self._ctrl = None
                        drain_until_ns = now_ns + STOP_DRAIN_PERIODS * self.period_ns
                    if drain_until_ns is not None and now_ns >= drain_until_ns:
                        self._closing = True
                        break
                    while (req := poll_ctl()) is not None:
                        payload, reply = req
                        reply(json.dumps(self._ctl(payload, now_ns)).encode())
                    self._check_stale(now_ns)
                    if now_ns >= next_status_ns:
                        next_status_ns = now_ns + status_period_ns
                        st = self.status(now_ns)
                        publish_status(json.dumps(st).encode())
                        if self.rec is not None:
                            self.rec.status(now_ns, st)
                        self.notify.status(f"{st['mode']} cycles={st['cycles']} misses={st['deadline_misses']}"
                                           + (f" fault={st['fault']}" if st["fault"] else ""))
                    if self._consecutive_misses < cfg.daemon.max_consecutive_misses:
                        self.notify.watchdog()
                    # wake when the input would turn stale, or to serve ctl and status
                    if self.sup.mode in (Mode.ARMED, Mode.RUNNING) and self._last_seq is not None:
                        wake_ns = self._last_rx_ns + self.stale_ns + 1
                    else:
                        wake_ns = now_ns + idle_wait_ns
                    wake_ns = min(wake_ns, next_status_ns)
                time.sleep(max(0.0, (wake_ns - time.monotonic_ns()) * 1e-9))
        finally:
            self._closing = True
            self.notify.stopping()
            if self._send is not None and self._last_seq is not None:
                try:  # leave the device with zero torque, whatever state we were in
                    self._send(self.codec.encode_command(self._last_seq, time.monotonic_ns(), safety.ZERO))
                except Exception:
                    pass
            link.close()
            for s, h in old.items():
                signal.signal(s, h)
            if self.rec is not None:
                self.recording = self.rec.close()
            self.write_summary()
        return 0

    def _check_stale(self, now_ns: int) -> None:
        """No sample for stale_after_periods while ARMED or RUNNING: FAULT. Holds the lock."""
        if self.sup.mode is Mode.RUNNING or (self.sup.mode is Mode.ARMED and not self.link_up(now_ns)):
            if self._last_seq is not None and now_ns - self._last_rx_ns > self.stale_ns:
                if self.sup.mode is Mode.RUNNING:
                    self.max_gap_ns = max(self.max_gap_ns, now_ns - self._last_rx_ns)
                self._fault(now_ns, "stale_input")

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        s = self.acc.result()
        s["faults"] = list(self.faults)  # every latched fault, the control step's included (t_s: daemon uptime)
        s.update({
            "samples_handled": self.cycles_total,   # every valid state, answered (zero torque outside RUNNING)
            "deadline_misses": self.deadline_misses,
            "deadline_misses_by_kind": dict(self.misses_by_kind),
            "seq_gaps": self.seq_gaps,
            "max_sample_gap_ms": self.max_gap_ns / 1e6,
            "stale_after_ms": self.stale_ns / 1e6,
            "rejected": dict(self.rejected),
            "latency_us": self.latency.summary(),
            "compute_us": self.compute.summary(),
            "period_us": self.period.summary(),
            "mode_at_stop": (self._mode_at_stop or self.sup.mode).value,
            "recording": self.rec.counters() if self.rec is not None else None,
            "transitions": [{"t_s": round(self._now_s(e.t_ns), 6), "from": e.old.value, "to": e.new.value,
                             "reason": e.reason} for e in self.sup.events],
        })
        return s

    def write_summary(self) -> Path | None:
        if self.out_dir is None:
            return None
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / "summary.json"
        path.write_text(json.dumps(json_safe(self.summary()), indent=2, sort_keys=True) + "\n", encoding="utf-8")
        return path

