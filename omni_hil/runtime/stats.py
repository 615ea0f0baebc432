"""Timing statistics with bounded memory: a histogram and the exact maximum.

Bins are 1 µs wide up to 2 ms, 10 µs up to 20 ms, 100 µs up to 200 ms, then one overflow
bin: percentiles are exact to the microsecond where deadlines live (≤ 2 ms), and a
summary costs a few microseconds (it runs under the daemon's loop lock, at 10 Hz). O(1)
per sample, so a soak run does not grow."""

from __future__ import annotations

import math

import numpy as np

_T1, _T2, _T3 = 2_000, 20_000, 200_000             # tier ends [µs]
_N1, _N2, _N3 = _T1, (_T2 - _T1) // 10, (_T3 - _T2) // 100
_EDGES_US = np.concatenate([np.arange(0, _T1), np.arange(_T1, _T2, 10), np.arange(_T2, _T3, 100)]).astype(float)


def _bin(us: int) -> int:
    if us < _T1:
        return us
    if us < _T2:
        return _N1 + (us - _T1) // 10
    if us < _T3:
        return _N1 + _N2 + (us - _T2) // 100
    return _N1 + _N2 + _N3


class LatencyStats:
    def __init__(self) -> None:
        self._bins = np.zeros(_N1 + _N2 + _N3 + 1, dtype=np.int64)
        self.count = 0
        self.max_ns = 0

    def add_ns(self, value_ns: int) -> None:
        if value_ns < 0:
            return
        self._bins[_bin(value_ns // 1000)] += 1
        self.count += 1
        if value_ns > self.max_ns:
            self.max_ns = value_ns

    def _percentiles(self, ps: tuple[float, ...]) -> list[float]:
        if self.count == 0:
            return [math.nan] * len(ps)
        cum = np.cumsum(self._bins)
        out = []
        for p in ps:
            idx = int(np.searchsorted(cum, max(1, math.ceil(self.count * p / 100.0))))
            out.append(float(_EDGES_US[idx]) if idx < len(_EDGES_US) else self.max_ns / 1000.0)
        return out

    def percentile_us(self, p: float) -> float:
        """The lower edge of the bin where p % of the samples are reached; NaN if none."""
        return self._percentiles((p,))[0]

    def summary(self) -> dict[str, float | int]:
        p50, p99 = self._percentiles((50.0, 99.0))
        return {"p50": p50, "p99": p99, "max": self.max_ns / 1000.0 if self.count else math.nan, "count": self.count}

    def histogram(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower bin edges [µs], counts), without the overflow bin."""
        return _EDGES_US, self._bins[:-1]
