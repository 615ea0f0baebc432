"""omni-bridge: every configured Omni on one HD scheduler, each behind the shared device
side (omni_hil.protocol.device_side) and on its own keys over Zenoh.

Three kinds of thread, and only the first is real-time (realtime.sched_fifo_priority and
bridge.servo_cpus are set on it alone, from inside its first tick: the process keeps
normal scheduling, so nothing else inherits them; ``threads`` reports every thread):
- the HD scheduler's thread runs the servo tick, in C (servo.c, no Python, no GIL), once
  per tick (``bridge.servo_rate_hz``): for each device its frame, the joints, buttons,
  tip position and motor temperatures, the calibration check, force output checked on,
  the HD errors the library queued, and the torque (the newest fresh enabled command, or
  zero) clamped to the unit's continuous rating with a bounded peak (an i²t budget), set
  through HD_CURRENT_JOINT_TORQUE. Every ``servo_rate_hz / loop.rate_hz`` ticks it wakes
  the publisher through an eventfd.
- the publisher (``_publish_loop``) reads each device's last reading, checks the position
  interlock, and encodes and puts the state (seq +1 per state). It never holds up a tick:
  the tick only writes to an eventfd (a non-blocking pipe where there is none).
- Zenoh's threads run the intake (``on_command``: decode, order, counts, in the shared
  device side, one command at a time under the device's intake lock) and hand the newest
  command to the tick through a seqlock (its writers serialised by servo.c's writer lock).
- Zenoh's threads also bring the daemon's status (``on_status``): the daemon leaving FAULT
  (the operator's reset) is the one thing that turns force output on again.

Seq and device time come from the tick: tick = the servo periods elapsed on the monotonic
clock since the start; seq = tick // ticks_per_state; device time = seq × loop period. A
late callback skips ticks (and, past a state's boundary, seqs: the daemon sees a gap)
instead of stretching time.

A fatal HD error (the link lost, the scheduler's, a broken call: device.FATAL_ERRORS)
zeroes every device's torque from that tick on and latches FAULT_COMM; once a state has
carried it, the bridge stops and exits 1, and systemd restarts it (a re-plugged unit needs
a new hdInitDevice). The main thread pings systemd's watchdog only while ticks advance.

The way out: zero torque for ``bridge.stop_zero_ticks`` ticks (and on, until the scheduler
stops), the publisher stopped, the JSON report line, the Zenoh session closed, and only
then the HD teardown (hdStopScheduler, hdUnschedule, force off, hdDisableDevice unless
``bridge.disable_device_on_exit`` says not): a teardown that crashes, as hdDisableDevice
is reported to on FireWire models, has nothing left to lose.
"""

from __future__ import annotations

import ctypes
import json
import os
import threading
import time
from typing import Callable

from omni_hil.config import OmniConfig
from omni_hil.protocol import wire
from omni_hil.protocol.device_side import DeviceSide, Reading
from omni_hil.runtime import realtime, security
from omni_hil.runtime.lifecycle import Process
from omni_hil.runtime.sdnotify import SdNotify

from . import hd
from .device import FATAL_ERRORS, FAULT_OF_ERROR, LOOP_END_ERRORS, RESET_POSE, DeviceOpenError, OmniDevice
from .joint_fit import Geometry, pose_error_mm
from .joint_map import JointMap
from .servo import Servo

def joint_map(cfg_map) -> JointMap:
    return JointMap(tuple(cfg_map.sign), tuple(cfg_map.offset_rad), cfg_map.hd_elbow == "relative")


# The tick's fatal code when the bridge's own Python side fails (no HD error has this value).
BRIDGE_FAILED = 0x10000


