"""Every decision of the daemon, in process: the runner on the in-memory transport
(omni_hil.daemon.memory_port) with a clock the test sets, scripted state payloads, no sleeps,
no Zenoh. The real-process tests (test_daemon.py, test_faults.py) keep what only
processes show: signals, kill -9, SIGSTOP, Zenoh, routers, systemd."""

from __future__ import annotations

import json

import pytest

from omni_hil.control import safety
from omni_hil.protocol import wire
from omni_hil.daemon.runner import Daemon
from omni_hil.daemon.memory_port import MemoryPort
from omni_hil.daemon.profile import CYCLE_STAGES, MAIN_STAGES, instrument

MS = 1_000_000
STILL = (0, -620, -1194)          # the paper's θ(0) in counts


class Rig:
    """A daemon on a MemoryPort, a clock in the test's hand, and a scripted device."""

    def __init__(self, cfg, port: MemoryPort | None = None, profile: bool = False):
        self.cfg = cfg
        self.now = 1_000 * MS
        self.period = cfg.loop.period_ns
        self.d = Daemon(cfg, clock=lambda: self.now)
        if profile:
            self.d.profile = instrument(self.d)
        self.port = port or MemoryPort()
        self.d.attach(self.port, prepare=lambda: None)
        self.codec = wire.Codec.from_config(cfg)
        self.seq = -1
        self.answered = wire.NO_SEQ

    def state(self, counts=STILL, *, seq=None, t_ns=None, flags=0, faults=0, applied=None, latency_ns=200_000,
              after_ns=None) -> wire.CommandMsg | None:
        """The next state (one period later unless said), received now + after_ns; returns
        the command it got, or None if it got none."""
        self.seq = self.seq + 1 if seq is None else seq
        self.now += self.period if after_ns is None else after_ns
        t = self.seq * self.period if t_ns is None else t_ns
        ap = self.answered if applied is None else applied
        m = wire.StateMsg(self.seq, t, counts, 0, flags, faults, ap, latency_ns if ap != wire.NO_SEQ else -1, 0, 0)
        n = len(self.port.commands)
        self.port.state(self.codec.encode_state(m), self.now)
        if len(self.port.commands) == n:
            return None
        c = self.codec.decode_command(self.port.commands[-1])
        self.answered = c.answers_seq
        return c

    def ctl(self, cmd: str) -> dict:
        replies = self.port.request(cmd)
        self.d.serve_ctl(self.now)
        return replies[0]

    def timer(self, after_ns: int) -> None:
        self.now += after_ns
        self.d.on_timer(self.now)

    @property
    def mode(self) -> str:
        return self.d.core.modes.mode.value

    def running(self) -> wire.CommandMsg:
        """Link up, enable, a still window: RUNNING, and the first command."""
        self.state()
        assert self.ctl("enable")["ok"]
        for _ in range(self.d.core.modes.still.samples + 1):
            c = self.state()
            if self.mode == "RUNNING":
                return c
        raise AssertionError(f"not RUNNING: {self.mode}")

    def transitions(self) -> list[tuple[str, str, str]]:
        return [(e.old.value, e.new.value, e.reason) for e in self.d.core.modes.events]


@pytest.fixture
def rig(cfg):
    return Rig(cfg)


# ------------------------------------------------------------------ modes and the gate
def test_enable_is_refused_without_a_link_and_nothing_moves_before_it(rig):
    assert not rig.ctl("enable")["ok"]
    c = rig.state()
    assert c is not None and not c.enable and c.torque_nm == (0.0, 0.0, 0.0) and rig.mode == "IDLE"


def test_the_run_starts_only_after_a_still_window_and_then_sends_enabled_torque(rig):
    rig.state()
    assert rig.ctl("enable")["message"] == "ARMED"
    window = rig.d.core.modes.still.samples
    for _ in range(window - 1):
        assert not rig.state().enable and rig.mode == "ARMED"
    c = rig.state()
    assert rig.mode == "RUNNING" and c.enable
    assert rig.transitions()[-1] == ("ARMED", "RUNNING", "arm still")
    assert rig.d.core.modes.run_index == 0 and rig.d.status(rig.now)["cycles_this_run"] == 1


