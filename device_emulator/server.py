"""The emulator process: the plant behind the same Zenoh protocol as a real bridge.

- realtime: publishes the state at the device rate on a monotonic clock (absolute
  deadlines, sleep then spin). Each tick integrates the period just ended with the latest
  command, as a device applies its newest torque, then publishes the new state.
- lockstep: advances one period only once the command answering the last state has
  arrived, so a run over Zenoh is deterministic. While the commands say "disabled" the
  plant is paused and the state is resent every ``lockstep_resend_s``.

Either way: the command is clamped to the device limits; a command older than the last
state counts as late; with no fresh command (one answering a state sent within
``watchdog_periods``) the torque is zero and the state says so (FLAG_WATCHDOG). With ``docked_until_enabled`` the realtime arm
rests at its initial pose, as a real Omni rests in its inkwell, until the first enabled
command; from then on it is free (and falls if the torque stops).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path
from typing import NamedTuple, TextIO

from omni_hil import realtime, security, wire
from omni_hil.config import OmniConfig
from omni_hil.transport import Link

from .pacing import Pacer
from .plant import Plant

ZERO = (0.0, 0.0, 0.0)


class Received(NamedTuple):
    msg: wire.CommandMsg
    rx_ns: int
    latency_ns: int   # state sent → this command received; -1 if its state is unknown


class Emulator:
    def __init__(self, cfg: OmniConfig, mode: str | None = None, trace: TextIO | None = None):
        self.cfg = cfg
        self.mode = mode or cfg.emulator.mode
        self.plant = Plant(cfg)
        self.codec = wire.Codec(cfg.transport.device_id, cfg.device.counts_per_rev)
        self.keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
        self.period_ns = cfg.loop.period_ns
        self.substeps = cfg.physics_substeps
        self.watchdog_ns = round(cfg.emulator.watchdog_periods * self.period_ns)
        self.trace = trace
        self._latest: Received | None = None
        self._arrived = threading.Condition()
        self._tx_ns: dict[int, int] = {}
        self._controller_alive = False
        self._stop = threading.Event()
        self.seq = 0
        self.late_commands = 0
        self.rejected_commands = 0
        self.watchdog_ticks = 0
        self.flags = 0
        self.pacer: Pacer | None = None
        self.docked = cfg.emulator.docked_until_enabled and self.mode == "realtime"
        self._lockstep_put = None            # set while lock-step runs: commands advance the plant
        self._lockstep_end: int | None = None
        self._lockstep_data = b""
        self._lockstep_first_ns: int | None = None   # wall time of the first and last lock-step advance
        self._lockstep_last_ns = 0

    # ---------------------------------------------------------------- callbacks
    def _on_command(self, payload: bytes) -> None:  # Zenoh thread
        now = time.monotonic_ns()
        try:
            msg = self.codec.decode_command(payload)
        except wire.WireError:
            self.rejected_commands += 1
            return
        tx = self._tx_ns.get(msg.answers_seq)
        if tx is None:          # answers no state of ours (an old run, a forgery): not applied
            self.rejected_commands += 1
            return
        with self._arrived:
            self._latest = Received(msg, now, now - tx)
            if self._lockstep_put is not None and msg.answers_seq == self.seq and msg.enable:
                self._lockstep_advance(msg)   # right here: no hand-off to the main thread
            self._arrived.notify()

    def _on_controller(self, alive: bool) -> None:
        self._controller_alive = alive

    def request_stop(self, *_: object) -> None:
        self._stop.set()
        with self._arrived:
            self._arrived.notify()

    # ---------------------------------------------------------------- state out
    def _state_bytes(self, counts: tuple[int, int, int]) -> bytes:
        last = self._latest
        return self.codec.encode_state(wire.StateMsg(
            self.seq, self.plant.t_ns, counts, 0, self.flags, 0,
            last.msg.answers_seq if last else wire.NO_SEQ, last.latency_ns if last else -1,
            self.late_commands, self.rejected_commands))

    def _publish(self, put, data: bytes) -> None:
        self._tx_ns[self.seq] = time.monotonic_ns()
        if len(self._tx_ns) > 64:
            for k in sorted(self._tx_ns)[:-32]:
                del self._tx_ns[k]
        put(data)

    def _choose_torque(self, now_ns: int) -> tuple[float, float, float]:
        """The torque for the period that just ended: the latest fresh, enabled command."""
        last = self._latest
        flags = self.flags & wire.FLAG_LOCKSTEP
        # fresh = answering a state sent within the watchdog time: a command that arrives
        # late (queued while this process or the link stalled) answers an old state, and
        # its arrival being recent does not make it a fresh one
        if last is None or now_ns - (last.rx_ns - last.latency_ns) > self.watchdog_ns:
            self.flags = flags | wire.FLAG_WATCHDOG
            self.watchdog_ticks += 1
            return ZERO
        if last.msg.answers_seq < self.seq:
            self.late_commands += 1
        if not last.msg.enable:
            self.flags = flags
            return ZERO
        self.flags = flags | wire.FLAG_TORQUE_ON
        return last.msg.torque_nm

    def _apply_and_advance(self, torque: tuple[float, float, float], periods: int) -> None:
        applied = self.plant.apply_torque(torque)
        if applied != tuple(torque):
            self.flags |= wire.FLAG_CLAMPED
        if self.trace is not None:
            self.trace.write(f"{self.seq} {' '.join(float(t).hex() for t in torque)}\n")
        if self.docked and self.flags & wire.FLAG_TORQUE_ON:
            self.docked = False     # a controller has taken the arm out of its inkwell
        if self.docked:
            self.plant.hold(self.substeps * periods)
        else:
            self.plant.advance(self.substeps * periods)
        self.seq += periods

    # ---------------------------------------------------------------- loops
    def run(self, duration_s: float | None = None) -> int:
        login = security.login(self.cfg, "bridge")   # a bad password or certificate fails here, nothing open
        old = {s: signal.signal(s, self.request_stop) for s in (signal.SIGTERM, signal.SIGINT)}
        realtime.apply_os_settings(self.cfg.realtime, self.cfg.realtime.emulator_cpus, "omni-emulator")
        link = Link(self.cfg.transport, "emulator", login=login).open()
        try:
            put = link.publisher(self.keys.state)
            link.subscribe(self.keys.command, self._on_command)
            link.watch_liveliness(self.keys.alive_controller, self._on_controller)
            link.token(self.keys.alive_bridge)
            realtime.prepare_loop()
            if self.mode == "lockstep":
                self._run_lockstep(put, duration_s)
            else:
                self._run_realtime(put, duration_s)
        finally:
            link.close()
            for s, h in old.items():
                signal.signal(s, h)
            if self.trace is not None:
                self.trace.flush()
            print(json.dumps(self.report()), flush=True)
        return 0

    def report(self) -> dict:
        """What the device side saw, printed as one JSON line at exit."""
        r = {
            "mode": self.mode, "ticks": self.seq, "late_commands": self.late_commands,
            "rejected_commands": self.rejected_commands, "watchdog_ticks": self.watchdog_ticks,
            "skipped_ticks": self.pacer.skipped if self.pacer else 0,
            "max_tick_lateness_us": round(self.pacer.late_max_ns / 1000) if self.pacer else 0,
        }
        if self._lockstep_first_ns is not None:   # the loop's own pace, without start-up and shutdown
            r["lockstep_wall_s"] = (self._lockstep_last_ns - self._lockstep_first_ns) * 1e-9
        return r

    def _run_realtime(self, put, duration_s: float | None) -> None:
        end_seq = None if duration_s is None else round(duration_s * self.cfg.loop.rate_hz)
        pacer = self.pacer = Pacer(self.period_ns, round(self.cfg.emulator.spin_s * 1e9))
        self._publish(put, self._state_bytes(self.plant.read_counts()))
        while not self._stop.is_set() and (end_seq is None or self.seq < end_seq):
            periods = pacer.wait_next()
            self._apply_and_advance(self._choose_torque(time.monotonic_ns()), periods)
            self._publish(put, self._state_bytes(self.plant.read_counts()))

    def _run_lockstep(self, put, duration_s: float | None) -> None:
        """The command callback advances the plant (``_lockstep_advance``); this thread
        only waits, resending the current state when no answer comes (a daemon started
        later, a lost message) or while the commands say "disabled" (the plant holds)."""
        self.flags = wire.FLAG_LOCKSTEP
        self._lockstep_end = None if duration_s is None else round(duration_s * self.cfg.loop.rate_hz)
        resend_s = self.cfg.emulator.lockstep_resend_s
        while not self._controller_alive and not self._stop.is_set():
            self._stop.wait(0.01)       # a state sent before anyone listens is lost
        with self._arrived:
            self._lockstep_data = self._state_bytes(self.plant.read_counts())
            self._lockstep_put = put
            self._publish(put, self._lockstep_data)
        while not self._stop.is_set() and not self._lockstep_done():
            with self._arrived:
                seq = self.seq
                self._arrived.wait(timeout=resend_s)
                if self.seq != seq or self._stop.is_set() or self._lockstep_done():
                    continue
                # No progress: no answer within resend_s, or an answer that says "disabled".
                # The plant holds; say the state again, but no faster than once a period, as
                # a device would (answering each "disabled" at once made the pair spin).
                wait_ns = self._tx_ns.get(seq, 0) + self.period_ns - time.monotonic_ns()
                if wait_ns > 0:
                    self._arrived.wait(timeout=wait_ns * 1e-9)
                    if self.seq != seq or self._stop.is_set():
                        continue
                self._publish(put, self._lockstep_data)
        with self._arrived:
            self._lockstep_put = None

    def _lockstep_done(self) -> bool:
        return self._lockstep_end is not None and self.seq >= self._lockstep_end

    def _lockstep_advance(self, msg: wire.CommandMsg) -> None:
        """One period with the torque that answers the current state. Holds the lock."""
        if self._lockstep_done():
            return
        now = time.monotonic_ns()
        if self._lockstep_first_ns is None:
            self._lockstep_first_ns = now
        self._lockstep_last_ns = now
        self._apply_and_advance(msg.torque_nm, 1)
        self._lockstep_data = self._state_bytes(self.plant.read_counts())
        if not self._lockstep_done():
            self._publish(self._lockstep_put, self._lockstep_data)


def run(cfg: OmniConfig, mode: str | None, duration_s: float | None, trace_path: Path | None) -> int:
    trace = open(trace_path, "w", encoding="ascii") if trace_path else None
    try:
        return Emulator(cfg, mode, trace).run(duration_s)
    finally:
        if trace is not None:
            trace.close()
