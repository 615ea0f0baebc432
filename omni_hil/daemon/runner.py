"""``omni-hil run``: the runner that wires the daemon's decisions to the world.

``DaemonCore`` (daemon_core.py) decides everything; this module gives it its inputs and
carries out its outputs: states from the transport (``transport.DaemonPort``, or
``memory_port.MemoryPort`` in tests) with their receive time, operator requests, a timer
for stale input, the clock that stamps commands and measures compute time, the flight
recorder, the log channel, status, systemd and signals.

Each valid state runs one cycle on the transport's thread that delivered it: the device's
clock drives the loop. The main thread serves ``ctl``, runs the stale timer, publishes
status at a low rate (built under the lock, encoded and put outside it) and pings systemd;
one lock keeps the two apart. Every input that leads to a decision is recorded on
/omni/io with the decisions, so replay can re-run them (docs/logs.md "Replay").
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import orjson

from omni_hil.runtime import realtime, security
from omni_hil.runtime.lifecycle import Process
from omni_hil.daemon import report
from omni_hil.control import safety
from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.daemon.core import DaemonCore
from omni_hil.daemon.journal import Journal
from omni_hil.runtime.sdnotify import SdNotify
from omni_hil.control.metrics import json_safe
from omni_hil.daemon.supervisor import Mode
from omni_hil.runtime.transport import DaemonPort
from omni_hil import provenance

# On stop, the daemon answers states with zero torque for this many periods before it
# closes its session: a message put just before close may never leave.
STOP_DRAIN_PERIODS = 3


class Daemon:
    def __init__(self, cfg: OmniConfig, out_dir: Path | None = None, notify: SdNotify | None = None,
                 live: bool = False, clock: Callable[[], int] = time.monotonic_ns):
        self.cfg = cfg
        self.out_dir = out_dir
        self.notify = notify or SdNotify()
        self.live = live
        self.clock = clock
        self.core = DaemonCore(cfg)
        self.codec = self.core.codec
        self.keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
        self.period_ns = cfg.loop.period_ns
        self._lock = threading.Lock()
        self._port: Any = None
        self._closing = False
        self._stop = False
        self._device_alive = False
        self._t_start_ns = clock()
        self._mode_at_stop: Mode | None = None
        self._recording_error_seen = False
        self.journal = Journal()
        self.recording: dict[str, Any] | None = None
        self.profile: Any = None       # profile.Profile when run with --profile (profile.instrument)
        provenance.git_commit()    # asked now, once: no git process once states flow (summary, recorder)

    # ------------------------------------------------------------------ inputs
    def on_state(self, payload: bytes, rx_ns: int) -> None:
        """The transport's thread: the cycle runs right here, with no hand-off to another
        thread (a wake-up and a GIL transfer per cycle). The lock keeps it apart from the
        main thread's ctl, status and timer."""
        with self._lock:
            if not self._closing:
                self._cycle(payload, rx_ns)

    def _on_device(self, alive: bool) -> None:
        self._device_alive = alive

    def request_stop(self) -> None:
        self._stop = True

    @property
    def stopped_by_signal(self) -> bool:
        return self._stop

    # ------------------------------------------------------------------ one state
    def _cycle(self, payload: bytes, rx_ns: int) -> None:
        core = self.core
        o = core.on_state(payload, rx_ns)
        if o.msg is None:
            self.journal.rejected(rx_ns, payload, o.decisions)
            return
        self.notify.ready(status="link up, IDLE")
        out = self.codec.encode_command(o.msg.seq, self.clock(), o.command)
        self._port.put_command(out)
        done_ns = self.clock()
        self.journal.cycle(o, rx_ns, payload, out, done_ns, o.decisions + core.replied(o, rx_ns, done_ns))
        rec = self.journal.rec
        if rec is not None and rec.error is not None and not self._recording_error_seen:
            self._recording_error_seen = True
            print(f"omni-hil run: recording failed: {rec.error}", file=sys.stderr)
            self.journal.log(core.recording_failed(done_ns), done_ns)

    # ------------------------------------------------------------------ the main thread's pass
    def serve_ctl(self, now_ns: int) -> None:
        """Answer every pending operator request. Holds the lock."""
        while (req := self._port.poll_ctl()) is not None:
            payload, reply = req
            answer, decisions = self.core.on_ctl(payload, now_ns)
            self.journal.input("ctl", now_ns, payload, decisions)
            answer["status"] = self.status(now_ns)
            reply(json.dumps(json_safe(answer), allow_nan=False).encode())

    def on_timer(self, now_ns: int) -> None:
        """Stale input between samples. Holds the lock."""
        self.journal.input("timer", now_ns, b"", self.core.on_timer(now_ns))

    # ------------------------------------------------------------------ status and summary
    @property
    def deadline_misses(self) -> int:
        return self.core.timing.deadline_misses

    def status(self, now_ns: int | None = None) -> dict[str, Any]:
        """A snapshot; NaN before the first measurement (strict JSON once through json_safe or orjson)."""
        now_ns = self.clock() if now_ns is None else now_ns
        return report.status(self.core, self.cfg, now_ns, self._t_start_ns, self._device_alive, self.rec)

    def summary(self) -> dict[str, Any]:
        s = report.summary(self.core, self._t_start_ns, self._mode_at_stop, self.rec)
        if self.profile is not None:
            s["profile"] = self.profile.summary()
        return s

    def write_summary(self) -> Path | None:
        return None if self.out_dir is None else report.write_summary(self.summary(), self.out_dir)

    # ------------------------------------------------------------------ lifecycle
    @property
    def rec(self):
        """The flight recorder (the journal's), None when not recording."""
        return self.journal.rec

    @rec.setter
    def rec(self, rec) -> None:
        self.journal.rec = rec

    def attach(self, port: Any, prepare: Callable[[], None] | None = None) -> None:
        """Wire to a transport (DaemonPort, MemoryPort): from here on states run cycles.
        ``prepare`` readies the process for the loop (realtime.prepare_loop) in between."""
        self._port = port.open(self._on_device)
        if prepare is None:
            realtime.prepare_loop(self.cfg.realtime)
        else:
            prepare()
        port.receive_states(self.on_state)

    def leave_at_zero(self) -> None:
        """On the way out, whatever state we were in: the device is left with zero torque."""
        self._closing = True
        self.notify.stopping()
        last = self.core.gate.last_seq
        if last is not None:
            try:
                self._port.put_command(self.codec.encode_command(last, self.clock(), safety.ZERO))
            except Exception:
                pass

    def close_journal(self) -> None:
        """The recorder's file finished, and the run's summary written (once the link came up)."""
        self.recording = self.rec.close() if self.rec is not None else None
        if self._port is not None:      # the link came up: the run has a summary
            self.write_summary()

    def serve(self, duration_s: float | None = None, sleep: Callable[[float], None] = time.sleep) -> None:
        """The main thread's loop until stop (or duration_s), then a drain of zero torque."""
        cfg = self.cfg
        status_period_ns = round(1e9 / cfg.daemon.status_rate_hz)
        next_status_ns = self.clock()
        stale_ns = self.core.stale_ns
        idle_wait_ns = min(stale_ns, 50_000_000)
        end_ns = None if duration_s is None else self.clock() + round(duration_s * 1e9)
        drain_until_ns: int | None = None
        while True:
            now_ns = self.clock()
            st = None
            with self._lock:
                if (self._stop or (end_ns is not None and now_ns >= end_ns)) and drain_until_ns is None:
                    # Stop: disable now, and keep answering every state with zero torque for a
                    # few periods, so the device has our "disabled" before the session goes.
                    self._mode_at_stop = self.core.modes.mode
                    self.journal.input("stop", now_ns, b"", self.core.stop(now_ns))
                    drain_until_ns = now_ns + STOP_DRAIN_PERIODS * self.period_ns
                if drain_until_ns is not None and now_ns >= drain_until_ns:
                    self._closing = True
                    break
                self.serve_ctl(now_ns)
                self.on_timer(now_ns)
                if now_ns >= next_status_ns:
                    next_status_ns = now_ns + status_period_ns
                    st = self.status(now_ns)
                if not self.core.timing.in_a_run_of_misses:
                    self.notify.watchdog()
                # wake when the input would turn stale (or a stall end), or to serve ctl and status
                wake_ns = min(self.core.wake_ns() or now_ns + idle_wait_ns, next_status_ns)
            if st is not None:       # encoded and put outside the lock
                publish_status(st, now_ns, self._port, self.rec, self.notify)
            sleep(max(0.0, (wake_ns - self.clock()) * 1e-9))


