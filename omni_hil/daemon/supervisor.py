"""The daemon's operating modes and their transitions, with nothing else in it.

  IDLE     link down or not enabled: zero torque (enable flag off)
  ARMED    enabled by the operator; the controller starts at the first healthy sample
           once the arm is still (``StillnessGate``): never on a falling or swinging arm.
           Not still within a timeout: back to IDLE, so it never starts later, unattended
  RUNNING  the controller's command goes out
  FAULT    latched: zero torque until ``reset`` (which returns to IDLE; enable re-arms)

Every transition is recorded as an event, so it can be logged and reported, and each
call returns the transition it made (None if it made none).
"""

from __future__ import annotations

from collections import deque
from enum import Enum
from typing import NamedTuple

from omni_hil.control.faults import Reason


class Mode(str, Enum):
    IDLE = "IDLE"
    ARMED = "ARMED"
    RUNNING = "RUNNING"
    FAULT = "FAULT"


class Event(NamedTuple):
    t_ns: int
    old: Mode
    new: Mode
    reason: str          # the request ("enable", ...), "arm still", a timeout's text, or the fault's Reason


class Reply(NamedTuple):
    """An operator request's answer, and the transition it made."""

    ok: bool
    message: str
    event: Event | None


class Supervisor:
    def __init__(self) -> None:
        self.mode = Mode.IDLE
        self.fault_reason: Reason | None = None
        self.events: list[Event] = []
        self.armed_ns = 0                    # when the operator last enabled

    def _go(self, t_ns: int, new: Mode, reason: str) -> Event:
        e = Event(t_ns, self.mode, new, reason)
        self.events.append(e)
        self.mode = new
        return e

    def enable(self, t_ns: int, link_up: bool) -> Reply:
        if self.mode is Mode.FAULT:
            return Reply(False, f"in FAULT ({self.fault_reason}): reset first", None)
        if self.mode in (Mode.ARMED, Mode.RUNNING):
            return Reply(True, f"already {self.mode.value}", None)
        if not link_up:
            return Reply(False, "no device: the link is down", None)
        self.armed_ns = t_ns
        return Reply(True, "ARMED", self._go(t_ns, Mode.ARMED, "enable"))

    def disable(self, t_ns: int, reason: str = "disable") -> Reply:
        e = self._go(t_ns, Mode.IDLE, reason) if self.mode in (Mode.ARMED, Mode.RUNNING) else None
        return Reply(True, self.mode.value, e)

    def reset(self, t_ns: int) -> Reply:
        e = None
        if self.mode is Mode.FAULT:
            self.fault_reason = None
            e = self._go(t_ns, Mode.IDLE, "reset")
        return Reply(True, self.mode.value, e)

    def start(self, t_ns: int) -> Event | None:
        """ARMED → RUNNING, on the first healthy sample after enable with the arm still."""
        return self._go(t_ns, Mode.RUNNING, "arm still") if self.mode is Mode.ARMED else None

    def fault(self, t_ns: int, reason: Reason) -> Event | None:
        """Latch a fault while ARMED or RUNNING; returns the transition, None if none was made."""
        if self.mode in (Mode.ARMED, Mode.RUNNING):
            self.fault_reason = reason
            return self._go(t_ns, Mode.FAULT, reason)
        return None


class StillnessGate:
    """The condition of ARMED → RUNNING: over the last ``samples`` encoder readings, no
    joint moved more than ``max_counts``. With ``samples`` 0 the gate is always open."""

    def __init__(self, samples: int, max_counts: float):
        self.samples = samples
        self.max_counts = max_counts
        self._window: deque[tuple[int, int, int]] = deque(maxlen=max(samples, 1))

    def clear(self) -> None:
        self._window.clear()

    @property
    def filled(self) -> int:
        return len(self._window) if self.samples else 0

    def spans(self) -> tuple[int, int, int]:
        """How far each joint moved over the window so far [counts]."""
        w = self._window
        if not w:
            return (0, 0, 0)
        return tuple(max(c[i] for c in w) - min(c[i] for c in w) for i in range(3))  # type: ignore[return-value]

    def push(self, counts: tuple[int, int, int]) -> bool:
        """Add a reading; True when the arm counts as still."""
        if self.samples == 0:
            return True
        self._window.append(counts)
        return len(self._window) == self.samples and max(self.spans()) <= self.max_counts
