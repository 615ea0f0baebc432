"""Decides which cycles missed their deadline, and when timing means FAULT.

Every cycle, while RUNNING (``daemon`` section):
- a sequence gap: the cycles of the samples that never arrived (``gap``);
- how the previous reply fared, from the device's next state: applied after the device's
  next tick (``after_next_tick``: it applied an older command), or later than
  ``reply_deadline_periods`` after its state (``reply_latency``);
- the reply left the daemon later than that (``compute``);
- stale input: no sample for ``stale_after_periods``.
A cycle is counted once, under the kind that saw it first; ``max_consecutive_misses`` in
a row, stale input, or the device's watchdog zeroing our torque mean FAULT. The monitor
is told the times; it reads no clock."""

from __future__ import annotations

from typing import NamedTuple

from . import wire
from .config import OmniConfig
from .stats import LatencyStats

MISS_KINDS = ("gap", "after_next_tick", "reply_latency", "compute")


class Miss(NamedTuple):
    seq: int
    kind: str                     # one of MISS_KINDS
    what: str                     # for the log


class Verdict(NamedTuple):
    misses: list[Miss]
    fault: str | None             # the fault these timings mean, if any


NONE = Verdict([], None)


class DeadlineMonitor:
    def __init__(self, cfg: OmniConfig):
        period_ns = cfg.loop.period_ns
        self.stale_ns = round(cfg.daemon.stale_after_periods * period_ns)
        self.deadline_ns = round(cfg.daemon.reply_deadline_periods * period_ns)
        self.max_consecutive = cfg.daemon.max_consecutive_misses
        self.misses_by_kind = {k: 0 for k in MISS_KINDS}
        self.seq_gaps = 0
        self.max_gap_ns = 0             # largest interval between samples while RUNNING
        self.latency = LatencyStats()   # state sent → command received, as the device reports it
        self.compute = LatencyStats()   # state received → command sent
        self.period = LatencyStats()    # interval between samples while RUNNING
        self.consecutive = 0
        self._last_missed_seq: int | None = None
        self._last_reply_seq: int | None = None
        self._last_applied_seq: int | None = None

    @property
    def deadline_misses(self) -> int:
        return sum(self.misses_by_kind.values())

    @property
    def in_a_run_of_misses(self) -> bool:
        return self.consecutive >= self.max_consecutive

    def new_run(self) -> None:
        self.consecutive = 0

    def _miss(self, out: list[Miss], seq: int, kind: str, what: str) -> str | None:
        if seq == self._last_missed_seq:
            return None
        self._last_missed_seq = seq
        self.misses_by_kind[kind] += 1
        self.consecutive += 1
        out.append(Miss(seq, kind, what))
        return "deadline_misses" if self.consecutive >= self.max_consecutive else None

    def on_sample(self, m: wire.StateMsg, gap: int, interval_ns: int | None, running: bool,
                  answered_before: bool) -> Verdict:
        """A state admitted while RUNNING (or not: only the applied seq is remembered).
        ``answered_before``: this run already replied to a state, so this one reports on it."""
        if not running:
            self._last_applied_seq = m.applied_cmd_seq
            return NONE
        # in this order; a fault ends the checks (the daemon is no longer RUNNING)
        misses: list[Miss] = []
        if gap:
            self.seq_gaps += gap
            if fault := self._miss(misses, m.seq, "gap", f"{gap} samples missing before seq {m.seq}"):
                return self._done(m, misses, fault)
        if interval_ns is not None:
            self.max_gap_ns = max(self.max_gap_ns, interval_ns)
            self.period.add_ns(interval_ns)
            if interval_ns > self.stale_ns:
                return self._done(m, misses, "stale_input")
        if answered_before:
            prev = self._last_reply_seq
            fault = None
            if m.applied_cmd_seq != prev:
                fault = self._miss(misses, prev, "after_next_tick",
                                   f"the device applied the command for seq {m.applied_cmd_seq}, not {prev}")
            elif m.applied_cmd_latency_ns > self.deadline_ns:
                fault = self._miss(misses, prev, "reply_latency",
                                   f"reply latency {m.applied_cmd_latency_ns / 1000:.0f} us for seq {prev}")
            else:
                self.consecutive = 0
            if m.applied_cmd_latency_ns >= 0 and m.applied_cmd_seq != self._last_applied_seq:
                self.latency.add_ns(m.applied_cmd_latency_ns)   # each command once, late ones included
            if fault is None and m.flags & wire.FLAG_WATCHDOG:
                fault = "device_watchdog"
            if fault:
                return self._done(m, misses, fault)
        return self._done(m, misses, None)

    def _done(self, m: wire.StateMsg, misses: list[Miss], fault: str | None) -> Verdict:
        self._last_applied_seq = m.applied_cmd_seq
        return Verdict(misses, fault) if misses or fault else NONE

    def on_reply(self, seq: int, rx_ns: int, done_ns: int, running: bool) -> Verdict:
        """The reply to `seq` left at done_ns."""
        self._last_reply_seq = seq
        self.compute.add_ns(done_ns - rx_ns)
        if running and done_ns - rx_ns > self.deadline_ns:
            misses: list[Miss] = []
            fault = self._miss(misses, seq, "compute", f"compute {(done_ns - rx_ns) / 1000:.0f} us at seq {seq}")
            return Verdict(misses, fault)
        return NONE

    def stale(self, now_ns: int, last_rx_ns: int, running: bool) -> bool:
        """No sample for stale_after_periods (checked between samples)."""
        if now_ns - last_rx_ns <= self.stale_ns:
            return False
        if running:
            self.max_gap_ns = max(self.max_gap_ns, now_ns - last_rx_ns)
        return True
