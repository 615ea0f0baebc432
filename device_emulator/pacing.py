"""Pacing on a monotonic clock with absolute deadlines: sleep until shortly before the
deadline, then spin. Deadlines are k·period from the start, so error never accumulates;
a tick that is late by whole periods skips them (counted) instead of bursting. The spin
yields the GIL on every pass (``sleep(0)``): a Zenoh callback that arrives meanwhile
runs at once instead of waiting out the interpreter's switch interval."""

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
            time.sleep((rem - spin) * 1e-9 if rem > spin else 0)
        late = time.monotonic_ns() - deadline
        self.late_max_ns = max(self.late_max_ns, late)
        n = 1 + late // self.period_ns
        self.skipped += n - 1
        self.tick += n
        return n
