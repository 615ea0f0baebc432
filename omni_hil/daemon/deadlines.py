"""Decides which cycles missed their deadline, and when timing means FAULT.

Every cycle, while RUNNING (``daemon`` section):
- a sequence gap: the cycles of the samples that never arrived (``gap``);
- how the previous reply fared, from the device's next state: applied after the device's
  next tick (``after_next_tick``: it applied an older command), or later than
  ``reply_deadline_periods`` after its state (``reply_latency``);
- the reply left the daemon later than that (``compute``);
- stale input: no sample for ``stale_after_periods``.
A cycle is counted once, under the kind that saw it first; ``max_consecutive_misses`` in
a row begin a stall on the way back.

``DeadlineMonitor`` composes three parts, each with one job: ``TimingStats`` (the
latency, compute and period statistics, the largest gap, the sequence gaps),
``misses.MissClassifier`` (which cycles missed, by kind, and the run of them) and
``stalls.StallTracker`` (stalls ridden through, their recovery, and their faults: the
rules are in omni_hil/daemon/stalls.py). The monitor is told the times; it reads no clock."""

from __future__ import annotations

from typing import NamedTuple

from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.control.faults import Fault
from omni_hil.daemon.misses import Miss, MissClassifier
from omni_hil.daemon.stalls import StallLimits, StallReport, StallTracker, Stalls
from omni_hil.runtime.stats import LatencyStats


class Verdict(NamedTuple):
    misses: list[Miss]
    fault: Fault | None                   # the fault these timings mean, if any
    stall: StallReport | None = None      # when a stall began, was ridden, recovered or did not


NONE = Verdict([], None)


class TimingStats:
    """How the cycles' timing went while RUNNING, for status and the summary."""

    def __init__(self) -> None:
        self.seq_gaps = 0
        self.max_gap_ns = 0             # largest interval between samples while RUNNING
        self.latency = LatencyStats()   # state sent → command received, as the device reports it
        self.compute = LatencyStats()   # state received → command sent
        self.period = LatencyStats()    # interval between samples while RUNNING
        self._last_applied_seq: int | None = None

    def interval(self, interval_ns: int) -> None:
        self.max_gap_ns = max(self.max_gap_ns, interval_ns)
        self.period.add_ns(interval_ns)

    def quiet(self, quiet_ns: int) -> None:
        """No sample for quiet_ns (the timer's view): a gap, though no sample ended it."""
        self.max_gap_ns = max(self.max_gap_ns, quiet_ns)

    def reply_latency(self, m: wire.StateMsg) -> None:
        """The device's latency for the command it applied: each command once, late ones included."""
        if m.applied_cmd_latency_ns >= 0 and m.applied_cmd_seq != self._last_applied_seq:
            self.latency.add_ns(m.applied_cmd_latency_ns)

    def seen(self, m: wire.StateMsg) -> None:
        """Every admitted state, RUNNING or not: the command it says was applied."""
        self._last_applied_seq = m.applied_cmd_seq


