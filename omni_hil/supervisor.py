"""The daemon's operating modes and their transitions, with nothing else in it.

  IDLE     link down or not enabled: zero torque (enable flag off)
  ARMED    enabled by the operator; the controller starts at the next healthy sample
  RUNNING  the controller's command goes out
  FAULT    latched: zero torque until ``reset`` (which returns to IDLE; enable re-arms)

Every transition is recorded as an event, so it can be logged and reported.
"""

from __future__ import annotations

from enum import Enum
from typing import NamedTuple


class Mode(str, Enum):
    IDLE = "IDLE"
    ARMED = "ARMED"
    RUNNING = "RUNNING"
    FAULT = "FAULT"


class Event(NamedTuple):
    t_ns: int
    old: Mode
    new: Mode
    reason: str


class Supervisor:
    def __init__(self) -> None:
        self.mode = Mode.IDLE
        self.fault_reason: str | None = None
        self.events: list[Event] = []

    def _go(self, t_ns: int, new: Mode, reason: str) -> None:
        self.events.append(Event(t_ns, self.mode, new, reason))
        self.mode = new

    def enable(self, t_ns: int, link_up: bool) -> tuple[bool, str]:
        if self.mode is Mode.FAULT:
            return False, f"in FAULT ({self.fault_reason}): reset first"
        if self.mode in (Mode.ARMED, Mode.RUNNING):
            return True, f"already {self.mode.value}"
        if not link_up:
            return False, "no device: the link is down"
        self._go(t_ns, Mode.ARMED, "enable")
        return True, "ARMED"

    def disable(self, t_ns: int, reason: str = "disable") -> tuple[bool, str]:
        if self.mode in (Mode.ARMED, Mode.RUNNING):
            self._go(t_ns, Mode.IDLE, reason)
        return True, self.mode.value

    def reset(self, t_ns: int) -> tuple[bool, str]:
        if self.mode is Mode.FAULT:
            self.fault_reason = None
            self._go(t_ns, Mode.IDLE, "reset")
        return True, self.mode.value

    def start(self, t_ns: int) -> None:
        """ARMED → RUNNING, on the first healthy sample after enable."""
        if self.mode is Mode.ARMED:
            self._go(t_ns, Mode.RUNNING, "first sample")

    def fault(self, t_ns: int, reason: str) -> bool:
        """Latch a fault while ARMED or RUNNING; returns whether it latched now."""
        if self.mode in (Mode.ARMED, Mode.RUNNING):
            self.fault_reason = reason
            self._go(t_ns, Mode.FAULT, reason)
            return True
        return False