def publish_status(st: dict[str, Any], now_ns: int, port: Any, rec: Any, notify: SdNotify) -> None:
    """A status snapshot out: on the status channel, in the log, and as systemd's line.
    orjson writes NaN as null (strict JSON) in a microsecond; json.dumps took 20 (warm),
    and everything the main thread does holds the GIL the next state's cycle waits for."""
    port.put_status(orjson.dumps(st))
    if rec is not None:
        rec.status(now_ns, st)
    notify.status(f"{st['mode']} cycles={st['cycles']} misses={st['deadline_misses']}"
                  + (f" fault={st['fault']}" if st["fault"] else ""))


def _endpoints(cfg: OmniConfig) -> str:
    e = cfg.transport.daemon
    parts = [f"{what} {', '.join(eps)}" for what, eps in (("connect", e.connect), ("listen", e.listen)) if eps]
    return "; ".join(parts) or "no endpoints (multicast scouting only)"


def start_line(d: Daemon, config_name: str, duration_s: float | None) -> str:
    """What ``omni-hil run`` is about to do, in one line: the config, the device, the rate,
    the endpoints, whether it records, how long."""
    cfg = d.cfg
    if d.rec is not None:
        rec = f"recording to {d.out_dir} (a log, and summary.json at exit)"
    elif d.out_dir is not None:
        rec = f"not recording (recording.enabled is false); summary.json to {d.out_dir} at exit"
    else:
        rec = "not recording, no summary (--out DIR records)"
    until = f"for {duration_s:g} s" if duration_s is not None else "until SIGTERM or Ctrl-C"
    return (f"config {config_name}: device {cfg.transport.device_id} at {cfg.loop.rate_hz:g} Hz, "
            f"{_endpoints(cfg)}; {rec}; {until}. IDLE until `omni-hil ctl enable`")


