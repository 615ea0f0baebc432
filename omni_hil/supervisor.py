"""The daemon's operating modes and their transitions, with nothing else in it.

  IDLE     link down or not enabled: zero torque (enable flag off)
  ARMED    enabled by the operator; the controller starts at the first healthy sample
           once the arm is still (``StillnessGate``): never on a falling or swinging arm.
           Not still within a timeout: back to IDLE, so it never starts later, unattended
  RUNNING  the controller's command goes out
  FAULT    latched: zero torque until ``reset`` (which returns to IDLE; enable re-arms)

Every transition is recorded as an event, so it can be logged and reported.
"""

from __future__ import annotations

from collections import deque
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
        self.armed_ns = 0                    # when the operator last enabled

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
        self.armed_ns = t_ns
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
        """ARMED → RUNNING, on the first healthy sample after enable with the arm still."""
        if self.mode is Mode.ARMED:
            self._go(t_ns, Mode.RUNNING, "arm still")

    def fault(self, t_ns: int, reason: str) -> bool:
        """Latch a fault while ARMED or RUNNING; returns whether it latched now."""
        if self.mode in (Mode.ARMED, Mode.RUNNING):
            self.fault_reason = reason
            self._go(t_ns, Mode.FAULT, reason)
            return True
        return False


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
