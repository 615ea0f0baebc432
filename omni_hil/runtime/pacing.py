"""Pacing on a monotonic clock with absolute deadlines: sleep until shortly before the
deadline, then spin. Deadlines are k·period from the start, so error never accumulates;
a tick that is late by whole periods skips them (counted) instead of bursting.

The spin is a busy loop. Yielding in it (``sleep(0)``) was measured worse on the 1 kHz
bench: each yield costs ~60 µs, lateness p50 went from 0 to ~70 µs and skipped ticks
from 4-6 to 7-10 per 3000. A callback that arrives during the spin waits at most the
spin (``emulator.spin_s``, 200 µs)."""

from __future__ import annotations

import time


class Pacer:
    def __init__(self, period_ns: int, spin_ns: int, start_ns: int | None = None):
        self.period_ns = period_ns
        self.spin_ns = spin_ns
        self.start_ns = time.monotonic_ns() if start_ns is None else start_ns
        self.tick = 0
        self.skipped = 0
        self.late_max_ns = 0

    def wait_next(self) -> int:
        """Block until the next deadline; returns how many periods passed (1, or more after an overrun)."""
        deadline = self.start_ns + (self.tick + 1) * self.period_ns
        spin = self.spin_ns
        while True:
            rem = deadline - time.monotonic_ns()
            if rem <= 0:
                break
            if rem > spin:
                time.sleep((rem - spin) * 1e-9)
        late = time.monotonic_ns() - deadline
        self.late_max_ns = max(self.late_max_ns, late)
        n = 1 + late // self.period_ns
        self.skipped += n - 1
        self.tick += n
        return n