class Served:
    """One device: its HD side, its protocol side, its keys and publisher, its slot in the tick."""

    def __init__(self, cfg: OmniConfig, index: int, dcfg, lib: ctypes.CDLL, calibrate_command: str):
        self.index = index
        self.device_id = dcfg.device_id or cfg.transport.device_id
        self.dev = OmniDevice(lib, self.device_id, dcfg.hd_device_name, joint_map(dcfg.joint_map),
                              cfg.device.counts_per_rev, list(cfg.bridge.calibration_styles), calibrate_command)
        self.reset_needed_said = False     # "needs an encoder reset: run ...", said once
        self.frame_offset_mm = tuple(dcfg.joint_map.frame_offset_mm)
        self.keys = wire.keys(cfg.transport.key_prefix, self.device_id)
        self.side = DeviceSide(wire.Codec.from_config(cfg, self.device_id), cfg.watchdog_ns)
        self.put: Callable[[bytes], None] = lambda data: None
        self.intake = threading.Lock()     # one command at a time: Zenoh may call on_command from several threads
        self.last_seq = -1
        # the daemon's mode from its status channel: leaving FAULT is the operator's reset
        self.status_lock = threading.Lock()
        self.daemon_mode: str | None = None
        self.daemon_uptime_s = -1.0
        self.resets_seen = 0
        self.reenables_said = 0
        self.readings_given_up = 0         # reads of the tick's reading that gave up (no state sent from them)
        self.flat_said = False             # "motor temperature never changed", said once
        self.interlock: PoseInterlock | None = None     # set by the bridge when force output is on


class PoseInterlock:
    """The position interlock of one device: at every state once calibrated, the device's
    own tip position against 1000 f(θ) + frame_offset_mm of the joint map. The tick applies
    no torque until a check has passed (it runs before the first state goes out, so before
    any command can answer one); a mismatch refuses torque for the rest of the run."""

    def __init__(self, s: Served, geometry: Geometry, tolerance_mm: float, allow: Callable[[bool], None]):
        self.s, self.geometry, self.tolerance_mm, self.allow = s, geometry, tolerance_mm, allow
        self.refused: str | None = None          # why it refused torque, once it did
        self.error_max_mm = 0.0

    def check(self, q_hd, position_mm, calibration: int) -> int:
        """The fault bits this reading adds (wire.FAULT_POSE once refused)."""
        if self.refused is None and calibration == hd.HD_CALIBRATION_OK:
            s = self.s
            err = pose_error_mm(s.dev.jmap, self.geometry, s.frame_offset_mm, q_hd, position_mm)
            self.error_max_mm = max(self.error_max_mm, err)
            if err <= self.tolerance_mm:
                self.allow(True)
            else:
                self.allow(False)
                self.refused = (
                    f"{s.device_id}: torque refused: the device's position {_mm(position_mm)} mm and f(θ) of the "
                    f"joint map differ by {err:.1f} mm (tolerance {self.tolerance_mm:g} mm): "
                    "check bridge.devices[].joint_map (omni-bridge --check-pose, --fit-joint-map)")
                print(f"omni-bridge: {self.refused}", flush=True)
        return wire.FAULT_POSE if self.refused is not None else 0


def clamp_limits(cfg: OmniConfig, s: Served) -> tuple[tuple, tuple, tuple]:
    """(continuous, peak, i²t budget) per joint in the device's frame [mN·m, mN·m, (mN·m)²·s],
    from the config and the unit's rating; a config above the rating is refused, naming both."""
    b, r = cfg.bridge, s.dev.rating
    lever = b.rated_force_lever_m
    peak = tuple(cfg.device.torque_limit_nm)
    cont = tuple(b.continuous_torque_nm) if b.continuous_torque_nm is not None else None
    for j in range(3):
        rated_peak, rated_cont = r.peak_n * lever[j], r.continuous_n * lever[j]
        if r.peak_n > 0 and peak[j] > rated_peak * (1 + 1e-9):
            raise DeviceOpenError(
                f"{s.device_id}: device.torque_limit_nm[{j}] = {peak[j]:.3f} N·m is above what the unit "
                f"({s.dev.model or 'unknown model'}) allows at joint {j + 1}: its nominal peak force "
                f"{r.peak_n:g} N (HD_NOMINAL_MAX_FORCE) at bridge.rated_force_lever_m[{j}] = {lever[j]:g} m "
                f"is {rated_peak:.3f} N·m")
        if cont is not None and r.continuous_n > 0 and cont[j] > rated_cont * (1 + 1e-9):
            raise DeviceOpenError(
                f"{s.device_id}: bridge.continuous_torque_nm[{j}] = {cont[j]:.3f} N·m is above the unit's "
                f"continuous rating at joint {j + 1}: {r.continuous_n:g} N (HD_NOMINAL_MAX_CONTINUOUS_FORCE) "
                f"at {lever[j]:g} m is {rated_cont:.3f} N·m")
    if cont is None:
        if r.continuous_n <= 0:
            raise DeviceOpenError(f"{s.device_id}: the library reports no continuous force rating "
                                  "(HD_NOMINAL_MAX_CONTINUOUS_FORCE): set bridge.continuous_torque_nm")
        cont = tuple(r.continuous_n * lever[j] for j in range(3))
    cont = tuple(min(c, p) for c, p in zip(cont, peak))
    budget = tuple((1e6 * (p * p - c * c)) * b.peak_time_s for c, p in zip(cont, peak))
    return tuple(1e3 * c for c in cont), tuple(1e3 * p for p in peak), budget