def test_a_moving_arm_stays_armed_and_disarms_at_the_timeout(rig, cfg):
    rig.state()
    rig.ctl("enable")
    step = round(3 * cfg.daemon.start_at_rest_motion_rad / rig.d.core.control.rad_per_count)
    n = round(cfg.daemon.start_at_rest_timeout_s * cfg.loop.rate_hz)
    for k in range(n):
        rig.state((0, -620 + (k % 2) * step, -1194))
        assert rig.mode == "ARMED", k
        assert 0 <= rig.d.status(rig.now)["arming"]["disarms_in_s"] <= cfg.daemon.start_at_rest_timeout_s
    rig.state()
    assert rig.mode == "IDLE" and rig.transitions()[-1][2].startswith("arm not still within")
    assert not any(rig.codec.decode_command(c).enable for c in rig.port.commands)   # never started


def test_disable_reset_and_enable_in_fault(rig):
    rig.running()
    assert rig.ctl("disable")["ok"] and rig.mode == "IDLE"
    rig.running()
    rig.state(faults=wire.FAULT_COMM)
    assert rig.mode == "FAULT"
    r = rig.ctl("enable")
    assert not r["ok"] and "reset first" in r["message"]
    assert rig.ctl("reset")["ok"] and rig.mode == "IDLE"
    c = rig.running()
    assert c.enable and rig.d.core.modes.run_index == 2
    # the new run starts from zero torque, within the slew limit: no step
    dt = rig.period * 1e-9
    assert all(abs(t) <= s * dt + 1e-12 for t, s in zip(c.torque_nm, rig.cfg.safety.slew_limit_nm_per_s))


def test_unknown_ctl_requests_are_refused_with_the_status(rig):
    replies = rig.port.request("launch")
    rig.port._requests[-1] = (b"{not json", rig.port._requests[-1][1])
    rig.d.serve_ctl(rig.now)
    assert replies[0]["ok"] is False and "unknown request" in replies[0]["message"]


# ------------------------------------------------------------------ deadlines
def test_a_sequence_gap_is_a_miss_of_its_kind(rig):
    rig.running()
    rig.state(seq=rig.seq + 3, after_ns=3 * rig.period)     # two samples never came (within stale: 1.5 periods? no)
    by_kind = rig.d.core.timing.misses_by_kind
    assert rig.d.core.timing.seq_gaps == 2 and by_kind["gap"] == 1


def test_a_reply_after_the_next_tick_and_a_late_reply_are_misses(rig):
    rig.running()
    rig.state(applied=rig.answered - 1)                     # the device applied an older command
    assert rig.d.core.timing.misses_by_kind["after_next_tick"] == 1
    late = round(rig.cfg.daemon.reply_deadline_periods * rig.period) + 1
    rig.state(latency_ns=late)
    assert rig.d.core.timing.misses_by_kind["reply_latency"] == 1
    rig.state()                                             # a good one: the run of misses ends
    assert rig.d.core.timing.consecutive == 0 and rig.mode == "RUNNING"


def test_max_consecutive_misses_begin_a_stall_on_the_way_back(rig, cfg):
    """A run of late replies: the device applied older commands (within its watchdog):
    a stall on the way back, ridden through, recovered when our reply lands in time again."""
    rig.running()
    for _ in range(cfg.daemon.max_consecutive_misses):
        rig.state(applied=rig.answered - 1)
    assert rig.mode == "RUNNING"
    assert rig.d.deadline_misses == cfg.daemon.max_consecutive_misses
    st = rig.d.status(rig.now)
    assert st["stalls"]["count"] == 1 and st["recovering"] and st["stalls"]["watchdog_zeroed"] == 0
    rig.state(applied=rig.answered - 1)        # still late: expected while recovering, no second stall
    rig.state()
    assert rig.mode == "RUNNING" and not rig.d.status(rig.now)["recovering"]
    assert rig.d.core.timing.stalls.count == 1


def test_replies_that_always_leave_late_never_recover_and_fault(cfg_with):
    """Every reply leaves past the deadline (compute), though the device applies each: the
    stall they begin never recovers (no reply on time), so it is FAULT stall_not_recovered,
    not an endless count of stalls."""
    cfg = cfg_with(daemon__max_consecutive_misses=1)
    r, slow_ns = _slow_rig(cfg)
    r.running()
    for _ in range(round(cfg.daemon.ride_through_s * cfg.loop.rate_hz) + 3):
        r.state(after_ns=r.period - slow_ns)     # one period between states: no gap, only late replies
        if r.mode == "FAULT":
            break
    assert r.mode == "FAULT" and r.d.core.modes.fault_reason == "stall_not_recovered"
    assert r.d.core.timing.stalls.count == 1


