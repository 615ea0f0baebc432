"""The deadline monitor's parts on their own: the stall tracker's states, the miss
classifier's once-per-cycle rule, the timing statistics, and the typed names (faults,
miss kinds, stall notes, decisions) that must read exactly as the strings they replaced."""

from __future__ import annotations

import json
import pickle

import orjson
import pytest

from omni_hil.control.faults import DeviceFault, Fault
from omni_hil.daemon.core import Decision, DecisionKind
from omni_hil.daemon.deadlines import TimingStats
from omni_hil.daemon.misses import Miss, MissClassifier, MissKind
from omni_hil.daemon.stalls import StallLimits, StallNote, StallReport, StallState, StallTracker
from omni_hil.daemon.supervisor import Event, Mode
from omni_hil.protocol import wire

MS = 1_000_000
# default.yaml's: 10 ms period, 15 ms stale, 30 ms watchdog, 250 ms ride-through
LIMITS = StallLimits(stale_ns=15 * MS, stall_ns=15 * MS, ride_through_ns=250 * MS, watchdog_ns=30 * MS,
                     period_ns=10 * MS, max_stalls=2, window_ns=60_000 * MS)


def state(seq=1, applied=0, latency_ns=200_000, flags=0) -> wire.StateMsg:
    return wire.StateMsg(seq, seq * 10 * MS, (0, 0, 0), 0, flags, 0, applied, latency_ns, 0, 0)


# ------------------------------------------------------------------ names
@pytest.mark.parametrize("value", [Fault.STALE_INPUT, MissKind.AFTER_NEXT_TICK, StallNote.NOT_RECOVERED,
                                   DecisionKind.MODE, DeviceFault(0x12)])
def test_typed_names_read_as_their_strings_everywhere(value):
    name = value.value if hasattr(value, "value") else "device_fault_0x12"
    assert str(value) == f"{value}" == "%s" % value == name and value == name and hash(value) == hash(name)
    assert json.dumps({"r": value}) == json.dumps({"r": name})
    assert orjson.dumps({"r": value}) == orjson.dumps({"r": name})
    assert pickle.loads(pickle.dumps(value)) == name


def test_a_device_fault_keeps_its_bits_through_the_recorder_pipe():
    f = pickle.loads(pickle.dumps(DeviceFault(wire.FAULT_MAX_FORCE | wire.FAULT_COMM)))
    assert isinstance(f, DeviceFault) and f.bits == wire.FAULT_MAX_FORCE | wire.FAULT_COMM
    assert f == f"device_fault_0x{f.bits:x}"


def test_decision_texts_are_the_recorded_ones():
    assert Decision.rejected("old_seq").text() == "reject:old_seq"
    assert Decision.missed(Miss(7, MissKind.GAP, "2 samples missing before seq 7")).text() == \
        "miss:gap:seq 7: 2 samples missing before seq 7"
    assert Decision.stalled(StallReport(StallNote.RIDDEN, "40.0 ms without samples")).text() == \
        "stall:ridden:40.0 ms without samples"
    fault = Decision.moved(Event(0, Mode.RUNNING, Mode.FAULT, Fault.STALL_NOT_RECOVERED))
    assert fault.text() == "mode:RUNNING->FAULT:stall_not_recovered" and fault.new_mode is Mode.FAULT
    assert Decision.moved(Event(0, Mode.IDLE, Mode.ARMED, "")).text() == "mode:IDLE->ARMED"
    assert Decision.rejected("length").new_mode is None


# ------------------------------------------------------------------ misses
def test_a_cycle_is_counted_once_under_the_kind_that_saw_it_first():
    c = MissClassifier(deadline_ns=5 * MS, max_consecutive=3)
    assert c.replied(4, compute_ns=6 * MS, running=True).kind is MissKind.COMPUTE
    assert c.reply_fared(state(5, applied=3)) is None          # seq 4 again: counted already
    assert c.counts() == {"gap": 0, "after_next_tick": 0, "reply_latency": 0, "compute": 1}
    assert c.total == 1 and c.consecutive == 1 and not c.in_a_run
    assert not c.reply_landed(state(5, applied=4))              # it applied 4, but 4 left late


def test_an_on_time_reply_ends_the_run_and_landed_needs_no_watchdog():
    c = MissClassifier(deadline_ns=5 * MS, max_consecutive=2)
    c.replied(1, 100_000, True)
    assert c.reply_fared(state(2, applied=0)).kind is MissKind.AFTER_NEXT_TICK
    c.replied(2, 100_000, True)
    assert c.reply_fared(state(3, applied=2, latency_ns=6 * MS)).kind is MissKind.REPLY_LATENCY
    assert c.in_a_run
    c.replied(3, 100_000, True)
    assert c.reply_fared(state(4, applied=3)) is None and c.consecutive == 0
    assert c.reply_landed(state(4, applied=3)) and not c.reply_landed(state(4, applied=3, flags=wire.FLAG_WATCHDOG))
    assert c.replied(9, 6 * MS, running=False) is None and c.total == 2    # not RUNNING: not a miss


