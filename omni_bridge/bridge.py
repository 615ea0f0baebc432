"""omni-bridge: every configured Omni on one HD scheduler, each behind the shared device
side (omni_hil.protocol.device_side) and on its own keys over Zenoh.

The servo callback runs once per HD scheduler tick (``bridge.servo_rate_hz``), on the
scheduler's thread, and in it, for each device: its frame, the joints and buttons, the
calibration check, the errors the library queued, and the torque (the newest fresh
enabled command, or zero) through HD_CURRENT_JOINT_TORQUE. Every
``servo_rate_hz / loop.rate_hz`` ticks it publishes one state per device (seq +1 per
state). The publisher drops rather than blocks (omni_hil.runtime.transport), so the callback
never waits on Zenoh; commands arrive on Zenoh's threads and only replace a reference.

Seq and device time come from the tick: tick = the servo periods elapsed on the monotonic
clock since the start; seq = tick // ticks_per_state; device time = seq × loop period. A
late callback therefore skips ticks (and, past a state's boundary, seqs: the daemon sees
a gap) instead of stretching time.

A fatal HD error (the scheduler's, or a broken call) zeroes every device's torque from
that tick on and latches FAULT_COMM; once a state has carried it, the bridge stops and
exits 1. An exception inside the callback zeroes the torque and ends the callback.

The main thread waits for a signal or a fatal error, then stops in this order: zero torque
for ``bridge.stop_zero_ticks`` ticks (and on, until the scheduler stops), hdStopScheduler,
hdUnschedule, force output off and hdDisableDevice, the Zenoh session closed, one JSON
report line.
"""

from __future__ import annotations

import ctypes
import threading
import time
from typing import Callable

from omni_hil.runtime import realtime, security
from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.protocol.device_side import DeviceSide
from omni_hil.types import ZERO3
from omni_hil.runtime.sdnotify import SdNotify
from omni_hil.runtime.stats import LatencyStats
from omni_hil.runtime.lifecycle import Process

from . import hd
from .device import OmniDevice, classify
from .joint_map import JointMap


def joint_map(cfg_map) -> JointMap:
    return JointMap(tuple(cfg_map.sign), tuple(cfg_map.offset_rad), cfg_map.hd_elbow == "relative")


def make_devices(cfg: OmniConfig, lib: ctypes.CDLL) -> list[OmniDevice]:
    return [OmniDevice(lib, d.device_id or cfg.transport.device_id, d.hd_device_name, joint_map(d.joint_map),
                       cfg.device.counts_per_rev, cfg.device.torque_limit_nm, list(cfg.bridge.calibration_styles))
            for d in cfg.bridge.devices]


class Served:
    """One device and its protocol side, its key and its publisher."""

    def __init__(self, cfg: OmniConfig, dev: OmniDevice):
        self.dev = dev
        self.keys = wire.keys(cfg.transport.key_prefix, dev.device_id)
        self.side = DeviceSide(wire.Codec.from_config(cfg, dev.device_id), cfg.watchdog_ns)
        self.put: Callable[[bytes], None] = lambda data: None