def test_late_replies_that_never_end_fault_within_the_ride_through(rig, cfg):
    rig.running()
    for _ in range(round(cfg.daemon.ride_through_s * cfg.loop.rate_hz) + 2):
        rig.state(applied=rig.answered - 1)
    assert rig.mode == "FAULT" and rig.d.core.modes.fault_reason == "stall_not_recovered"


def test_with_the_ride_through_off_misses_and_the_watchdog_fault_at_once(cfg_with):
    """ride_through_s not above the stale rule: the rules from before the ride-through."""
    cfg = cfg_with(daemon__ride_through_s=0.001)      # under the 15 ms stale rule: off
    a = Rig(cfg)
    a.running()
    for _ in range(cfg.daemon.max_consecutive_misses):
        a.state(applied=a.answered - 1)
    assert a.mode == "FAULT" and a.d.core.modes.fault_reason == "deadline_misses"
    b = Rig(cfg)
    b.running()
    b.state(flags=wire.FLAG_WATCHDOG)
    assert b.mode == "FAULT" and b.d.core.modes.fault_reason == "device_watchdog"


def _slow_rig(cfg) -> tuple[Rig, int]:
    """A Rig whose every command put takes just past the reply deadline; and that time."""
    slow_ns = round(cfg.daemon.reply_deadline_periods * cfg.loop.period_ns) + 1

    class SlowPort(MemoryPort):
        def put_command(self, data):
            super().put_command(data)
            r.now += slow_ns               # the put took that long

    r = Rig(cfg, SlowPort())
    return r, slow_ns


def test_compute_time_is_measured_around_the_put(cfg):
    r, _ = _slow_rig(cfg)
    r.running()
    r.state()
    assert r.d.core.timing.misses_by_kind["compute"] >= 1


def test_a_link_lost_while_armed_faults_and_an_idle_daemon_never_does(cfg):
    ride = round(cfg.daemon.ride_through_s * 1e9)
    r = Rig(cfg)
    r.state()
    r.timer(10 * ride)
    assert r.mode == "IDLE"
    r.state()
    r.ctl("enable")
    assert r.d.core.wake_ns() == r.d.core.gate.last_rx_ns + ride + 1   # no busy timer while ARMED
    r.timer(ride)
    assert r.mode == "ARMED"
    r.timer(2 * MS)
    assert r.mode == "FAULT" and r.d.core.modes.fault_reason == "stale_input"


def test_a_stall_while_armed_is_no_fault_and_restarts_the_stillness_window(cfg):
    """An OS hiccup between enable and the start (no torque yet): not a fault, but the arm
    was not watched meanwhile, so it must be still for a whole window of samples after it."""
    r = Rig(cfg)
    r.state()
    assert r.ctl("enable")["ok"]
    window = r.d.core.modes.still.samples
    for _ in range(window - 2):
        r.state()
    stale = round(cfg.daemon.stale_after_periods * cfg.loop.period_ns)
    r.timer(stale + 1)
    r.state(seq=r.seq + 5, after_ns=5 * r.period)      # resumes 50 ms later, four samples lost
    assert r.mode == "ARMED"
    for _ in range(window - 2):
        r.state()
    assert r.mode == "ARMED"                            # without the gap it would have started by now
    for _ in range(3):
        r.state()
    assert r.mode == "RUNNING" and r.transitions()[-1] == ("ARMED", "RUNNING", "arm still")


# ------------------------------------------------------------------ input
def test_malformed_states_are_rejected_by_reason_and_never_answered(rig):
    rig.running()
    n = len(rig.port.commands)
    good = rig.codec.encode_state(wire.StateMsg(rig.seq + 1, 0, STILL, 0, 0, 0, 0, 0, 0, 0))
    for bad in (good[:-1], b"XMNI" + good[4:], good[:56] + b"\x10\0\0\0" + good[60:]):
        rig.port.state(bad, rig.now)
    assert len(rig.port.commands) == n
    assert rig.d.core.rejected == {"length": 1, "magic": 1, "flags": 1} and rig.mode == "RUNNING"


