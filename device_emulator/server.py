"""The emulator process: the plant behind the same Zenoh protocol as a real bridge.

- realtime: publishes the state at the device rate on a monotonic clock (absolute
  deadlines, sleep then spin). Each tick integrates the period just ended with the latest
  command, as a device applies its newest torque, then publishes the new state. Ticks this
  process missed (its own stall) are integrated with the torque it was applying.
- lockstep: advances one period only once the command answering the last state has
  arrived, so a run over Zenoh is deterministic. While the commands say "disabled" the
  plant is paused and the state is resent every ``lockstep_resend_s``.

Which command is applied, the watchdog, the flags and the state's bytes are the shared
device side's (omni_hil.protocol.device_side), as in the OpenHaptics bridge; this module keeps
only the plant's pacing. The plant clamps to the device limits. With
``docked_until_enabled`` the realtime arm rests at its initial pose, as a real Omni rests
in its inkwell, until the first enabled command; from then on it is free (and falls if
the torque stops).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path
from typing import TextIO

from omni_hil.runtime import realtime, security
from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.protocol.device_side import DeviceSide
from omni_hil.runtime.transport import Link

from omni_hil.runtime.pacing import Pacer
from .plant import Plant
from omni_hil.types import Vec3


class Emulator:
    """The plant and its pacer behind the shared device side (omni_hil.protocol.device_side)."""

    def __init__(self, cfg: OmniConfig, mode: str | None = None, trace: TextIO | None = None):
        self.cfg = cfg
        self.mode = mode or cfg.emulator.mode
        self.plant = Plant(cfg)
        self.codec = wire.Codec.from_config(cfg)
        self.keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
        self.period_ns = cfg.loop.period_ns
        self.substeps = cfg.physics_substeps
        self.side = DeviceSide(self.codec, cfg.watchdog_ns,
                               lockstep=self.mode == "lockstep")
        self.trace = trace
        self._arrived = threading.Condition()
        self._controller_alive = False
        self._stop = threading.Event()
        self.seq = 0
        self.pacer: Pacer | None = None
        self.docked = cfg.emulator.docked_until_enabled and self.mode == "realtime"
        self._lockstep_put = None            # set while lock-step runs: commands advance the plant
        self._lockstep_end: int | None = None
        self._last_tx_ns = 0
        self._lockstep_first_ns: int | None = None   # wall time of the first and last lock-step advance
        self._lockstep_last_ns = 0

    # ---------------------------------------------------------------- callbacks
    def _on_command(self, payload: bytes) -> None:  # Zenoh thread
        msg = self.side.on_command(payload, time.monotonic_ns())
        if msg is None or self._lockstep_put is None:
            return
        with self._arrived:
            if msg.answers_seq == self.seq and msg.enable:
                self._lockstep_advance(msg)   # right here: no hand-off to the main thread
            self._arrived.notify()

    def _on_controller(self, alive: bool) -> None:
        self._controller_alive = alive

    def request_stop(self, *_: object) -> None:
        self._stop.set()
        with self._arrived:
            self._arrived.notify()

    # ---------------------------------------------------------------- state out
    def _publish(self, put) -> None:
        self._last_tx_ns = now = time.monotonic_ns()
        put(self.side.state(self.seq, self.plant.read(), now))

    def _apply_and_advance(self, wanted: Vec3, periods: int) -> None:
        """Hold the torque over the period(s) just ended and integrate them."""
        self.side.applied(wanted, self.plant.apply_torque(wanted))
        if self.trace is not None:
            self.trace.write(f"{self.seq} {' '.join(float(t).hex() for t in wanted)}\n")
        if self.docked and self.side.flags & wire.FLAG_TORQUE_ON:
            self.docked = False     # a controller has taken the arm out of its inkwell
        if self.docked:
            self.plant.hold(self.substeps * periods)
        else:
            self.plant.advance(self.substeps * periods)
        self.seq += periods

    def _overran(self, periods: int) -> None:
        """This process missed `periods` ticks (a stall of its own): the device decided
        nothing meanwhile, so the arm went on with the torque it had; the tick it resumes on
        chooses as usual (zero if the newest command has gone stale by then)."""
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
            "mode": self.mode, "ticks": self.seq, **self.side.report(),
            "skipped_ticks": self.pacer.skipped if self.pacer else 0,
            "max_tick_lateness_us": round(self.pacer.late_max_ns / 1000) if self.pacer else 0,
        }
        if self._lockstep_first_ns is not None:   # the loop's own pace, without start-up and shutdown
            r["lockstep_wall_s"] = (self._lockstep_last_ns - self._lockstep_first_ns) * 1e-9
        return r

    def _run_realtime(self, put, duration_s: float | None) -> None:
        end_seq = None if duration_s is None else round(duration_s * self.cfg.loop.rate_hz)
        pacer = self.pacer = Pacer(self.period_ns, round(self.cfg.emulator.spin_s * 1e9))
        self._publish(put)
        while not self._stop.is_set() and (end_seq is None or self.seq < end_seq):
            periods = pacer.wait_next()
            if periods > 1:
                self._overran(periods - 1)
            self._apply_and_advance(self.side.choose(time.monotonic_ns()), 1)
            self._publish(put)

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
            self._lockstep_put = put
            self._publish(put)
        while not self._stop.is_set() and not self._lockstep_done():
            with self._arrived:
                seq = self.seq
                self._arrived.wait(timeout=resend_s)
                if self.seq != seq or self._stop.is_set() or self._lockstep_done():
                    continue
                # No progress: no answer within resend_s, or an answer that says "disabled".
                # The plant holds; say the state again, but no faster than once a period, as
                # a device would (answering each "disabled" at once made the pair spin).
                wait_ns = self._last_tx_ns + self.period_ns - time.monotonic_ns()
                if wait_ns > 0:
                    self._arrived.wait(timeout=wait_ns * 1e-9)
                    if self.seq != seq or self._stop.is_set():
                        continue
                self._publish(put)            # the plant held: the same state, said again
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
        self._apply_and_advance(self.side.apply_now(msg), 1)
        if not self._lockstep_done():
            self._publish(self._lockstep_put)


def run(cfg: OmniConfig, mode: str | None, duration_s: float | None, trace_path: Path | None) -> int:
    trace = open(trace_path, "w", encoding="ascii") if trace_path else None
    try:
        return Emulator(cfg, mode, trace).run(duration_s)
    finally:
        if trace is not None:
            trace.close()