class DeadlineMonitor:
    def __init__(self, cfg: OmniConfig):
        period_ns = cfg.loop.period_ns
        self.limits = StallLimits.from_config(cfg)
        self.stale_ns = self.limits.stale_ns
        self.stats = TimingStats()
        self.misses = MissClassifier(round(cfg.daemon.reply_deadline_periods * period_ns),
                                     cfg.daemon.max_consecutive_misses)
        self.stall = StallTracker(self.limits)
        # what status, the summary and the runner read (report.py, runner.py)
        self.latency, self.compute, self.period = self.stats.latency, self.stats.compute, self.stats.period
        self.stalls: Stalls = self.stall.stalls

    # ------------------------------------------------------------ read off the parts
    @property
    def deadline_misses(self) -> int:
        return self.misses.total

    @property
    def misses_by_kind(self) -> dict[str, int]:
        return self.misses.counts()

    @property
    def consecutive(self) -> int:
        return self.misses.consecutive

    @property
    def in_a_run_of_misses(self) -> bool:
        return self.misses.in_a_run

    @property
    def seq_gaps(self) -> int:
        return self.stats.seq_gaps

    @property
    def max_gap_ns(self) -> int:
        return self.stats.max_gap_ns

    @property
    def recovering(self) -> bool:
        return self.stall.recovering

    def new_run(self) -> None:
        self.misses.end_run()
        self.stall.new_run()

    def wake_after_ns(self, running: bool = True) -> int:
        return self.stall.wake_after_ns(running)

    # ------------------------------------------------------------ inputs
    def _missed(self, out: list[Miss], miss: Miss | None, now_ns: int) -> tuple[Fault | None, StallReport | None]:
        """A miss counted (None: none, or counted already): max_consecutive_misses in a row
        begin a stall on the way back (the tracker says, or FAULT)."""
        if miss is None:
            return None, None
        out.append(miss)
        if not self.misses.in_a_run:
            return None, None
        return self.stall.run_of_misses(self.misses.consecutive, now_ns)

    def on_sample(self, m: wire.StateMsg, rx_ns: int, gap: int, interval_ns: int | None, running: bool,
                  answered_before: bool) -> Verdict:
        """A state admitted while RUNNING (or not: only the applied seq is remembered).
        ``answered_before``: this run already replied to a state, so this one reports on it."""
        verdict = self._running_sample(m, rx_ns, gap, interval_ns, answered_before) if running else NONE
        self.stats.seen(m)
        return verdict

    def _running_sample(self, m: wire.StateMsg, rx_ns: int, gap: int, interval_ns: int | None,
                        answered_before: bool) -> Verdict:
        # in this order; a fault ends the checks (the daemon is no longer RUNNING)
        misses: list[Miss] = []
        fault = stall = None
        if gap:
            self.stats.seq_gaps += gap
            fault, stall = self._missed(misses, self.misses.gap(m.seq, gap), rx_ns)
            if fault:
                return _verdict(misses, fault, stall)
        if interval_ns is not None:
            self.stats.interval(interval_ns)
            fault, resumed = self.stall.resumed(rx_ns, interval_ns)
            if fault:
                return _verdict(misses, fault)
            stall = resumed or stall
        watchdog = bool(m.flags & wire.FLAG_WATCHDOG)
        if self.stall.recovering:
            fault, note = self.stall.recovery(rx_ns, watchdog, self.misses.reply_landed(m), check=not stall)
            if note is not None and fault is None:     # recovered
                self.misses.end_run()
            stall = stall or note
            if fault:
                return _verdict(misses, fault, stall)
        if answered_before:
            fault, late = self._missed(misses, self.misses.reply_fared(m), rx_ns)
            stall = stall or late
            self.stats.reply_latency(m)
            if fault is None and watchdog and not self.stall.recovering:
                fault, zeroed = self.stall.watchdog_while_sampling(rx_ns)
                stall = stall or zeroed
        return _verdict(misses, fault, stall)

    def on_reply(self, seq: int, rx_ns: int, done_ns: int, running: bool) -> Verdict:
        """The reply to `seq` left at done_ns."""
        self.stats.compute.add_ns(done_ns - rx_ns)
        misses: list[Miss] = []
        fault, stall = self._missed(misses, self.misses.replied(seq, done_ns - rx_ns, running), done_ns)
        return _verdict(misses, fault, stall)

    def stale(self, now_ns: int, last_rx_ns: int, running: bool) -> Verdict:
        """Between samples: no sample for stale_after_periods. While RUNNING that begins a
        stall (once), and is FAULT stale_input only past ride_through_s. While ARMED (no
        torque yet) a gap is FAULT stale_input only past ride_through_s (the link is lost);
        a shorter one restarts the stillness window (DaemonCore), as a stall is no fault."""
        fault, begin = self.stall.quiet(now_ns, last_rx_ns, running)
        if fault is not None and running:
            self.stats.quiet(now_ns - last_rx_ns)
        return _verdict([], fault, begin)


def _verdict(misses: list[Miss], fault: Fault | None, stall: StallReport | None = None) -> Verdict:
    return Verdict(misses, fault, stall) if misses or fault or stall else NONE