class Bridge:
    def __init__(self, cfg: OmniConfig, lib: ctypes.CDLL, notify: SdNotify | None = None, force: bool = True,
                 confirm_reset: Callable[[OmniDevice], bool] | None = None,
                 calibrate_command: str = "omni-bridge --calibrate"):
        """``confirm_reset``: omni-bridge --calibrate's question to the operator before each
        device's encoder reset (at open, before the servo loop); None: no encoder reset."""
        self.cfg = cfg
        self.lib = lib
        self.force = force
        self.confirm_reset = confirm_reset
        self.notify = notify or SdNotify()
        self.served = [Served(cfg, i, d, lib, calibrate_command) for i, d in enumerate(cfg.bridge.devices)]
        self.geometry = Geometry.from_kinematics(cfg.kinematics)
        self.servo_period_ns = round(1e9 / cfg.bridge.servo_rate_hz)
        self.ticks_per_state = cfg.servo_ticks_per_state
        self.period_ns = cfg.loop.period_ns
        self._eventfd = hasattr(os, "eventfd")     # Linux: the tick's write takes only a spinlock
        if self._eventfd:
            self._wake_r = self._wake_w = os.eventfd(0)
        else:
            self._wake_r, self._wake_w = os.pipe()
            os.set_blocking(self._wake_w, False)
        self.servo = Servo(lib, self.servo_period_ns, self.ticks_per_state, force, sorted(FATAL_ERRORS),
                           FAULT_OF_ERROR, self._wake_w, sorted(LOOP_END_ERRORS),
                           cfg.realtime.sched_fifo_priority, list(cfg.bridge.servo_cpus))
        self.threads: dict | None = None        # the threads and their priorities, taken before the way out
        self.states = 0
        self.fatal: str | None = None
        self.fatal_published = False
        self.scheduled = False                 # the tick is scheduled (hdScheduleAsynchronous succeeded)
        self._handle = 0
        self._errors_seen = 0
        self._publishing = False
        self.publisher_failed = False
        self._publisher: threading.Thread | None = None
        self.wake = threading.Event()           # the main thread: a stop, a fatal error out
        if force:
            for s in self.served:
                s.interlock = PoseInterlock(s, self.geometry, cfg.bridge.pose_tolerance_mm,
                                            lambda ok, i=s.index: setattr(self.servo.dev(i), "torque_allowed", int(ok)))

    # ------------------------------------------------------------ the intake (Zenoh's threads)
    def on_command(self, s: Served, payload: bytes) -> None:
        # Zenoh may run this on several threads at once: the ordering of the device side and
        # the hand-over to the tick under one lock, so that an older command cannot overtake
        # a newer one on its way to the tick (servo.c's writer lock keeps the seqlock whole)
        with s.intake:
            msg = s.side.on_command(payload, time.monotonic_ns())
            if msg is None:
                return
            newest = s.side.newest
            self.servo.set_command(s.index, msg.answers_seq, newest.tx_ns if newest else 0, msg.enable, msg.torque_nm)
            if not msg.enable:
                self.servo.clear_faults(s.index)    # the controller has seen the faults and stopped: the latch clears

    def on_status(self, s: Served, payload: bytes) -> None:
        """The daemon's status (Zenoh's threads). The daemon leaves FAULT only through a
        reset (the operator's ``omni-hil ctl reset``): then, and only then, the tick turns
        force output on again if the library had turned it off. A status whose uptime went
        back is a new daemon: no reset is inferred from it."""
        try:
            st = json.loads(payload)
            mode, uptime_s = str(st["mode"]), float(st["uptime_s"])
        except (ValueError, KeyError, TypeError):
            return
        with s.status_lock:
            prev = s.daemon_mode if uptime_s >= s.daemon_uptime_s else None
            s.daemon_mode, s.daemon_uptime_s = mode, uptime_s
            reset = prev == "FAULT" and mode != "FAULT"
            if reset:
                s.resets_seen += 1
        if reset and self.force:
            self.servo.reenable_force(s.index)

    # ------------------------------------------------------------ the publisher's thread
    def _publish_loop(self) -> None:
        try:
            while self._publishing:
                try:                            # blocks until the tick says a state is due
                    os.eventfd_read(self._wake_r) if self._eventfd else os.read(self._wake_r, 256)
                except OSError:
                    return
                self._note_errors()
                for s in self.served:
                    self._publish(s)
        except BaseException as exc:            # the bridge itself is broken: never leave a torque on
            self._fail(f"publisher: {exc.__class__.__name__}: {exc}")

    def _fail(self, text: str) -> None:
        """Zero torque from the next tick on, as after a fatal HD error, and stop (exit 1)."""
        if self.fatal is None:
            self.fatal = text
        self.servo.shared.fatal = BRIDGE_FAILED
        self.publisher_failed = True
        self.wake.set()

    def _publish(self, s: Served) -> None:
        d = self.servo.dev(s.index)
        if d.force_reenables > s.reenables_said:
            s.reenables_said = d.force_reenables
            print(f"omni-bridge: {s.device_id}: force output was off; on again after the daemon's reset (hdEnable)",
                  flush=True)
        r = self.servo.reading(s.index)
        if r is None:                           # the tick stopped mid-write: no state from half of it
            s.readings_given_up += 1
            return
        seq = r.tick // self.ticks_per_state
        if seq <= s.last_seq:
            return
        if r.calibration != hd.HD_CALIBRATION_OK and s.dev.style == 0 and s.dev.offers_encoder_reset \
                and not s.reset_needed_said:
            s.reset_needed_said = True          # the tick never resets the encoders: say what to do, once
            print(f"omni-bridge: {s.device_id}: the unit needs calibrating and offers only an encoder reset, which "
                  f"the bridge never does while it serves: no torque. Stop the bridge and, with the arm at "
                  f"{RESET_POSE}, run `{s.dev.calibrate_command}`", flush=True)
        theta = s.dev.jmap.to_paper(r.q_hd)
        faults = r.faults | (s.interlock.check(r.q_hd, r.position_mm, r.calibration) if s.interlock else 0)
        side = s.side
        side.flags = r.flags
        s.put(side.state(seq, Reading(seq * self.period_ns, s.dev.counts(theta), r.buttons, faults), time.monotonic_ns()))
        s.last_seq = seq
        self.states += 1
        if self.fatal is not None:
            self.fatal_published = True        # the fault is out: the main thread stops
            self.wake.set()

    def _note_errors(self) -> None:
        """The HD errors the tick recorded, as text per device; the first fatal one, once."""
        errs, self._errors_seen = self.servo.errors_since(self._errors_seen)
        handles = {s.dev.handle for s in self.served}
        for e in errs:
            text = hd.error_text(self.lib, hd.HDErrorInfo(e.code, e.internal, e.handle))
            for s in self.served:
                if (e.handle == s.dev.handle or e.handle not in handles) and len(s.dev.errors) < 100:
                    s.dev.errors.append(text)
            if self.fatal is None and e.code == self.servo.shared.fatal:
                self.fatal = text
                self.wake.set()

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Open every device, check its limits, then the scheduler at the servo rate with the
        C tick at the highest priority, and the publisher."""
        lib = self.lib
        for s in self.served:
            s.dev.open(self.force, self.confirm_reset)
            cont, peak, budget = clamp_limits(self.cfg, s) if self.force else ((0.0,) * 3,) * 3
            to_hd, to_paper = s.dev.torque_matrices()
            self.servo.add_device(s.dev.handle, self.cfg.watchdog_ns, to_hd, to_paper, cont, peak, budget,
                                  self.cfg.bridge.motor_warm_fraction, s.dev.style, s.dev.reports_temperature)
        lib.hdSetSchedulerRate(round(self.cfg.bridge.servo_rate_hz))
        lib.hdStartScheduler()
        errs = hd.drain_errors(lib)
        if errs:
            raise RuntimeError("starting the HD scheduler failed: " + "; ".join(hd.error_text(lib, e) for e in errs))
        self._publishing = True
        self._publisher = threading.Thread(target=self._publish_loop, name="omni-bridge publisher", daemon=True)
        self._publisher.start()
        self._handle = lib.hdScheduleAsynchronous(self.servo.callback, self.servo.user_data, hd.HD_MAX_SCHEDULER_PRIORITY)
        errs = hd.drain_errors(lib)
        if errs:
            raise RuntimeError("scheduling the servo callback failed: " + "; ".join(hd.error_text(lib, e) for e in errs))
        self.scheduled = True
        self.notify.ready(status="servo loop running")

    def pose(self, s: Served) -> tuple[tuple, tuple, tuple, int] | None:
        """(HD angles, θ, the device's tip position [mm], calibration) of the last tick, all
        of one tick; None if the read gave up."""
        r = self.servo.reading(s.index)
        if r is None:
            return None
        return r.q_hd, s.dev.jmap.to_paper(r.q_hd), r.position_mm, r.calibration

    @property
    def callbacks(self) -> int:
        return self.servo.shared.callbacks

    def zero(self) -> None:
        """Zero torque for stop_zero_ticks ticks (and on, until the scheduler stops)."""
        sh = self.servo.shared
        if not self.scheduled or sh.zero_ticks_left >= 0:
            return
        sh.zero_ticks_left = self.cfg.bridge.stop_zero_ticks
        deadline = time.monotonic() + max(0.5, 10 * self.cfg.bridge.stop_zero_ticks * self.servo_period_ns * 1e-9)
        while sh.zero_ticks_left > 0 and time.monotonic() < deadline:
            time.sleep(self.servo_period_ns * 1e-9)

    def stop_publisher(self) -> None:
        self._publishing = False
        if self._publisher is not None:
            os.write(self._wake_w, (1).to_bytes(8, "little"))   # wake it if no tick does
            self._publisher.join(timeout=1.0)
            self._publisher = None
        self._note_errors()

    def teardown(self) -> None:
        """The HD side, last: scheduler stopped, the tick unscheduled, force off, devices closed."""
        self.stop_publisher()
        self.lib.hdStopScheduler()
        if self.scheduled:
            self.lib.hdUnschedule(self._handle)
            self.scheduled = False
        for s in self.served:
            s.dev.close(self.cfg.bridge.disable_device_on_exit)
        os.close(self._wake_r)
        if self._wake_w != self._wake_r:
            os.close(self._wake_w)

    def report(self) -> dict:
        return report(self)


def thermal(bridge: Bridge, s: Served) -> dict:
    """What guards the motors of one device: its temperature (HD_MOTOR_TEMPERATURE, if the
    library has it and it changes) and the i²t budget. A temperature whose spread over the
    run stays under bridge.motor_temperature_change_min on every motor, with torque on for
    bridge.motor_temperature_flat_after_s, is not modelled by the unit (a USB Touch has been
    reported flat at about 1e-10 under load): the budget is then the only guard."""
    b, d = bridge.cfg.bridge, bridge.servo.dev(s.index)
    on_s = round(d.torque_on_s, 3)
    if not s.dev.reports_temperature:
        return {"motor_temperature": None, "torque_on_s": on_s,
                "thermal_guard": "the i²t budget only: the library has no motor temperature (HD_MOTOR_TEMPERATURE)"}
    seen = [k for k in range(6) if d.temperature_max[k] >= d.temperature_min[k]]
    spread = max((d.temperature_max[k] - d.temperature_min[k] for k in seen), default=0.0)
    changed = bool(seen) and spread >= b.motor_temperature_change_min
    if changed:
        guard = "the motor temperature (motor_warm_fraction) and the i²t budget"
    elif d.torque_on_s >= b.motor_temperature_flat_after_s:
        guard = (f"the i²t budget only: the motor temperature never changed (spread {spread:.3g} with torque on for "
                 f"{on_s:g} s): the unit does not model it")
    else:
        guard = (f"not known yet: the motor temperature has not changed, but torque was on for only {on_s:g} s "
                 f"(bridge.motor_temperature_flat_after_s: {b.motor_temperature_flat_after_s:g} s)")
    return {"motor_temperature": {"peak": round(d.temperature_peak, 6), "spread": spread, "changed": changed},
            "torque_on_s": on_s, "thermal_guard": guard}


def flat_temperature_note(bridge: Bridge, s: Served) -> str | None:
    """The line (and systemd status) once a device's motor temperature is known not to
    change, or it has none; None until then."""
    t = thermal(bridge, s)
    if t["thermal_guard"].startswith("the i²t budget only"):
        return f"{s.device_id}: {t['thermal_guard'].replace('the i²t budget only: ', '')}: the i²t budget is the only thermal guard"
    return None


_POLICIES = {getattr(os, n): n for n in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE")
             if hasattr(os, n)}


def servo_thread_note(bridge: Bridge) -> str | None:
    """What the servo thread got of realtime.sched_fifo_priority and bridge.servo_cpus, once
    its first tick ran (None before)."""
    sh = bridge.servo.shared
    if sh.servo_tid == 0:
        return None
    rt, cpus = bridge.cfg.realtime.sched_fifo_priority, list(bridge.cfg.bridge.servo_cpus)
    notes = []
    if rt > 0:
        notes.append(f"SCHED_FIFO {rt}" if sh.rt_priority_errno == 0 else
                     f"SCHED_FIFO {rt} refused ({os.strerror(sh.rt_priority_errno)}: needs CAP_SYS_NICE or "
                     "LimitRTPRIO in the unit)")
    if cpus:
        notes.append(f"CPUs {cpus}" if sh.rt_cpus_errno == 0 else
                     f"CPUs {cpus} refused ({os.strerror(sh.rt_cpus_errno)}: check them against nproc)")
    return "servo thread: " + ("; ".join(notes) if notes else "as the HD library set it (realtime.sched_fifo_priority: 0)")


def threads(bridge: Bridge) -> dict | None:
    """Every thread of the bridge with its scheduling policy, priority and CPUs, the servo
    thread, the main thread and the publisher named (the rest: Zenoh's and the library's),
    and whether the servo thread is above every other. None where the OS has no
    /proc/self/task."""
    task = "/proc/self/task"
    if not os.path.isdir(task):
        return None
    pub = bridge._publisher
    roles = {bridge.servo.shared.servo_tid: "servo", threading.main_thread().native_id: "main"}
    if pub is not None and pub.native_id is not None:
        roles[pub.native_id] = "publisher"
    rows = []
    for tid in sorted(int(t) for t in os.listdir(task)):
        try:
            policy, prio = os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
            cpus = sorted(os.sched_getaffinity(tid))
            with open(f"{task}/{tid}/comm", encoding="utf-8", errors="replace") as f:
                name = f.read().strip()
        except OSError:                          # it ended meanwhile
            continue
        rows.append({"tid": tid, "role": roles.get(tid, "other"), "name": name,
                     "policy": _POLICIES.get(policy, str(policy)), "priority": prio, "cpus": cpus})

    def rank(r: dict) -> int:                    # a real-time priority is above any normal one
        return r["priority"] if r["policy"] in ("SCHED_FIFO", "SCHED_RR") else 0

    servo = [r for r in rows if r["role"] == "servo"]
    others = [rank(r) for r in rows if r["role"] != "servo"]
    above = bool(servo) and rank(servo[0]) > max(others, default=-1)
    return {"servo_above_others": above, "servo": servo_thread_note(bridge), "threads": rows}


def report(bridge: Bridge) -> dict:
    """The JSON line printed at exit: the tick's timing, and per device its model, ratings,
    the protocol counters and what the tick and the interlock saw."""
    sh = bridge.servo.shared
    timing = bridge.servo.callback_us()      # one snapshot: the tick still runs (the HD teardown comes after)
    out = {
        "servo_rate_hz": bridge.cfg.bridge.servo_rate_hz, "callbacks": timing["count"], "states": bridge.states,
        "callback_overruns": sh.overruns, "callback_us": timing, "servo_measured": bridge.servo.measured_rate(),
        "tick": "C (servo.c)",
        "fatal": bridge.fatal, "threads": bridge.threads if bridge.threads is not None else threads(bridge),
        "devices": {},
    }
    for s in bridge.served:
        d, lock = bridge.servo.dev(s.index), s.interlock
        out["devices"][s.device_id] = {
            "model": s.dev.model, "rated_force_n": {"peak": s.dev.rating.peak_n, "continuous": s.dev.rating.continuous_n},
            **s.side.report(), "watchdog_ticks": d.watchdog_ticks, "clamped_ticks": d.clamped_ticks,
            "peak_budget_spent_ticks": d.budget_limited_ticks, "force_off_ticks": d.force_off_ticks,
            "daemon_resets_seen": s.resets_seen, "force_reenables": d.force_reenables,
            "readings_given_up": s.readings_given_up, "encoder_reset_at_start": s.dev.encoder_reset_done,
            "motor_temperature_peak": round(d.temperature_peak, 4) if s.dev.reports_temperature else None,
            **thermal(bridge, s),
            "pose_error_max_mm": round(lock.error_max_mm, 2) if lock else None, "pose_refused": lock.refused if lock else None,
            "faults": s.side.faults, "hd_errors": s.dev.errors[-10:]}
    return out


def _mm(v) -> str:
    return "[" + ", ".join(f"{x:+.1f}" for x in v) + "]"


def run(cfg: OmniConfig, lib: ctypes.CDLL, duration_s: float | None = None,
        confirm_reset: Callable[[OmniDevice], bool] | None = None, calibrate_command: str = "omni-bridge --calibrate") -> int:
    """omni-bridge: serve every configured device until SIGTERM/SIGINT (exit 0), a fatal
    HD error (exit 1), or ``duration_s``; with ``confirm_reset`` (--calibrate) an encoder
    reset at open of each device that offers one, once the operator confirmed."""
    login = security.login(cfg, "device")   # a bad password or certificate fails here, nothing open
    bridge = Bridge(cfg, lib, confirm_reset=confirm_reset, calibrate_command=calibrate_command)
    with Process("omni-bridge") as proc:
        proc.catch_signals(on_stop=bridge.wake.set)
        # CPUs and locked memory for the process, but not SCHED_FIFO: what is set here every
        # thread inherits (the HD library's, the publisher, Zenoh's). Only the servo thread
        # gets the real-time priority, from inside its first tick (servo.c).
        rt = cfg.realtime
        realtime.apply_os_settings(rt.model_copy(update={"sched_fifo_priority": 0}), rt.emulator_cpus, proc.prog)
        proc.on_exit(bridge.teardown)       # undone last: the HD side after the report and Zenoh
        link = proc.link(cfg.transport, "device", login)
        proc.on_exit(lambda: print(json.dumps(bridge.report()), flush=True))
        proc.on_exit(bridge.stop_publisher)
        for s in bridge.served:
            s.put = link.publisher(s.keys.state)
            link.subscribe(s.keys.command, lambda payload, s=s: bridge.on_command(s, payload))
            link.subscribe(s.keys.status, lambda payload, s=s: bridge.on_status(s, payload))
            link.token(s.keys.alive_device)
        code = 1
        try:
            code = _serve(bridge, proc, duration_s)
        finally:
            bridge.notify.stopping()
            bridge.zero()
        if code == 0:
            why = "on a signal" if proc.stop.is_set() else "at the end of --duration"
            proc.say(f"stopped {why}: zero torque; report, session closed, then the scheduler stopped and the devices closed")
    return code


def _serve(bridge: Bridge, proc: Process, duration_s: float | None) -> int:
    """Start the servo loop and watch it until a stop, the end, or a fatal error."""
    realtime.prepare_loop(bridge.cfg.realtime)
    try:
        bridge.start()
    except Exception as exc:
        proc.say(str(exc))
        return 1
    end = None if duration_s is None else time.monotonic() + duration_s
    last_callbacks = -1
    said_servo, said_flat = False, []
    while not proc.stop.is_set() and not bridge.fatal_published and not bridge.publisher_failed:
        timeout = 0.2 if end is None else max(0.0, min(0.2, end - time.monotonic()))
        bridge.wake.wait(timeout)
        bridge.wake.clear()
        if end is not None and time.monotonic() >= end:
            break
        if bridge.callbacks != last_callbacks:   # the servo loop runs: tell systemd's watchdog
            last_callbacks = bridge.callbacks
            bridge.notify.watchdog()
        if not said_servo and (note := servo_thread_note(bridge)) is not None:
            said_servo = True
            proc.say(note)
        for s in bridge.served:                  # said once per device, and kept in systemd's status line
            if not s.flat_said and (note := flat_temperature_note(bridge, s)) is not None:
                s.flat_said = True
                proc.say(note)
                said_flat.append(note)
                bridge.notify.status("servo loop running; " + "; ".join(said_flat))
    bridge.threads = threads(bridge)            # every thread still there: for the exit report
    if bridge.fatal is not None:
        proc.say(f"{bridge.fatal}: zero torque, stopping")
        return 1
    return 0