# ------------------------------------------------------------------ stalls
def test_a_stall_the_timer_saw_is_ridden_and_recovered():
    t = StallTracker(LIMITS)
    assert t.quiet(1_014 * MS, 1_000 * MS, running=True) == (None, None)        # not stale yet
    fault, note = t.quiet(1_020 * MS, 1_000 * MS, running=True)
    assert fault is None and note.note is StallNote.BEGIN and t.phase.state is StallState.STALLED
    assert t.quiet(1_030 * MS, 1_000 * MS, running=True) == (None, None)        # known already
    assert t.wake_after_ns(True) == LIMITS.ride_through_ns + 1
    fault, note = t.resumed(1_040 * MS, 40 * MS)
    assert note == StallReport(StallNote.RIDDEN, "40.0 ms without samples") and t.recovering
    assert t.phase == (StallState.RECOVERING, 0, 1_000 * MS, False) and t.wake_after_ns(True) == 15 * MS + 1
    assert t.recovery(1_050 * MS, watchdog=False, landed=False) == (None, None)
    fault, note = t.recovery(1_060 * MS, watchdog=False, landed=True)
    assert note == StallReport(StallNote.RECOVERED, "60.0 ms after the stall began") and fault is None
    assert t.phase.state is StallState.NONE and t.stalls.summary() == \
        {"count": 1, "max_ms": 40.0, "total_ms": 40.0, "watchdog_zeroed": 0}


def test_a_stall_within_a_recovery_keeps_the_first_start_and_the_zeroing():
    t = StallTracker(LIMITS)
    t.resumed(1_040 * MS, 40 * MS)
    t.recovery(1_050 * MS, watchdog=True, landed=False)          # the device zeroed: once a stall
    assert t.phase.zeroed and t.stalls.watchdog_zeroed == 1
    t.quiet(1_070 * MS, 1_050 * MS, running=True)
    assert t.phase.state is StallState.STALLED_RECOVERING and t.recovering
    t.resumed(1_100 * MS, 50 * MS)
    assert t.phase == (StallState.RECOVERING, 0, 1_000 * MS, True) and t.stalls.count == 2
    assert t.recovery(1_110 * MS, watchdog=True, landed=False) == (None, None)    # counted already
    _, note = t.recovery(1_120 * MS, watchdog=False, landed=True)
    assert note.detail == "120.0 ms after the stall began; the device's watchdog had zeroed the torque"


def test_no_recovery_within_the_ride_through_and_too_many_zeroed_stalls_fault():
    t = StallTracker(LIMITS)
    t.resumed(1_040 * MS, 40 * MS)
    fault, note = t.recovery(1_251 * MS, watchdog=False, landed=False)
    assert fault is Fault.STALL_NOT_RECOVERED and note.note is StallNote.NOT_RECOVERED
    t = StallTracker(LIMITS)
    for k in range(LIMITS.max_stalls + 1):
        fault, note = t.watchdog_while_sampling((1_000 + 100 * k) * MS)
        assert note.note is StallNote.RIDDEN and fault is (Fault.STALLS if k == LIMITS.max_stalls else None)
        t.recovery((1_010 + 100 * k) * MS, watchdog=False, landed=True)


def test_runs_of_misses_and_long_gaps():
    t = StallTracker(LIMITS)
    assert t.resumed(1_000 * MS, 251 * MS) == (Fault.STALE_INPUT, None)
    assert t.resumed(1_000 * MS, 15 * MS) == (None, None)
    fault, note = t.run_of_misses(3, 1_000 * MS)
    assert fault is None and t.phase.start_ns == 970 * MS and "3 replies in a row" in note.detail
    assert t.run_of_misses(3, 1_010 * MS) == (None, None)        # the burst after a stall: expected
    assert t.quiet(1_300 * MS, 1_000 * MS, running=False) == (Fault.STALE_INPUT, None)
    assert t.quiet(1_100 * MS, 1_000 * MS, running=False) == (None, None)    # ARMED: no stall


def test_with_the_ride_through_off_runs_and_the_watchdog_fault():
    t = StallTracker(LIMITS._replace(ride_through_ns=LIMITS.stale_ns))
    assert not t.limits.ride_through_on
    assert t.run_of_misses(3, 1_000 * MS) == (Fault.DEADLINE_MISSES, None)
    assert t.watchdog_while_sampling(1_000 * MS) == (Fault.DEVICE_WATCHDOG, None)
    assert t.phase.state is StallState.NONE


# ------------------------------------------------------------------ statistics
def test_the_device_latency_counts_each_command_once():
    s = TimingStats()
    for applied in (1, 1, 2):
        s.reply_latency(state(applied + 1, applied=applied))
        s.seen(state(applied + 1, applied=applied))
    s.interval(12 * MS)
    s.quiet(40 * MS)
    assert s.latency.count == 2 and s.max_gap_ns == 40 * MS and s.period.count == 1
