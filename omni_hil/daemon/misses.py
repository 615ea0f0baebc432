"""Which cycles missed their deadline, by kind (``MissKind``), and the run of them in a row.

A cycle is counted once, under the kind that saw it first: a sequence gap (``gap``), the
previous reply applied after the device's next tick (``after_next_tick``) or later than
the reply deadline after its state (``reply_latency``), the reply leaving the daemon later
than that (``compute``). Being told that a reply was on time ends the run. Whether a run
means a stall or FAULT is the stall tracker's to say (``stalls.StallTracker``)."""

from __future__ import annotations

from typing import NamedTuple

from omni_hil.protocol import wire
from omni_hil.types import Named


class MissKind(Named):
    GAP = "gap"
    AFTER_NEXT_TICK = "after_next_tick"
    REPLY_LATENCY = "reply_latency"
    COMPUTE = "compute"


class Miss(NamedTuple):
    seq: int
    kind: MissKind
    what: str                     # for the log


class MissClassifier:
    def __init__(self, deadline_ns: int, max_consecutive: int):
        self.deadline_ns = deadline_ns
        self.max_consecutive = max_consecutive
        self.by_kind = {k: 0 for k in MissKind}
        self.consecutive = 0
        self.last_reply_seq: int | None = None       # the last reply that left
        self._last_missed_seq: int | None = None
        self._last_late_reply_seq: int | None = None  # the last reply a miss was counted against

    @property
    def total(self) -> int:
        return sum(self.by_kind.values())

    def counts(self) -> dict[str, int]:
        """The counts by kind's name (status and summary JSON; orjson wants str keys)."""
        return {k.value: n for k, n in self.by_kind.items()}

    @property
    def in_a_run(self) -> bool:
        return self.consecutive >= self.max_consecutive

    def end_run(self) -> None:
        self.consecutive = 0

    def _count(self, seq: int, kind: MissKind, what: str) -> Miss | None:
        """The miss, or None when this cycle was counted already (once per seq)."""
        if seq == self._last_missed_seq:
            return None
        self._last_missed_seq = seq
        if kind is not MissKind.GAP:       # the others are about our reply to `seq`
            self._last_late_reply_seq = seq
        self.by_kind[kind] += 1
        self.consecutive += 1
        return Miss(seq, kind, what)

    def gap(self, seq: int, missing: int) -> Miss | None:
        return self._count(seq, MissKind.GAP, f"{missing} samples missing before seq {seq}")

    def reply_fared(self, m: wire.StateMsg) -> Miss | None:
        """How our previous reply fared, from the device's next state: a miss, or None
        (on time: the run ends; or counted already)."""
        prev = self.last_reply_seq
        if m.applied_cmd_seq != prev:
            return self._count(prev, MissKind.AFTER_NEXT_TICK,
                               f"the device applied the command for seq {m.applied_cmd_seq}, not {prev}")
        if m.applied_cmd_latency_ns > self.deadline_ns:
            return self._count(prev, MissKind.REPLY_LATENCY,
                               f"reply latency {m.applied_cmd_latency_ns / 1000:.0f} us for seq {prev}")
        self.consecutive = 0
        return None

    def replied(self, seq: int, compute_ns: int, running: bool) -> Miss | None:
        """The reply to `seq` left compute_ns after its state came: late past the deadline."""
        self.last_reply_seq = seq
        if running and compute_ns > self.deadline_ns:
            return self._count(seq, MissKind.COMPUTE, f"compute {compute_ns / 1000:.0f} us at seq {seq}")
        return None

    def reply_landed(self, m: wire.StateMsg) -> bool:
        """The device applied our previous reply fresh (no WATCHDOG) and in time, and it
        left in time (no miss counted against it)."""
        return (m.applied_cmd_seq == self.last_reply_seq and not m.flags & wire.FLAG_WATCHDOG
                and m.applied_cmd_latency_ns <= self.deadline_ns and self._last_late_reply_seq != self.last_reply_seq)
