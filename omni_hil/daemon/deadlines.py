"""Decides which cycles missed their deadline, and when timing means FAULT.

Every cycle, while RUNNING (``daemon`` section):
- a sequence gap: the cycles of the samples that never arrived (``gap``);
- how the previous reply fared, from the device's next state: applied after the device's
  next tick (``after_next_tick``: it applied an older command), or later than
  ``reply_deadline_periods`` after its state (``reply_latency``);
- the reply left the daemon later than that (``compute``);
- stale input: no sample for ``stale_after_periods``.
A cycle is counted once, under the kind that saw it first; ``max_consecutive_misses`` in
a row begin a stall on the way back (below).

Stalls. Samples that stop for longer than the stale threshold (or the device's
watchdog, if shorter) and resume within ``ride_through_s`` are a stall: counted (number,
length), and ridden through; so are a run of ``max_consecutive_misses`` and the device's
WATCHDOG while samples keep coming (a
stall on the way back: our replies did not reach it in time). With the ride-through off
(``ride_through_s`` not above the stale threshold) those two are FAULT, deadline_misses
and device_watchdog, as they were before the ride-through. Until the
device shows that it applies our replies again (a state whose applied command is our
previous reply and without WATCHDOG: "recovered"), its WATCHDOG and the misses of the
burst that follows a stall are expected: counted, not faults. No sample for longer than
``ride_through_s``, no recovery within it, or more than ``max_stalls`` stalls the
device's watchdog zeroed within ``stall_window_s``, is FAULT as before. The monitor is
told the times; it reads no clock."""

from __future__ import annotations

from typing import NamedTuple

from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.runtime.stats import LatencyStats

MISS_KINDS = ("gap", "after_next_tick", "reply_latency", "compute")


class Miss(NamedTuple):
    seq: int
    kind: str                     # one of MISS_KINDS
    what: str                     # for the log


class Verdict(NamedTuple):
    misses: list[Miss]
    fault: str | None             # the fault these timings mean, if any
    stall: tuple[str, str] | None = None   # (what, detail) when a stall began, ended or recovered


NONE = Verdict([], None)