def test_old_states_are_never_answered_and_too_many_fault(rig, cfg):
    rig.running()
    last = rig.seq
    n = len(rig.port.commands)
    for _ in range(cfg.daemon.max_out_of_order_samples):
        assert rig.state(seq=last, after_ns=0) is None
    assert rig.mode == "RUNNING" and len(rig.port.commands) == n
    rig.state(seq=last - 1, after_ns=0)
    assert rig.mode == "FAULT" and rig.d.core.modes.fault_reason == "out_of_order_samples"
    assert rig.d.core.rejected["old_seq"] == cfg.daemon.max_out_of_order_samples + 1


def test_outside_running_a_restarted_sequence_is_just_the_device(rig):
    rig.state(seq=500)
    assert rig.state(seq=0) is not None and rig.d.core.rejected == {}


def test_a_device_fault_bit_faults_armed_or_running_but_not_idle(rig):
    rig.state(faults=wire.FAULT_MAX_FORCE)
    assert rig.mode == "IDLE"
    rig.running()
    c = rig.state(faults=wire.FAULT_MAX_FORCE)
    assert rig.mode == "FAULT" and rig.d.core.modes.fault_reason == "device_fault_0x1"
    assert c == wire.CommandMsg(c.answers_seq, c.daemon_time_ns, (0.0, 0.0, 0.0), False)


def test_a_device_clock_jump_faults_in_the_step_with_zero_torque(rig):
    rig.running()
    for _ in range(20):
        rig.state()
    c = rig.state(t_ns=(rig.seq + 1) * rig.period + 10**10)     # the clock 10 s ahead
    assert rig.mode == "FAULT" and rig.d.core.modes.fault_reason == "device_time_jump"
    assert c.torque_nm == (0.0, 0.0, 0.0) and not c.enable
    assert all(not m.enable for m in (rig.state(), rig.state()))


# ------------------------------------------------------------------ recording policy, stop, status
@pytest.mark.parametrize("policy, fault", [("stop", "recording_failed"), ("continue", None)])
def test_recording_failure_policy(cfg_with, policy, fault):
    r = Rig(cfg_with(recording__on_write_error=policy))
    r.running()

    class Failed:
        error = "writing run.mcap stopped at 0 bytes: No space left on device"

        def cycle(self, *a):
            pass

        def event(self, *a):
            pass

    r.d.rec = Failed()
    r.state()
    assert r.d.core.modes.fault_reason == fault
    assert r.mode == ("FAULT" if fault else "RUNNING")


def test_stop_disables_and_status_is_strict_json_before_any_measurement(rig):
    st = rig.d.status(rig.now)
    text = json.dumps(__import__("omni_hil.control.metrics", fromlist=["json_safe"]).json_safe(st), allow_nan=False)
    assert json.loads(text)["latency_us"]["p50"] is None
    rig.running()
    rig.d.core.stop(rig.now)
    assert rig.mode == "IDLE" and rig.transitions()[-1][2] == "stop"
    assert rig.state().enable is False


def test_commands_only_leave_through_safety(rig):
    rig.running()
    with pytest.raises(TypeError):
        rig.codec.encode_command(1, 2, ((0.1, 0.1, 0.1), True))     # a bare tuple is refused
    assert all(rig.codec.decode_command(c).torque_nm == safety.ZERO.torque_nm or rig.codec.decode_command(c).enable
               for c in rig.port.commands)


def test_the_main_loop_serves_ctl_publishes_strict_status_and_stops_with_a_drain(rig, cfg):
    """serve() with the test's clock: the sleep advances it, and a state arrives on each wake."""
    rig.running()

    last = [rig.now]

    def sleep(s):          # the device goes on at its rate meanwhile
        end = rig.now + max(1, round(s * 1e9))
        while last[0] + rig.period <= end:
            rig.state(after_ns=last[0] + rig.period - rig.now)
            last[0] = rig.now
        rig.now = end

    replies = rig.port.request("status")
    rig.d.serve(duration_s=0.5, sleep=sleep)
    assert replies and replies[0]["status"]["mode"] == "RUNNING"
    assert len(rig.port.statuses) >= 0.5 * cfg.daemon.status_rate_hz
    assert all(s["mode"] in ("RUNNING", "IDLE") for s in rig.port.statuses)
    assert rig.mode == "IDLE" and rig.transitions()[-1] == ("RUNNING", "IDLE", "stop")
    last = rig.codec.decode_command(rig.port.commands[-1])
    assert not last.enable and last.torque_nm == (0.0, 0.0, 0.0)


def test_the_daemon_runs_on_a_real_device_config_without_an_emulator_section():
    from omni_hil.config import load_config
    from tests.support import CONFIGS

    real = load_config(CONFIGS / "real-omni.yaml")
    r = Rig(real)
    assert r.running().enable and real.emulator is None


