"""Timing statistics with bounded memory: a histogram of 1 µs bins (up to a ceiling,
then one overflow bin) and the exact maximum. O(1) per sample, so a soak run does not
grow; percentiles are exact to the microsecond below the ceiling."""

from __future__ import annotations

import math

import numpy as np


class LatencyStats:
    def __init__(self, ceiling_us: int = 200_000):
        self._ceiling = ceiling_us
        self._bins = np.zeros(ceiling_us + 1, dtype=np.int64)
        self.count = 0
        self.max_ns = 0

    def add_ns(self, value_ns: int) -> None:
        if value_ns < 0:
            return
        self._bins[min(value_ns // 1000, self._ceiling)] += 1
        self.count += 1
        if value_ns > self.max_ns:
            self.max_ns = value_ns

    def percentile_us(self, p: float) -> float:
        """The smallest bin whose cumulative count reaches p % of the samples; NaN if none."""
        if self.count == 0:
            return math.nan
        target = max(1, math.ceil(self.count * p / 100.0))
        idx = int(np.searchsorted(np.cumsum(self._bins), target))
        return float(idx) if idx < self._ceiling else self.max_ns / 1000.0

    def summary(self) -> dict[str, float | int]:
        return {"p50": self.percentile_us(50), "p99": self.percentile_us(99),
                "max": self.max_ns / 1000.0 if self.count else math.nan, "count": self.count}