def end_line(d: Daemon, s: dict[str, Any], waited_s: float, uptime_s: float) -> tuple[str, bool]:
    """What the run did, in one line, and whether a device ever answered: the states it
    answered, the control cycles, the faults, where it wrote. waited_s: since the link
    opened (the start line); uptime_s: since the daemon began, the clock of its faults'
    times (summary.json's t_s)."""
    cfg = d.cfg
    if s["samples_handled"] == 0:
        rejected = sum(s["rejected"].values())
        if rejected:
            why = ", ".join(f"{k} {v}" for k, v in sorted(s["rejected"].items()))
            return (f"no valid state from device {cfg.transport.device_id} in {waited_s:.1f} s: {rejected} "
                    f"rejected ({why}); see docs/wire-protocol.md"), False
        return (f"no device answered in {waited_s:.1f} s (device {cfg.transport.device_id}, {_endpoints(cfg)}): "
                f"is omni-emulator or omni-bridge running, on the same endpoints and transport.device_id?"
                + (" Stopped by a signal: exit 0." if d.stopped_by_signal else "")), False
    faults = s["faults"]
    fault = ("no fault" if not faults else
             f"{len(faults)} fault{'s' if len(faults) > 1 else ''} (last: {faults[-1]['reason']} at {faults[-1]['t_s']:.2f} s)")
    wrote = ([str(d.out_dir / "summary.json")] if d.out_dir is not None else []) + \
        [str(f) for f in (d.recording or {}).get("files", [])]
    return (f"stopped {uptime_s:.1f} s after start: {s['samples_handled']} states answered, {s['cycles']} control cycles, "
            f"{s['deadline_misses']} deadline misses, {fault}, {s['mode_at_stop']} at stop; "
            + (f"wrote {', '.join(wrote)}" if wrote else "wrote nothing (no --out)")), True


def run(d: Daemon, duration_s: float | None = None, config_name: str = "default") -> int:
    """``omni-hil run``: the daemon in the process lifecycle, until a signal or duration_s.
    A line on stderr at start and one at exit. Exit 1 when the run's --duration ended and
    no device ever answered; a signal (systemd's stop, Ctrl-C) is an operator's stop and
    exits 0 even then, with the line saying so (configs/omni-hil@.service)."""
    cfg = d.cfg
    with Process("omni-hil run") as proc:
        login = security.login(cfg, "controller")   # a bad password or certificate fails here, nothing open
        proc.catch_signals(on_stop=d.request_stop, file_size_fails_writes=True)
        # before the link: an unwritable log path fails here, with nothing open
        d.journal.open(cfg, d.out_dir, d.live)
        proc.on_exit(d.close_journal)
        d.os_settings = proc.os_settings(cfg, cfg.realtime.daemon_cpus)
        port = DaemonPort(cfg.transport, d.keys, login)
        proc.on_exit(port.close)
        d.attach(port)
        proc.on_exit(d.leave_at_zero)
        proc.say(start_line(d, config_name, duration_s))
        waiting_from_ns = d.clock()
        d.notify.status("waiting for the device")
        d.serve(duration_s)
    now_ns = d.clock()
    line, answered = end_line(d, d.summary(), (now_ns - waiting_from_ns) * 1e-9, (now_ns - d._t_start_ns) * 1e-9)
    proc.say(line)
    return 0 if answered or d.stopped_by_signal else 1
