"""Decides the daemon's mode: the supervisor's transitions, ARMED → RUNNING through the
stillness gate and its timeout, and the state of the current run (the controller's
state, its cycle count, its index), which starts afresh in one place, ``start``."""

from __future__ import annotations

from omni_hil.config import OmniConfig
from omni_hil.control.cycle import CycleState
from omni_hil.control.faults import Reason
from omni_hil.daemon.supervisor import Event, Mode, Reply, StillnessGate, Supervisor


class ModeController:
    def __init__(self, cfg: OmniConfig, rad_per_count: float):
        d = cfg.daemon
        window = 0 if d.start_at_rest_window_s == 0 else max(1, round(d.start_at_rest_window_s * cfg.loop.rate_hz))
        self.sup = Supervisor()
        self.still = StillnessGate(window, d.start_at_rest_motion_rad / rad_per_count)
        self.rad_per_count = rad_per_count
        self.arm_timeout_ns = round(d.start_at_rest_timeout_s * 1e9)
        self.timeout_text = f"arm not still within {d.start_at_rest_timeout_s:g} s of enable"
        self.max_motion_rad = d.start_at_rest_motion_rad
        # the current run
        self.ctrl: CycleState | None = None
        self.running_cycles = 0
        self.run_index = -1                  # increments each time RUNNING starts

    @property
    def mode(self) -> Mode:
        return self.sup.mode

    @property
    def fault_reason(self) -> Reason | None:
        return self.sup.fault_reason

    @property
    def events(self) -> list[Event]:
        return self.sup.events

    # ------------------------------------------------------------ operator
    def enable(self, t_ns: int, link_up: bool) -> Reply:
        r = self.sup.enable(t_ns, link_up)
        if r.event is not None:              # IDLE → ARMED: stillness counts from here on
            self.still.clear()
        return r

    def disable(self, t_ns: int, reason: str = "disable") -> Reply:
        self.ctrl = None
        return self.sup.disable(t_ns, reason)

    def reset(self, t_ns: int) -> Reply:
        self.ctrl = None
        return self.sup.reset(t_ns)

    # ------------------------------------------------------------ the run
    def armed_sample(self, counts: tuple[int, int, int], t_ns: int) -> tuple[bool, Event | None]:
        """A healthy sample while ARMED: (True, None) when the arm is still and the run may
        start (``start``), (False, event) when ARMED timed out back to IDLE."""
        if self.still.push(counts):
            return True, None
        if t_ns - self.sup.armed_ns > self.arm_timeout_ns:
            return False, self.sup.disable(t_ns, reason=self.timeout_text).event
        return False, None

    def start(self, t_ns: int) -> Event | None:
        """ARMED → RUNNING; the run's state starts here."""
        e = self.sup.start(t_ns)
        if e is not None:
            self.ctrl = None
            self.running_cycles = 0
            self.run_index += 1
        return e

    def ran(self, ctrl: CycleState) -> None:
        """One control cycle of this run."""
        self.ctrl = ctrl
        self.running_cycles += 1

    def fault(self, t_ns: int, reason: Reason) -> Event | None:
        e = self.sup.fault(t_ns, reason)
        if e is not None:
            self.ctrl = None
        return e

    def arming(self, now_ns: int) -> dict | None:
        """Why ARMED has not started yet: how far each joint moved over the window so far."""
        if self.mode is not Mode.ARMED:
            return None
        return {"waiting_for": "the arm to be still",
                "window_samples": [self.still.filled, self.still.samples],
                "moved_rad": [round(c * self.rad_per_count, 6) for c in self.still.spans()],
                "max_rad": self.max_motion_rad,
                "disarms_in_s": round(max(0.0, (self.sup.armed_ns + self.arm_timeout_ns - now_ns) * 1e-9), 3)}
