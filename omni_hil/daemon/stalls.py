"""Stalls: when a gap in the samples, a run of late replies or the device's watchdog is a
stall ridden through, when the device has recovered from it, and when stalls mean FAULT.

Samples that stop for longer than the stale threshold (or the device's watchdog, if
shorter) and resume within ``ride_through_s`` are a stall: counted (number, length), and
ridden through; so are a run of ``max_consecutive_misses`` and the device's WATCHDOG while
samples keep coming (a stall on the way back: our replies did not reach it in time). With
the ride-through off (``ride_through_s`` not above the stale threshold) those two are FAULT,
deadline_misses and device_watchdog, as they were before the ride-through. Until the
device shows that it applies our replies again (a state whose applied command is our
previous reply and without WATCHDOG: "recovered"), its WATCHDOG and the misses of the
burst that follows a stall are expected: counted, not faults. No sample for longer than
``ride_through_s``, no recovery within it, or more than ``max_stalls`` stalls the
device's watchdog zeroed within ``stall_window_s``, is FAULT. Told the times; reads no clock.

The tracker's state (``StallState``, with its times in ``Phase``):

  NONE                samples come, the device applies our replies
  STALLED             the stale timer saw samples stop; the stall counts when they resume
  RECOVERING          a stall counted: until the device applies our reply again
  STALLED_RECOVERING  the timer saw samples stop again while RECOVERING: the same
                      disturbance going on, whose recovery stays due from the first start
"""

from __future__ import annotations

from enum import Enum
from typing import NamedTuple

from omni_hil.config import OmniConfig
from omni_hil.control.faults import Fault
from omni_hil.types import Named


class StallNote(Named):
    BEGIN = "begin"                   # the timer saw samples stop
    RIDDEN = "ridden"                 # a stall counted, ridden through
    RECOVERED = "recovered"           # the device applies our replies again
    NOT_RECOVERED = "not_recovered"   # ... not within the ride-through: FAULT


class StallReport(NamedTuple):
    note: StallNote
    detail: str                       # how long, and what happened


class Stalls:
    """The stalls ridden through: how many, how long, and how many the device zeroed."""

    def __init__(self) -> None:
        self.count = 0
        self.max_ns = 0
        self.total_ns = 0
        self.watchdog_zeroed = 0        # stalls during which the device's watchdog zeroed the torque
        self.starts_ns: list[int] = []  # of those, within the window

    def add(self, length_ns: int) -> None:
        self.count += 1
        self.max_ns = max(self.max_ns, length_ns)
        self.total_ns += length_ns

    def summary(self) -> dict:
        return {"count": self.count, "max_ms": self.max_ns / 1e6, "total_ms": self.total_ns / 1e6,
                "watchdog_zeroed": self.watchdog_zeroed}


class StallLimits(NamedTuple):
    stale_ns: int            # no sample this long: the timer sees a stall begin
    stall_ns: int            # a gap past this is a stall: the stale rule or the device's watchdog, if shorter
    ride_through_ns: int     # not above stale_ns (a lock-step config's 10 s, say): no ride-through
    watchdog_ns: int         # the device's: it zeroes our torque past this
    period_ns: int
    max_stalls: int          # zeroed by the device within window_ns, before FAULT stalls
    window_ns: int

    @classmethod
    def from_config(cls, cfg: OmniConfig) -> "StallLimits":
        d, period_ns = cfg.daemon, cfg.loop.period_ns
        stale_ns = round(d.stale_after_periods * period_ns)
        return cls(stale_ns, min(stale_ns, cfg.watchdog_ns), max(round(d.ride_through_s * 1e9), stale_ns),
                   cfg.watchdog_ns, period_ns, d.max_stalls, round(d.stall_window_s * 1e9))

    @property
    def ride_through_on(self) -> bool:
        return self.ride_through_ns > self.stale_ns


class StallState(Enum):
    NONE = "none"
    STALLED = "stalled"
    RECOVERING = "recovering"
    STALLED_RECOVERING = "stalled_recovering"


_RECOVERING = (StallState.RECOVERING, StallState.STALLED_RECOVERING)
_TIMER_SAW = (StallState.STALLED, StallState.STALLED_RECOVERING)


class Phase(NamedTuple):
    state: StallState = StallState.NONE
    quiet_since_ns: int = 0      # STALLED*: the last sample before the stall the timer saw begin
    start_ns: int = 0            # *RECOVERING: when the stall began (the first, for one within another)
    zeroed: bool = False         # *RECOVERING: the device's watchdog zeroed the torque meanwhile


