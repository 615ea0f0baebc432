"""The emulator process: the plant behind the same Zenoh protocol as a real bridge.

Three parts:
- ``EmulatedDevice``: the plant behind the shared device side (omni_hil.protocol.device_side),
  which decides which command is applied, the watchdog, the flags and the state's bytes,
  as in the OpenHaptics bridge. It applies a torque over the period(s) just ended and
  publishes the state. The plant clamps to the device limits. With
  ``docked_until_enabled`` the realtime arm rests at its initial pose, as a real Omni
  rests in its inkwell, until the first enabled command; from then on it is free (and
  falls if the torque stops).
- ``RealtimeLoop``: publishes the state at the device rate on a monotonic clock (absolute
  deadlines, sleep then spin). Each tick integrates the period just ended: the previous
  torque until the newest command arrived (to the physics step), then that command, as a
  device applies a command when it comes; then it publishes the new state. Ticks this
  process missed (its own stall) are integrated with the torque it was applying.
- ``LockstepLoop``: advances one period only once the command answering the last state has
  arrived, so a run over Zenoh is deterministic. While the commands say "disabled" the
  plant is paused and the state is resent every ``lockstep_resend_s``.
``Emulator`` runs one of the two loops in the project's process lifecycle.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Callable, TextIO

from omni_hil.config import OmniConfig
from omni_hil.protocol import wire
from omni_hil.protocol.device_side import DeviceSide
from omni_hil.runtime import realtime, security
from omni_hil.runtime.lifecycle import Process
from omni_hil.runtime.pacing import Pacer
from omni_hil.types import Vec3

from .plant import Plant

Put = Callable[[bytes], None]


class EmulatedDevice:
    """The plant and its state counter behind the shared device side."""

    def __init__(self, cfg: OmniConfig, lockstep: bool, trace: TextIO | None = None):
        self.plant = Plant(cfg)
        self.codec = wire.Codec.from_config(cfg)
        self.side = DeviceSide(self.codec, cfg.watchdog_ns, lockstep=lockstep)
        self.substeps = cfg.physics_substeps
        self.trace = trace
        self.docked = cfg.emulator.docked_until_enabled and not lockstep
        self.seq = 0
        self.last_tx_ns = 0

    def on_command(self, payload: bytes) -> wire.CommandMsg | None:
        """A command from Zenoh: to the device side's intake (None: rejected)."""
        return self.side.on_command(payload, time.monotonic_ns())

    def publish(self, put: Put) -> None:
        self.last_tx_ns = now = time.monotonic_ns()
        put(self.side.state(self.seq, self.plant.read(), now))

    def apply_and_advance(self, wanted: Vec3, periods: int, held_ns: int = 0) -> None:
        """Integrate the period(s) just ended: the torque the plant held until `held_ns` into
        them (when the newest command arrived, as a device applies it), then `wanted`."""
        held = min(max(round(held_ns / self.plant.h_ns), 0), self.substeps * periods) if held_ns > 0 else 0
        if held and not self.docked:
            self.plant.advance(held)
        self.side.applied(wanted, self.plant.apply_torque(wanted))
        if self.trace is not None:
            self.trace.write(f"{self.seq} {' '.join(float(t).hex() for t in wanted)}\n")
        if self.docked and self.side.flags & wire.FLAG_TORQUE_ON:
            self.docked = False     # a controller has taken the arm out of its inkwell
            held = 0
        self.advance(periods, held)

    def advance(self, periods: int, done_steps: int = 0) -> None:
        """Integrate `periods` (less the physics steps already done) with the torque the
        plant holds (or rest in the inkwell)."""
        if self.docked:
            self.plant.hold(self.substeps * periods)
        elif self.substeps * periods > done_steps:
            self.plant.advance(self.substeps * periods - done_steps)
        self.seq += periods


class RealtimeLoop:
    """The device rate on the wall clock: each tick applies the newest fresh command."""

    def __init__(self, cfg: OmniConfig, dev: EmulatedDevice):
        self.dev = dev
        self.rate_hz = cfg.loop.rate_hz
        self.period_ns = cfg.loop.period_ns
        self.pacer = Pacer(cfg.loop.period_ns, round(cfg.emulator.spin_s * 1e9))

    def on_command(self, msg: wire.CommandMsg) -> None:
        """Nothing to do on arrival: the next tick chooses the newest command."""

    def run(self, put: Put, duration_s: float | None, stop: threading.Event) -> None:
        dev, pacer = self.dev, self.pacer
        end_seq = None if duration_s is None else round(duration_s * self.rate_hz)
        dev.publish(put)
        while not stop.is_set() and (end_seq is None or dev.seq < end_seq):
            periods = pacer.wait_next()
            if periods > 1:
                # Ticks this process missed (a stall of its own): the device decided nothing
                # meanwhile, so the arm went on with the torque it had; the tick it resumes on
                # chooses as usual (zero if the newest command has gone stale by then).
                dev.advance(periods - 1)
            dev.apply_and_advance(dev.side.choose(time.monotonic_ns()), 1,
                                  self.arrival_into_period() - (periods - 1) * self.period_ns)
            dev.publish(put)

    def arrival_into_period(self) -> int:
        """How far into the period just ended the newest command arrived [ns] (0: before
        it began): until then the arm had the previous torque, as on a device that applies a
        command when it comes."""
        newest = self.dev.side.newest
        return 0 if newest is None else newest.tx_ns + newest.latency_ns - self.dev.last_tx_ns

    def wake(self) -> None:
        """Nothing waits on a condition: the pacer's next tick sees the stop."""

    def report(self) -> dict:
        return {"skipped_ticks": self.pacer.skipped, "max_tick_lateness_us": round(self.pacer.late_max_ns / 1000)}