class Bridge:
    def __init__(self, cfg: OmniConfig, lib: ctypes.CDLL, notify: SdNotify | None = None, force: bool = True):
        self.cfg = cfg
        self.lib = lib
        self.force = force
        self.notify = notify or SdNotify()
        self.served = [Served(cfg, d) for d in make_devices(cfg, lib)]
        self.servo_period_ns = round(1e9 / cfg.bridge.servo_rate_hz)
        self.ticks_per_state = cfg.servo_ticks_per_state
        self.period_ns = cfg.loop.period_ns
        self.callback_ns = LatencyStats()     # the servo callback's own duration
        self.callbacks = 0
        self.overruns = 0                      # callbacks longer than a servo period
        self.states = 0
        self.start_ns = 0
        self.seq = -1
        self.fatal: str | None = None
        self.fatal_published = False
        self.callbacks_done = False                # the callback returned HD_CALLBACK_DONE
        self._zero_ticks_left: int | None = None    # set on stop: ticks of zero torque to go
        self.stopped = threading.Event()           # zero torque has been applied for stop_zero_ticks
        self.wake = threading.Event()
        self._handle = 0
        self._callback = hd.CALLBACK(self._servo)  # kept: the library holds only a pointer to it

    # ------------------------------------------------------------ the servo callback
    def _servo(self, _user: int) -> int:
        t0 = time.perf_counter_ns()
        try:
            code = self._servo_tick(time.monotonic_ns())
        except BaseException as exc:            # never leave the device holding a torque
            self._fatal(f"servo callback: {exc.__class__.__name__}: {exc}")
            self._zero_all()
            code = hd.HD_CALLBACK_DONE
        dt = time.perf_counter_ns() - t0
        self.callback_ns.add_ns(dt)
        self.callbacks += 1
        if dt > self.servo_period_ns:
            self.overruns += 1
        if code == hd.HD_CALLBACK_DONE:
            self.callbacks_done = True
            self.stopped.set()
            self.wake.set()
        return code

    def _servo_tick(self, now_ns: int) -> int:
        if self.start_ns == 0:
            self.start_ns = now_ns
            self.notify.ready(status="servo loop running")
        tick = (now_ns - self.start_ns + self.servo_period_ns // 2) // self.servo_period_ns
        seq = tick // self.ticks_per_state
        publish = seq > self.seq
        if publish:
            self.seq = seq
        bits_by_handle = self._errors()
        stopping = self._zero_ticks_left is not None
        fatal = self.fatal is not None
        for s in self.served:
            dev, side = s.dev, s.side
            calib = dev.begin()
            side.note_faults(calib | bits_by_handle.get(dev.handle, 0) | bits_by_handle.get(-1, 0))
            if stopping or fatal or not self.force:
                if self.force:
                    side.applied(ZERO3, dev.apply_torque(ZERO3))
            else:
                side.tick(dev, now_ns)
            dev.end()
            if publish:
                r = dev.read()
                s.put(side.state(seq, r._replace(device_time_ns=seq * self.period_ns), time.monotonic_ns()))
        if publish:
            self.states += 1
            if fatal:
                self.fatal_published = True    # the fault is out: the main thread stops
                self.wake.set()
        if stopping:
            self._zero_ticks_left -= 1         # type: ignore[operator]
            if self._zero_ticks_left <= 0:     # type: ignore[operator]
                self.stopped.set()             # zero from here until the scheduler stops
        return hd.HD_CALLBACK_CONTINUE

    def _errors(self) -> dict[int, int]:
        """The HD errors queued since the last tick, as fault bits by device handle (-1: no
        device named); a fatal one is remembered for the main thread."""
        errs = hd.drain_errors(self.lib)
        if not errs:
            return {}
        handles = {s.dev.handle for s in self.served}
        out: dict[int, int] = {}
        for e in errs:
            bits, fatal = classify([e])
            key = e.hHD if e.hHD in handles else -1
            out[key] = out.get(key, 0) | bits
            text = hd.error_text(self.lib, e)
            for s in self.served:
                if key in (-1, s.dev.handle) and len(s.dev.errors) < 100:
                    s.dev.errors.append(text)
            if fatal:
                self._fatal(text)
        return out

    def _fatal(self, text: str) -> None:
        if self.fatal is None:
            self.fatal = text
            self.wake.set()

    def _zero_all(self) -> None:
        for s in self.served:
            try:
                s.dev.begin()
                s.dev.apply_torque(ZERO3)
                s.dev.end()
            except BaseException:
                pass

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Open every device, then the scheduler at the servo rate with one callback at the
        highest priority."""
        lib = self.lib
        for s in self.served:
            s.dev.open(self.force)
        lib.hdSetSchedulerRate(round(self.cfg.bridge.servo_rate_hz))
        lib.hdStartScheduler()
        errs = hd.drain_errors(lib)
        if errs:
            raise RuntimeError("starting the HD scheduler failed: " + "; ".join(hd.error_text(lib, e) for e in errs))
        self._handle = lib.hdScheduleAsynchronous(self._callback, None, hd.HD_MAX_SCHEDULER_PRIORITY)
        errs = hd.drain_errors(lib)
        if errs:
            raise RuntimeError("scheduling the servo callback failed: " + "; ".join(hd.error_text(lib, e) for e in errs))

    def stop(self) -> None:
        """Zero torque for stop_zero_ticks ticks, then scheduler stopped and unscheduled, devices disabled."""
        if self._handle and not self.stopped.is_set():
            self._zero_ticks_left = self.cfg.bridge.stop_zero_ticks
            self.stopped.wait(timeout=max(0.5, 10 * self.cfg.bridge.stop_zero_ticks * self.servo_period_ns * 1e-9))
        self.lib.hdStopScheduler()
        if self._handle:
            self.lib.hdUnschedule(self._handle)
            self._handle = 0
        for s in self.served:
            s.dev.close()

    def report(self) -> dict:
        return {
            "servo_rate_hz": self.cfg.bridge.servo_rate_hz, "callbacks": self.callbacks, "states": self.states,
            "callback_overruns": self.overruns, "callback_us": self.callback_ns.summary(),
            "fatal": self.fatal,
            "devices": {s.dev.device_id: {"model": s.dev.model, **s.side.report(), "faults": s.side.faults,
                                          "hd_errors": s.dev.errors[-10:]} for s in self.served},
        }


def run(cfg: OmniConfig, lib: ctypes.CDLL, duration_s: float | None = None) -> int:
    """omni-bridge: serve every configured device until SIGTERM/SIGINT (exit 0), a fatal
    HD error (exit 1), or ``duration_s``."""
    login = security.login(cfg, "device")   # a bad password or certificate fails here, nothing open
    bridge = Bridge(cfg, lib)
    with Process("omni-bridge") as proc:
        proc.catch_signals(on_stop=bridge.wake.set)
        proc.os_settings(cfg, cfg.realtime.emulator_cpus)
        link = proc.link(cfg.transport, "device", login)
        proc.report(bridge.report)
        for s in bridge.served:
            s.put = link.publisher(s.keys.state)
            link.subscribe(s.keys.command, lambda payload, side=s.side: side.on_command(payload, time.monotonic_ns()))
            link.token(s.keys.alive_device)
        code = 1
        try:
            code = _serve(bridge, proc, duration_s)
        finally:
            bridge.notify.stopping()
            bridge.stop()
        if code == 0:
            why = "on a signal" if proc.stop.is_set() else "at the end of --duration"
            proc.say(f"stopped {why}: zero torque, scheduler stopped, devices disabled")
    return code


def _serve(bridge: Bridge, proc: Process, duration_s: float | None) -> int:
    """Start the servo loop and watch it until a stop, the end, or a fatal error."""
    realtime.prepare_loop()
    try:
        bridge.start()
    except Exception as exc:
        proc.say(str(exc))
        return 1
    end = None if duration_s is None else time.monotonic() + duration_s
    last_callbacks = -1
    while not proc.stop.is_set() and not bridge.fatal_published and not bridge.stopped.is_set():
        timeout = 0.2 if end is None else max(0.0, min(0.2, end - time.monotonic()))
        bridge.wake.wait(timeout)
        bridge.wake.clear()
        if end is not None and time.monotonic() >= end:
            break
        if bridge.fatal is not None and bridge.callbacks_done:
            break                          # the callback ended (an exception): nothing will publish
        if bridge.callbacks != last_callbacks:   # the servo loop runs: tell systemd's watchdog
            last_callbacks = bridge.callbacks
            bridge.notify.watchdog()
    if bridge.fatal is not None:
        proc.say(f"{bridge.fatal}: zero torque, stopping")
        return 1
    return 0