class StallTracker:
    def __init__(self, limits: StallLimits):
        self.limits = limits
        self.stalls = Stalls()
        self.phase = Phase()

    @property
    def recovering(self) -> bool:
        return self.phase.state in _RECOVERING

    def new_run(self) -> None:
        self.phase = Phase()

    def wake_after_ns(self, running: bool) -> int:
        """How long after the last sample the timer must look again (stale, or the stall's
        end; ARMED: the ride-through's end, the only time a gap matters there)."""
        lim = self.limits
        if not running or self.phase.state in _TIMER_SAW:
            return lim.ride_through_ns + 1
        return lim.stale_ns + 1

    # ------------------------------------------------------------ the state's changes
    def _count(self, start_ns: int, length_ns: int, detail: str) -> StallReport:
        """Count a stall that began at start_ns; the recovery is due within the ride-through
        from there. A stall while still recovering from one is the same disturbance going
        on: counted, but the recovery stays due from the first one's start."""
        self.stalls.add(length_ns)
        p = self.phase
        self.phase = (Phase(StallState.RECOVERING, 0, p.start_ns, p.zeroed) if self.recovering
                      else Phase(StallState.RECOVERING, 0, start_ns, False))
        return StallReport(StallNote.RIDDEN, detail)

    def _timer_saw(self, last_rx_ns: int) -> None:
        state = StallState.STALLED_RECOVERING if self.recovering else StallState.STALLED
        self.phase = self.phase._replace(state=state, quiet_since_ns=last_rx_ns)

    def _recovered(self) -> None:
        p = self.phase
        self.phase = Phase(StallState.STALLED, p.quiet_since_ns) if p.state in _TIMER_SAW else Phase()

    # ------------------------------------------------------------ what is seen
    def quiet(self, now_ns: int, last_rx_ns: int, running: bool) -> tuple[Fault | None, StallReport | None]:
        """The timer, between samples: no sample for the stale threshold begins a stall (once,
        while RUNNING); FAULT stale_input past the ride-through."""
        lim, quiet = self.limits, now_ns - last_rx_ns
        if quiet <= lim.stale_ns:
            return None, None
        if quiet > lim.ride_through_ns:
            return Fault.STALE_INPUT, None
        if not running or (self.phase.state in _TIMER_SAW and self.phase.quiet_since_ns == last_rx_ns):
            return None, None               # ARMED: no stall; or this stall is known already
        self._timer_saw(last_rx_ns)
        return None, StallReport(StallNote.BEGIN, f"no sample for {quiet / 1e6:.1f} ms: riding through "
                                                  f"up to {lim.ride_through_ns / 1e6:.0f} ms")

    def resumed(self, rx_ns: int, interval_ns: int) -> tuple[Fault | None, StallReport | None]:
        """A sample interval_ns after the last: a stall ridden through, or FAULT stale_input
        past the ride-through."""
        lim = self.limits
        if interval_ns <= lim.stall_ns:
            return None, None
        if interval_ns > lim.ride_through_ns:
            return Fault.STALE_INPUT, None
        return None, self._count(rx_ns - interval_ns, interval_ns, f"{interval_ns / 1e6:.1f} ms without samples")

    def run_of_misses(self, n: int, now_ns: int) -> tuple[Fault | None, StallReport | None]:
        """max_consecutive_misses in a row (n): a stall on the way back, unless they are the
        burst after a stall (recovering); with the ride-through off, FAULT deadline_misses."""
        if self.recovering:
            return None, None
        if not self.limits.ride_through_on:
            return Fault.DEADLINE_MISSES, None
        length = n * self.limits.period_ns
        return None, self._count(now_ns - length, length,
                                 f"{n} replies in a row reached the device late: a stall on the way back")

    def watchdog_while_sampling(self, rx_ns: int) -> tuple[Fault | None, StallReport | None]:
        """WATCHDOG while samples kept coming, not recovering: our replies stopped reaching
        the device in time (a stall on the way back: the daemon's put, the link, the device's
        intake) for at least its watchdog time. A stall like the others: ridden through
        until the device applies our replies again, within the ride-through."""
        if not self.limits.ride_through_on:
            return Fault.DEVICE_WATCHDOG, None
        length = self.limits.watchdog_ns
        note = self._count(rx_ns - length, length, f"the device's watchdog zeroed the torque while samples came: "
                                                   f"no reply of ours reached it fresh for {length / 1e6:.0f} ms or more")
        return (Fault.STALLS if self._device_zeroed() else None), note

    def recovery(self, rx_ns: int, watchdog: bool, landed: bool,
                 check: bool = True) -> tuple[Fault | None, StallReport | None]:
        """A sample while recovering: the device's WATCHDOG (once a stall) counts toward the
        limit; and unless this sample itself ended a stall (``check`` False), ``landed`` (the
        device applied our previous reply, fresh and in time) is recovered, and no recovery
        within the ride-through is FAULT stall_not_recovered."""
        if watchdog and not self.phase.zeroed and self._device_zeroed():
            return Fault.STALLS, None
        if not check:
            return None, None
        p, ride_ns = self.phase, self.limits.ride_through_ns
        if landed:
            self._recovered()
            return None, StallReport(StallNote.RECOVERED, f"{(rx_ns - p.start_ns) / 1e6:.1f} ms after the stall began"
                                     + ("; the device's watchdog had zeroed the torque" if p.zeroed else ""))
        if rx_ns - p.start_ns > ride_ns:
            return Fault.STALL_NOT_RECOVERED, StallReport(
                StallNote.NOT_RECOVERED, f"the device applies no reply of ours {ride_ns / 1e6:.0f} ms after the stall began")
        return None, None

    def _device_zeroed(self) -> bool:
        """The device's watchdog zeroed the torque in this stall (the arm fell): counted, and
        True when that makes more than max_stalls such stalls within stall_window_s. Stalls
        the device rode out with our torque held do not count toward the limit: the arm
        stayed under control."""
        st, start = self.stalls, self.phase.start_ns
        self.phase = self.phase._replace(zeroed=True)
        st.watchdog_zeroed += 1
        st.starts_ns = [t for t in st.starts_ns if start - t <= self.limits.window_ns] + [start]
        return len(st.starts_ns) > self.limits.max_stalls