class Stalls:
    """The stalls ridden through: how many, how long, and how many the device zeroed."""

    def __init__(self) -> None:
        self.count = 0
        self.max_ns = 0
        self.total_ns = 0
        self.watchdog_zeroed = 0        # stalls during which the device's watchdog zeroed the torque
        self.starts_ns: list[int] = []  # within the window

    def add(self, length_ns: int) -> None:
        self.count += 1
        self.max_ns = max(self.max_ns, length_ns)
        self.total_ns += length_ns

    def summary(self) -> dict:
        return {"count": self.count, "max_ms": self.max_ns / 1e6, "total_ms": self.total_ns / 1e6,
                "watchdog_zeroed": self.watchdog_zeroed}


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
        # not above the stale threshold (a lock-step config's 10 s, say): no ride-through
        self.ride_through_ns = max(round(cfg.daemon.ride_through_s * 1e9), self.stale_ns)
        self.ride_through_on = self.ride_through_ns > self.stale_ns
        self.period_ns = period_ns
        # A stall: a gap past the stale rule, or past the device's watchdog (then the device
        # zeroed our torque, whatever the stale rule says), whichever is shorter.
        self.watchdog_ns = cfg.watchdog_ns
        self.stall_ns = min(self.stale_ns, self.watchdog_ns)
        self.max_stalls = cfg.daemon.max_stalls
        self.stall_window_ns = round(cfg.daemon.stall_window_s * 1e9)
        self.stalls = Stalls()
        self.stalled_since_ns: int | None = None     # the last sample before a stall the timer saw begin
        self.recovering_since_ns: int | None = None  # a stall ended; the device has not yet applied our reply
        self._zeroed = False                         # the device said WATCHDOG during this stall's recovery
        self._last_missed_seq: int | None = None
        self._last_late_reply_seq: int | None = None     # the last reply a miss was counted against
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
        self.stalled_since_ns = self.recovering_since_ns = None

    @property
    def recovering(self) -> bool:
        return self.recovering_since_ns is not None

    def wake_after_ns(self, running: bool = True) -> int:
        """How long after the last sample the timer must look again (stale, or the stall's
        end; ARMED: the ride-through's end, the only time a gap matters there)."""
        if not running or self.stalled_since_ns is not None:
            return self.ride_through_ns + 1
        return self.stale_ns + 1

    def _miss(self, out: list[Miss], seq: int, kind: str, what: str,
              now_ns: int) -> tuple[str | None, tuple[str, str] | None]:
        """Count a miss; max_consecutive_misses in a row begin a stall on the way back
        (with the ride-through off: FAULT deadline_misses). Returns (fault, stall note)."""
        if seq == self._last_missed_seq:
            return None, None
        self._last_missed_seq = seq
        if kind != "gap":               # the others are about our reply to `seq`
            self._last_late_reply_seq = seq
        self.misses_by_kind[kind] += 1
        self.consecutive += 1
        out.append(Miss(seq, kind, what))
        if self.recovering or self.consecutive < self.max_consecutive:   # recovering: the burst after a stall
            return None, None
        if not self.ride_through_on:
            return "deadline_misses", None
        length = self.consecutive * self.period_ns
        return None, self._count_stall(now_ns - length, length, (
            "ridden", f"{self.consecutive} replies in a row reached the device late: a stall on the way back"))

    def on_sample(self, m: wire.StateMsg, rx_ns: int, gap: int, interval_ns: int | None, running: bool,
                  answered_before: bool) -> Verdict:
        """A state admitted while RUNNING (or not: only the applied seq is remembered).
        ``answered_before``: this run already replied to a state, so this one reports on it."""
        if not running:
            self._last_applied_seq = m.applied_cmd_seq
            return NONE
        # in this order; a fault ends the checks (the daemon is no longer RUNNING)
        misses: list[Miss] = []
        stall = None
        if gap:
            self.seq_gaps += gap
            fault, stall = self._miss(misses, m.seq, "gap", f"{gap} samples missing before seq {m.seq}", rx_ns)
            if fault:
                return self._done(m, misses, fault, stall)
        if interval_ns is not None:
            self.max_gap_ns = max(self.max_gap_ns, interval_ns)
            self.period.add_ns(interval_ns)
            if interval_ns > self.stall_ns:
                if interval_ns > self.ride_through_ns:
                    return self._done(m, misses, "stale_input")
                stall = self._stall(rx_ns, interval_ns)
        if self.recovering:
            if m.flags & wire.FLAG_WATCHDOG and not self._zeroed:
                if self._device_zeroed():
                    return self._done(m, misses, "stalls", stall)
            if not stall:
                stall = self._recovery(m, rx_ns)
                if stall is not None and stall[0] == "not_recovered":
                    return self._done(m, misses, "stall_not_recovered", stall)
        if answered_before:
            prev = self._last_reply_seq
            fault, late = None, None
            if m.applied_cmd_seq != prev:
                fault, late = self._miss(misses, prev, "after_next_tick",
                                         f"the device applied the command for seq {m.applied_cmd_seq}, not {prev}", rx_ns)
            elif m.applied_cmd_latency_ns > self.deadline_ns:
                fault, late = self._miss(misses, prev, "reply_latency",
                                         f"reply latency {m.applied_cmd_latency_ns / 1000:.0f} us for seq {prev}", rx_ns)
            else:
                self.consecutive = 0
            stall = stall or late
            if m.applied_cmd_latency_ns >= 0 and m.applied_cmd_seq != self._last_applied_seq:
                self.latency.add_ns(m.applied_cmd_latency_ns)   # each command once, late ones included
            if fault is None and m.flags & wire.FLAG_WATCHDOG and not self.recovering:
                fault, zeroed = self._return_stall(rx_ns)
                stall = stall or zeroed
            if fault:
                return self._done(m, misses, fault, stall)
        return self._done(m, misses, None, stall)

    def _stall(self, rx_ns: int, interval_ns: int) -> tuple[str, str]:
        """Samples resumed after interval_ns, within the ride-through: a stall."""
        return self._count_stall(rx_ns - interval_ns, interval_ns,
                                 ("ridden", f"{interval_ns / 1e6:.1f} ms without samples"))

    def _return_stall(self, rx_ns: int) -> tuple[str | None, tuple[str, str] | None]:
        """WATCHDOG while samples kept coming: our replies stopped reaching the device in
        time (a stall on the way back: the daemon's put, the link, the device's intake) for
        at least its watchdog time. A stall like the others: ridden through until the
        device applies our replies again, within the ride-through."""
        if not self.ride_through_on:
            return "device_watchdog", None
        length = self.watchdog_ns
        note = self._count_stall(rx_ns - length, length, (
            "ridden", f"the device's watchdog zeroed the torque while samples came: no reply of ours "
                      f"reached it fresh for {length / 1e6:.0f} ms or more"))
        return ("stalls" if self._device_zeroed() else None), note

    def _count_stall(self, start_ns: int, length_ns: int, note: tuple[str, str]) -> tuple[str, str]:
        """Count a stall that began at start_ns; the recovery is due within the ride-through
        from there. A stall while still recovering from one is the same disturbance going
        on: counted, but the recovery stays due from the first one's start."""
        self.stalls.add(length_ns)
        self.stalled_since_ns = None
        if self.recovering_since_ns is None:
            self.recovering_since_ns, self._zeroed = start_ns, False
        return note

    def _device_zeroed(self) -> bool:
        """The device's watchdog zeroed the torque in this stall (the arm fell): counted, and
        True when that makes more than max_stalls such stalls within stall_window_s. Stalls
        the device rode out with our torque held do not count toward the limit: the arm
        stayed under control."""
        st = self.stalls
        self._zeroed = True
        st.watchdog_zeroed += 1
        start = self.recovering_since_ns if self.recovering_since_ns is not None else 0
        st.starts_ns = [t for t in st.starts_ns if start - t <= self.stall_window_ns] + [start]
        return len(st.starts_ns) > self.max_stalls

    def _recovery(self, m: wire.StateMsg, rx_ns: int) -> tuple[str, str] | None:
        """After a stall: has the device applied our previous reply again, fresh and in time
        (and did that reply leave in time: no miss counted against it)?"""
        if (m.applied_cmd_seq == self._last_reply_seq and not m.flags & wire.FLAG_WATCHDOG
                and m.applied_cmd_latency_ns <= self.deadline_ns and self._last_late_reply_seq != self._last_reply_seq):
            took = rx_ns - self.recovering_since_ns       # type: ignore[operator]
            self.recovering_since_ns = None
            self.consecutive = 0
            return ("recovered", f"{took / 1e6:.1f} ms after the stall began"
                                 + ("; the device's watchdog had zeroed the torque" if self._zeroed else ""))
        if rx_ns - self.recovering_since_ns > self.ride_through_ns:   # type: ignore[operator]
            return ("not_recovered", f"the device applies no reply of ours {self.ride_through_ns / 1e6:.0f} ms "
                                     "after the stall began")
        return None

    def _done(self, m: wire.StateMsg, misses: list[Miss], fault: str | None,
              stall: tuple[str, str] | None = None) -> Verdict:
        self._last_applied_seq = m.applied_cmd_seq
        return Verdict(misses, fault, stall) if misses or fault or stall else NONE

    def on_reply(self, seq: int, rx_ns: int, done_ns: int, running: bool) -> Verdict:
        """The reply to `seq` left at done_ns."""
        self._last_reply_seq = seq
        self.compute.add_ns(done_ns - rx_ns)
        if running and done_ns - rx_ns > self.deadline_ns:
            misses: list[Miss] = []
            fault, stall = self._miss(misses, seq, "compute", f"compute {(done_ns - rx_ns) / 1000:.0f} us at seq {seq}",
                                      done_ns)
            return Verdict(misses, fault, stall)
        return NONE

    def stale(self, now_ns: int, last_rx_ns: int, running: bool) -> Verdict:
        """Between samples: no sample for stale_after_periods. While RUNNING that begins a
        stall (once), and is FAULT stale_input only past ride_through_s. While ARMED (no
        torque yet) a gap is FAULT stale_input only past ride_through_s (the link is lost);
        a shorter one restarts the stillness window (DaemonCore), as a stall is no fault."""
        quiet = now_ns - last_rx_ns
        if quiet <= self.stale_ns:
            return NONE
        if not running:
            return Verdict([], "stale_input") if quiet > self.ride_through_ns else NONE
        if quiet > self.ride_through_ns:
            self.max_gap_ns = max(self.max_gap_ns, quiet)
            return Verdict([], "stale_input")
        if self.stalled_since_ns == last_rx_ns:
            return NONE                  # this stall is known already
        self.stalled_since_ns = last_rx_ns
        return Verdict([], None, ("begin", f"no sample for {quiet / 1e6:.1f} ms: riding through "
                                           f"up to {self.ride_through_ns / 1e6:.0f} ms"))