# ------------------------------------------------------------------ stalls (ride-through)
def _stall(rig, stall_ns: int, watchdog_after: bool = True, burst: int = 0):
    """No sample for stall_ns; then (a stopped daemon's view) `burst` queued states at
    once, the device zeroing (WATCHDOG) until it applies a reply of ours again."""
    flags = wire.FLAG_WATCHDOG if watchdog_after else 0
    skipped = stall_ns // rig.period - 1 - burst
    rig.seq += max(0, skipped)
    cmds = [rig.state(after_ns=stall_ns, flags=flags)]
    for _ in range(burst):
        cmds.append(rig.state(after_ns=100_000, flags=flags, applied=rig.answered - 1))
    return cmds


@pytest.mark.parametrize("stall_ms", [30, 100])
def test_a_stall_within_the_ride_through_is_counted_and_ridden(cfg_with, stall_ms):
    # a slew limit low enough that the ramp from zero takes several cycles to see
    cfg = cfg_with(safety__slew_limit_nm_per_s=[5.0, 5.0, 5.0])
    rig = Rig(cfg)
    rig.running()
    away = (0, -820, -994)                # the arm held away from the reference: torques build up
    for _ in range(100):
        rig.state(away)
    before = rig.codec.decode_command(rig.port.commands[-1]).torque_nm
    step = [s * rig.period * 1e-9 for s in cfg.safety.slew_limit_nm_per_s]
    assert any(abs(t) > 2 * s for t, s in zip(before, step)), before
    rig.state = (lambda f: lambda counts=away, **kw: f(counts, **kw))(rig.state)
    cmds = _stall(rig, stall_ms * MS, burst=3)
    assert rig.mode == "RUNNING", rig.d.core.modes.fault_reason
    st = rig.d.status(rig.now)
    assert st["stalls"]["count"] == 1 and st["stalls"]["max_ms"] >= stall_ms - 0.5 and st["recovering"]
    assert st["stalls"]["watchdog_zeroed"] == 1
    # the device applied zero: the torque resumes from zero, each cycle within the slew limit
    dt = rig.period * 1e-9
    lim = [s * dt + 1e-12 for s in cfg.safety.slew_limit_nm_per_s]
    for c in cmds:
        assert all(abs(t) <= l for t, l in zip(c.torque_nm, lim)), (c.torque_nm, lim)
    rig.state()                          # the device applies our reply again: recovered
    assert not rig.d.status(rig.now)["recovering"] and rig.mode == "RUNNING"
    for _ in range(20):
        rig.state()
    assert rig.mode == "RUNNING"
    texts = [d for d in rig.d.core.modes.events]
    assert texts[-1].new.value == "RUNNING"


def test_a_stall_past_the_ride_through_faults_from_the_sample_and_from_the_timer(cfg):
    ride = round(cfg.daemon.ride_through_s * 1e9)
    a = Rig(cfg)
    a.running()
    _stall(a, ride + MS)
    assert a.mode == "FAULT" and a.d.core.modes.fault_reason == "stale_input"
    b = Rig(cfg)
    b.running()
    stale = round(cfg.daemon.stale_after_periods * cfg.loop.period_ns)
    b.timer(stale + 1)
    assert b.mode == "RUNNING" and b.d.core.wake_ns() == b.d.core.gate.last_rx_ns + ride + 1
    b.timer(ride - stale)
    assert b.mode == "FAULT" and b.d.core.modes.fault_reason == "stale_input"


def test_the_device_watchdog_while_samples_come_is_a_stall_on_the_way_back(rig, cfg):
    """WATCHDOG without a gap in the samples: our replies stopped reaching the device in
    time. A stall like the others: counted (zeroed by the device), ridden through, and
    recovered once the device applies our reply again."""
    rig.running()
    rig.state(flags=wire.FLAG_WATCHDOG, applied=rig.answered - 3)
    assert rig.mode == "RUNNING"
    st = rig.d.status(rig.now)
    assert st["stalls"]["count"] == 1 and st["stalls"]["watchdog_zeroed"] == 1 and st["recovering"]
    assert st["stalls"]["max_ms"] == pytest.approx(cfg.device.watchdog_periods * rig.period / 1e6)
    rig.state(flags=wire.FLAG_WATCHDOG)            # the device zeroes until our next reply lands
    rig.state()
    assert rig.mode == "RUNNING" and not rig.d.status(rig.now)["recovering"]
    assert rig.d.core.timing.stalls.count == 1     # one stall, not one per WATCHDOG state


