"""Modes and the condition of ARMED → RUNNING."""

from __future__ import annotations

from omni_hil.daemon.supervisor import Mode, StillnessGate, Supervisor


def test_the_gate_opens_only_on_a_full_window_of_still_readings():
    g = StillnessGate(samples=4, max_counts=1)
    assert [g.push((10, 20, 30)) for _ in range(3)] == [False, False, False]   # not yet a full window
    assert g.push((11, 20, 29))                   # moved 1 count: still
    assert not g.push((10, 23, 30))               # joint 2 moved 3 counts within the window
    for _ in range(2):
        assert not g.push((10, 23, 30))           # the older readings are still in the window
    assert g.push((10, 23, 30))                   # they have left it
    g.clear()
    assert g.filled == 0 and not g.push((10, 23, 30))


def test_a_zero_window_starts_at_the_first_sample():
    g = StillnessGate(samples=0, max_counts=1)
    assert g.push((0, 0, 0)) and g.push((500, -500, 9000)) and g.filled == 0


def test_start_is_only_from_armed_and_says_why():
    s = Supervisor()
    assert s.start(1) is None and s.mode is Mode.IDLE
    r = s.enable(2, link_up=True)
    assert (r.ok, r.message) == (True, "ARMED") and s.armed_ns == 2 and r.event.new is Mode.ARMED
    e = s.start(3)
    assert s.mode is Mode.RUNNING and e.reason == "arm still" and s.events[-1] == e


def test_each_call_returns_the_transition_it_made():
    s = Supervisor()
    assert s.fault(1, "x") is None                      # nothing to fault from IDLE
    assert s.enable(2, link_up=False).event is None
    s.enable(3, link_up=True)
    assert s.enable(4, link_up=True).event is None      # already ARMED
    e = s.fault(5, "stale_input")
    assert (e.old, e.new, e.reason) == (Mode.ARMED, Mode.FAULT, "stale_input")
    assert s.disable(6).event is None and s.reset(7).event.new is Mode.IDLE
