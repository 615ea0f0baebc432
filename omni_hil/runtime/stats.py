"""Timing statistics with bounded memory: a histogram and the exact maximum.

Bins are 1 µs wide up to 2 ms, 10 µs up to 20 ms, 100 µs up to 200 ms, then one overflow
bin: percentiles are exact to the microsecond where deadlines live (≤ 2 ms). O(1) per
sample, so a soak run does not grow. The counts are Python lists, with a second level of
one count per block of ``BLOCK`` bins: a percentile sums the 57 blocks, then the bins of
one block, so a summary touches about a kilobyte, not the 45 KB of the bins (it runs
under the daemon's loop lock, at 10 Hz: a cumsum over every bin took 250 µs there, long
enough to make the next state miss its tick, docs/timing.md "1 kHz")."""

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


_NBINS = _N1 + _N2 + _N3 + 1
BLOCK = 100                                       # bins per block of the second level
_EDGES = _EDGES_US.tolist()


class LatencyStats:
    def __init__(self) -> None:
        self._bins = [0] * _NBINS
        self._blocks = [0] * (-(-_NBINS // BLOCK))
        self.count = 0
        self.max_ns = 0

    def add_ns(self, value_ns: int) -> None:
        if value_ns < 0:
            return
        i = _bin(value_ns // 1000)
        self._bins[i] += 1
        self._blocks[i // BLOCK] += 1
        self.count += 1
        if value_ns > self.max_ns:
            self.max_ns = value_ns

    def _index(self, rank: int) -> int:
        """The bin where the rank-th smallest sample (from 1) lies."""
        seen, blocks = 0, self._blocks
        for b, n in enumerate(blocks):
            if seen + n >= rank:
                i = b * BLOCK
                for n_i in self._bins[i:i + BLOCK]:
                    seen += n_i
                    if seen >= rank:
                        return i
                    i += 1
            seen += n
        return _NBINS - 1

    def _percentiles(self, ps: tuple[float, ...]) -> list[float]:
        if self.count == 0:
            return [math.nan] * len(ps)
        out = []
        for p in ps:
            idx = self._index(max(1, math.ceil(self.count * p / 100.0)))
            out.append(_EDGES[idx] if idx < len(_EDGES) else self.max_ns / 1000.0)
        return out

    def percentile_us(self, p: float) -> float:
        """The lower edge of the bin where p % of the samples are reached; NaN if none."""
        return self._percentiles((p,))[0]

    def summary(self) -> dict[str, float | int]:
        p50, p99 = self._percentiles((50.0, 99.0))
        return {"p50": p50, "p99": p99, "max": self.max_ns / 1000.0 if self.count else math.nan, "count": self.count}

    def histogram(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower bin edges [µs], counts), without the overflow bin."""
        return _EDGES_US, np.array(self._bins[:-1], dtype=np.int64)