def test_a_device_watchdog_that_never_clears_faults_within_the_ride_through(rig, cfg):
    rig.running()
    for _ in range(round(cfg.daemon.ride_through_s * cfg.loop.rate_hz) + 2):
        rig.state(flags=wire.FLAG_WATCHDOG)
    assert rig.mode == "FAULT" and rig.d.core.modes.fault_reason == "stall_not_recovered"


def test_too_many_stalls_in_the_window_fault(rig, cfg):
    rig.running()
    for k in range(cfg.daemon.max_stalls + 1):
        _stall(rig, 50 * MS)
        rig.state()
        if k < cfg.daemon.max_stalls:
            assert rig.mode == "RUNNING", k
    assert rig.mode == "FAULT" and rig.d.core.modes.fault_reason == "stalls"


def test_stalls_the_device_rode_out_with_our_torque_are_counted_not_limited(rig, cfg):
    """20 ms stalls (within the device's 30 ms watchdog: no WATCHDOG), twice the limit's
    number: all counted, none a fault; the limit is on stalls that dropped the arm."""
    rig.running()
    for _ in range(2 * cfg.daemon.max_stalls + 2):
        _stall(rig, 20 * MS, watchdog_after=False)
        rig.state()
    assert rig.mode == "RUNNING"
    st = rig.d.status(rig.now)["stalls"]
    assert st["count"] == 2 * cfg.daemon.max_stalls + 2 and st["watchdog_zeroed"] == 0


def test_a_device_that_never_takes_our_replies_again_faults(rig, cfg):
    rig.running()
    _stall(rig, 50 * MS)
    for _ in range(round(cfg.daemon.ride_through_s * cfg.loop.rate_hz) + 2):
        rig.state(flags=wire.FLAG_WATCHDOG)
        if rig.mode == "FAULT":
            break
    assert rig.d.core.modes.fault_reason == "stall_not_recovered"


def test_the_law_does_not_wind_up_on_a_gap(cfg):
    """Across a 100 ms gap ∫r advances by one period's worth, not the gap's."""
    from omni_hil.control.cycle import ControlStep, Sample

    step = ControlStep(cfg)
    p = cfg.loop.period_ns
    st, _, _ = step.step(None, Sample(0, 0, STILL))
    for k in range(1, 30):
        st, _, d = step.step(st, Sample(k, k * p, (0, -620 + k, -1194)))
    gap, _, dg = step.step(st, Sample(40, 40 * p, (0, -590, -1194)))
    assert dg.dt_s == pytest.approx(11 * p * 1e-9)             # the true gap, for the record
    inc = [a - b for a, b in zip(gap.law.int_r, st.law.int_r)]
    assert inc == pytest.approx([r * p * 1e-9 for r in dg.r], rel=1e-9)    # r × one period, not × the gap


# ------------------------------------------------------------------ --profile
def test_the_profile_times_each_stage_once_per_cycle_and_is_absent_without_it(cfg):
    plain = Rig(cfg)
    assert not {"_cycle", "serve", "attach", "status"} & set(vars(plain.d))     # the class's own methods
    assert "step" not in vars(plain.d.core.control) and "on_state" not in vars(plain.d.core)
    rig = Rig(cfg, profile=True)
    rig.running()
    for _ in range(20):
        rig.state()
    handled = rig.d.core.samples_handled
    p = rig.d.profile.stages
    for stage in ("receive", "decode", "core", "encode", "journal", "cycle"):
        assert p[stage].count == handled, stage
    assert p["put"].count == len(rig.port.commands) == handled
    assert p["step"].count == rig.d.core.modes.running_cycles == 21
    assert p["deadlines"].count == 2 * handled
    ticks = iter(range(1000))

    def sleep(s: float) -> None:     # the main thread's sleeps, on the test's clock
        next(ticks)
        rig.now += max(round(s * 1e9), MS)

    rig.d.serve(0.3, sleep=sleep)
    assert p["main_pass"].count == p["main_cpu"].count > 0 and p["status"].count >= 2
    s = rig.d.summary()["profile"]
    assert set(CYCLE_STAGES + MAIN_STAGES) <= set(s) and s["cycle"]["p50"] >= s["core"]["p50"] > 0