class LockstepLoop:
    """One period per answer: the command callback advances the plant (``on_command``); the
    loop's thread only waits, resending the current state when no answer comes (a daemon
    started later, a lost message) or while the commands say "disabled" (the plant holds)."""

    def __init__(self, cfg: OmniConfig, dev: EmulatedDevice):
        self.dev = dev
        self.rate_hz = cfg.loop.rate_hz
        self.period_ns = cfg.loop.period_ns
        self.resend_s = cfg.emulator.lockstep_resend_s
        self.controller_alive = False
        self._arrived = threading.Condition()
        self._put: Put | None = None          # set while the loop runs: commands advance the plant
        self._end_seq: int | None = None
        self._first_ns: int | None = None     # wall time of the first and last advance
        self._last_ns = 0

    def _done(self) -> bool:
        return self._end_seq is not None and self.dev.seq >= self._end_seq

    def on_command(self, msg: wire.CommandMsg) -> None:
        """Zenoh's thread: the answer to the current state advances the plant right here
        (no hand-off to the loop's thread)."""
        if self._put is None:
            return
        with self._arrived:
            if msg.answers_seq == self.dev.seq and msg.enable and not self._done():
                now = time.monotonic_ns()
                if self._first_ns is None:
                    self._first_ns = now
                self._last_ns = now
                self.dev.apply_and_advance(self.dev.side.apply_now(msg), 1)
                if not self._done():
                    self.dev.publish(self._put)
            self._arrived.notify()

    def wake(self) -> None:
        with self._arrived:
            self._arrived.notify()

    def run(self, put: Put, duration_s: float | None, stop: threading.Event) -> None:
        dev = self.dev
        self._end_seq = None if duration_s is None else round(duration_s * self.rate_hz)
        while not self.controller_alive and not stop.is_set():
            stop.wait(0.01)       # a state sent before anyone listens is lost
        with self._arrived:
            self._put = put
            dev.publish(put)
        while not stop.is_set() and not self._done():
            with self._arrived:
                seq = dev.seq
                self._arrived.wait(timeout=self.resend_s)
                if dev.seq != seq or stop.is_set() or self._done():
                    continue
                # No progress: no answer within resend_s, or an answer that says "disabled".
                # The plant holds; say the state again, but no faster than once a period, as
                # a device would (answering each "disabled" at once made the pair spin).
                wait_ns = dev.last_tx_ns + self.period_ns - time.monotonic_ns()
                if wait_ns > 0:
                    self._arrived.wait(timeout=wait_ns * 1e-9)
                    if dev.seq != seq or stop.is_set():
                        continue
                dev.publish(put)            # the plant held: the same state, said again
        with self._arrived:
            self._put = None

    def report(self) -> dict:
        r: dict = {"skipped_ticks": 0, "max_tick_lateness_us": 0}
        if self._first_ns is not None:   # the loop's own pace, without start-up and shutdown
            r["lockstep_wall_s"] = (self._last_ns - self._first_ns) * 1e-9
        return r


class Emulator:
    """The emulated device and its loop (``emulator.mode``, or ``mode``), on Zenoh."""

    def __init__(self, cfg: OmniConfig, mode: str | None = None, trace: TextIO | None = None):
        self.cfg = cfg
        self.mode = mode or cfg.emulator.mode
        self.dev = EmulatedDevice(cfg, self.mode == "lockstep", trace)
        self.loop: RealtimeLoop | LockstepLoop = (LockstepLoop if self.mode == "lockstep" else RealtimeLoop)(cfg, self.dev)
        self.keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
        self.stop = threading.Event()

    def _on_command(self, payload: bytes) -> None:  # Zenoh thread
        msg = self.dev.on_command(payload)
        if msg is not None:
            self.loop.on_command(msg)

    def _on_controller(self, alive: bool) -> None:
        if isinstance(self.loop, LockstepLoop):
            self.loop.controller_alive = alive

    def request_stop(self) -> None:
        self.stop.set()
        self.loop.wake()

    def run(self, duration_s: float | None = None) -> int:
        cfg = self.cfg
        with Process("omni-emulator") as proc:
            login = security.login(cfg, "device")   # a bad password or certificate fails here, nothing open
            proc.catch_signals(on_stop=self.request_stop)
            proc.os_settings(cfg, cfg.realtime.emulator_cpus)
            link = proc.link(cfg.transport, "device", login)
            proc.report(self.report)
            if self.dev.trace is not None:
                proc.on_exit(self.dev.trace.flush)
            put = link.publisher(self.keys.state)
            link.subscribe(self.keys.command, self._on_command)
            link.watch_liveliness(self.keys.alive_controller, self._on_controller)
            link.token(self.keys.alive_device)
            realtime.prepare_loop(self.cfg.realtime)
            self.loop.run(put, duration_s, self.stop)
        return 0

    def report(self) -> dict:
        """What the device side saw, printed as one JSON line at exit."""
        return {"mode": self.mode, "ticks": self.dev.seq, **self.dev.side.report(), **self.loop.report()}


def run(cfg: OmniConfig, mode: str | None, duration_s: float | None, trace_path: Path | None) -> int:
    trace = open(trace_path, "w", encoding="ascii") if trace_path else None
    try:
        return Emulator(cfg, mode, trace).run(duration_s)
    finally:
        if trace is not None:
            trace.close()
