"""omni-bridge on what a real unit shows and the first fakes did not: a lost link, a stuck
scheduler, the unit's own force ratings and the i²t budget, force output turned off by the
library, the position interlock, and the joint-map fit. Real bridge processes on the fake
HD library (omni_bridge/fakehd.c); a test-side controller answers states with a chosen
torque where the test needs one."""

from __future__ import annotations

import math
import signal
import threading
import time

import pytest
import yaml

from omni_hil.control import safety
from omni_hil.protocol import wire
from omni_hil.runtime.transport import Link
from tests.support import fakehd
from tests.support.factory import closing_factory
from tests.support.notify import NotifyListener

pytestmark = pytest.mark.process

Q0_HD = (0.0, -0.26, -0.5)
FAULT_FORCE_OFF, FAULT_POSE = wire.FAULT_FORCE_OFF, wire.FAULT_POSE
CONTINUOUS_MNM = 0.88 * 0.133 * 1e3       # the fake's default rating at the default lever


class Answerer:
    """A controller in the test: answers every state at once with a fixed command."""

    def __init__(self, cfg, torque_nm=(0.0, 0.0, 0.0), enable=True):
        self.codec = wire.Codec.from_config(cfg)
        keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
        self.link = Link(cfg.transport, "daemon").open()
        self.torque_nm, self.enable = torque_nm, enable
        self.states: list[wire.StateMsg] = []
        put = self.link.publisher(keys.command)

        def on_state(payload: bytes) -> None:
            m = self.codec.decode_state(payload)
            self.states.append(m)
            put(self.codec.encode_command(m.seq, time.monotonic_ns(), safety.Command(self.torque_nm, self.enable)))

        self.link.subscribe(keys.state, on_state)
        self.link.token(keys.alive_controller)

    def wait(self, pred, timeout_s=10.0, what=""):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(pred(m) for m in list(self.states)):
                return
            time.sleep(0.02)
        raise AssertionError(f"no state {what} within {timeout_s} s")

    def close(self):
        self.link.close()


@pytest.fixture
def answerer():
    yield from closing_factory(Answerer)


def test_a_lost_link_ends_the_loop_with_exit_1_and_a_restart_serves_again(bridge_loop, answerer):
    """HD_COMM_ERROR (the unit unplugged): zero torque, the fault published, exit 1; a
    supervisor that restarts on failure (systemd's Restart=on-failure) gets a bridge that
    opens the device anew and serves again."""
    h = bridge_loop()
    h.fake.set_angles(Q0_HD, hold=True)
    bridge = h.start_bridge()
    a = answerer(h.cfg)
    a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON, what="with TORQUE_ON")
    h.fake.dev(0).inject_error = fakehd.HD_COMM_ERROR
    assert bridge.wait(10) == 1
    assert any(m.faults & wire.FAULT_COMM for m in a.states)
    assert tuple(h.fake.dev(0).torque_mnm) == (0.0, 0.0, 0.0)
    assert "HD error 0x0302" in h.bridge_log.read_text()
    scheduled = h.fake.c.scheduled
    a.states.clear()
    again = h.start_bridge()                       # what the supervisor does on exit 1
    a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON and not m.faults, what="from the restarted bridge")
    assert h.fake.c.scheduled == scheduled + 1
    again.send_signal(signal.SIGTERM)
    assert again.wait(15) == 0


def test_a_stuck_scheduler_stops_the_watchdog_pings(bridge_loop, tmp_path):
    """systemd's watchdog is pinged only while ticks advance: a scheduler that stops calling
    the tick stops the pings (and systemd restarts the bridge)."""
    h = bridge_loop()
    h.fake.set_angles(Q0_HD, hold=True)
    notify = NotifyListener(str(tmp_path / "notify.sock"))
    try:
        bridge = h.start_bridge(env={"NOTIFY_SOCKET": notify.path, "WATCHDOG_USEC": "200000"})
        end = time.monotonic() + 15
        while notify.text().count("WATCHDOG=1") < 3 and time.monotonic() < end:
            time.sleep(0.05)
        assert notify.text().count("WATCHDOG=1") >= 3
        h.fake.c.freeze = 1
        time.sleep(0.5)                            # a ping in flight may still land
        frozen_at = notify.text().count("WATCHDOG=1")
        time.sleep(1.5)
        assert notify.text().count("WATCHDOG=1") == frozen_at, "pinged while no tick ran"
        h.fake.c.freeze = 0
        end = time.monotonic() + 5
        while notify.text().count("WATCHDOG=1") <= frozen_at and time.monotonic() < end:
            time.sleep(0.05)
        assert notify.text().count("WATCHDOG=1") > frozen_at, "no ping once the ticks came back"
        bridge.send_signal(signal.SIGTERM)
        assert bridge.wait(15) == 0
    finally:
        notify.close()


def test_a_torque_limit_above_the_units_rating_is_refused_naming_both(bridge_loop):
    h = bridge_loop()
    h.fake.dev(0).nominal_max_force_n = 1.0       # 0.133 N·m at the lever: below the 0.2 N·m peak clamp
    p = h.start_bridge("--duration", "5")
    assert p.wait(15) == 1
    text = h.bridge_log.read_text()
    assert "device.torque_limit_nm[0] = 0.200 N·m is above what the unit" in text, text
    assert "1 N (HD_NOMINAL_MAX_FORCE)" in text and "0.133 N·m" in text and "Traceback" not in text
    assert h.fake.dev(0).torque_sets == 0


def test_the_peak_lasts_peak_time_s_then_the_clamp_is_the_continuous_rating(bridge_loop, answerer):
    """Asked for 0.3 N·m on the shoulder without end: the unit gives it while the i²t budget
    lasts (the peak clamp for bridge.peak_time_s, longer below it; charged over the time
    each torque was held), then its continuous rating (0.88 N at 0.133 m), flagged CLAMPED."""
    h = bridge_loop(bridge__peak_time_s=0.5)
    h.fake.set_angles(Q0_HD, hold=True)
    bridge = h.start_bridge()
    n0 = h.fake.c.log_n
    a = answerer(h.cfg, (0.0, 0.3, 0.0))
    a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON, what="with TORQUE_ON")
    time.sleep(2.0)
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    log = [t[1] for *_, t in h.fake.torques(since=n0)]
    timed = h.fake.timed_torques(since=n0)
    # i²t: the budget (peak² − cont²)·peak_time_s with the shoulder's peak clamp of 350
    # mN·m, charged (τ² − cont²) for as long as each torque was held, on the fake's own
    # clock (a late tick holds its torque longer and spends more; a tick of zero in between,
    # no fresh command, gives some back): the clamp falls to continuous where it is spent
    c2 = CONTINUOUS_MNM ** 2
    budget, spent, spent_at = (350.0 ** 2 - c2) * 0.5, 0.0, None
    for k in range(1, len(timed)):
        (t_prev, tau_prev), (t, _) = timed[k - 1], timed[k]
        spent = max(0.0, spent + (tau_prev[1] ** 2 - c2) * (t - t_prev))
        if spent >= budget:
            spent_at = k
            break
    limited_at = next(k for k, v in enumerate(log) if abs(v - CONTINUOUS_MNM) < 1e-6)
    assert spent_at is not None and abs(limited_at - spent_at) <= 2, (limited_at, spent_at)
    assert all(abs(v - 300.0) < 1e-6 for v in log[:limited_at] if v != 0.0)
    shoulder = [v for v in log if v != 0.0]
    tail = shoulder[-500:]
    assert all(abs(v - CONTINUOUS_MNM) < 1e-6 for v in tail), tail[:5]
    assert any(m.flags & wire.FLAG_CLAMPED for m in a.states)
    assert h.bridge_report()["devices"]["omni0"]["peak_budget_spent_ticks"] > 1000


def test_force_output_turned_off_by_the_library_is_a_fault_and_zero_torque(bridge_loop, answerer):
    h = bridge_loop()
    h.fake.set_angles(Q0_HD, hold=True)
    bridge = h.start_bridge()
    a = answerer(h.cfg, (0.0, 0.05, 0.0))
    a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON, what="with TORQUE_ON")
    h.fake.dev(0).force_off_next = 1
    a.wait(lambda m: m.faults & FAULT_FORCE_OFF, what="with the force-off fault bit")
    time.sleep(0.3)
    assert not any(m.flags & wire.FLAG_TORQUE_ON for m in a.states[-10:])
    assert h.fake.dev(0).nonzero_while_disabled == 0
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    assert h.bridge_report()["devices"]["omni0"]["force_off_ticks"] > 0


def test_a_wrong_turret_sign_refuses_torque_and_says_why(bridge_loop, answerer):
    """The position interlock: the config's joint map says turret −1, the unit's is +1; with
    the turret away from zero f(θ) and the device's own position disagree: no torque ever."""
    h = bridge_loop(**{"bridge.devices.0.joint_map.sign": [-1, 1, 1]})
    h.fake.set_angles((0.3, -0.26, -0.5), hold=True)
    bridge = h.start_bridge()
    a = answerer(h.cfg, (0.05, 0.05, 0.05))
    a.wait(lambda m: m.faults & FAULT_POSE, what="with the interlock's fault bit")
    time.sleep(0.3)
    assert h.fake.dev(0).max_abs_torque_mnm[:] == [0.0, 0.0, 0.0]
    assert not any(m.flags & wire.FLAG_TORQUE_ON for m in a.states)
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    text = h.bridge_log.read_text()
    assert "torque refused" in text and "joint map differ by" in text, text
    assert h.bridge_report()["devices"]["omni0"]["pose_refused"]


def test_the_right_map_passes_the_interlock_and_torque_flows(bridge_loop, answerer):
    h = bridge_loop()
    h.fake.set_angles((0.3, -0.26, -0.5), hold=True)
    bridge = h.start_bridge()
    a = answerer(h.cfg, (0.02, 0.02, 0.02))
    a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON and not m.faults, what="with TORQUE_ON")
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    assert h.bridge_report()["devices"]["omni0"]["pose_error_max_mm"] < 0.01


def test_fit_joint_map_recovers_the_units_map_from_a_hand_moved_sweep(bridge_loop):
    true_offset, frame = (0.05, -0.1, 0.02), (12.0, -5.0, 3.0)
    h = bridge_loop()
    h.fake.set_true_map(sign=(-1, 1, 1), offset_rad=true_offset)
    h.fake.dev(0).frame_offset_mm[:] = frame
    h.fake.set_angles(Q0_HD, hold=True)
    out = h.tmp / "joint_map.yaml"
    stop = threading.Event()

    def hand():                                    # the operator: a slow sweep through the workspace
        t0 = time.monotonic()
        while not stop.is_set():
            t = time.monotonic() - t0
            h.fake.set_angles((0.5 * math.sin(2.1 * t), 0.5 + 0.5 * math.sin(1.3 * t + 1), 0.2 + 0.5 * math.sin(1.7 * t + 2)))
            time.sleep(0.005)

    mover = threading.Thread(target=hand, daemon=True)
    mover.start()
    try:
        p = h.start_bridge("--fit-joint-map", "--duration", "4", "--out", str(out))
        assert p.wait(30) == 0, h.bridge_log.read_text()
    finally:
        stop.set()
        mover.join()
    fit = yaml.safe_load(out.read_text())["joint_map"]
    assert fit["sign"] == [-1, 1, 1] and fit["hd_elbow"] == "absolute"
    assert all(abs(a - b) < 2e-3 for a, b in zip(fit["offset_rad"], true_offset)), fit
    assert all(abs(a - b) < 0.5 for a, b in zip(fit["frame_offset_mm"], frame)), fit
    assert h.fake.dev(0).force_enabled == 0 and h.fake.dev(0).torque_sets == 0


def test_a_failure_of_the_bridges_own_python_side_zeroes_and_exits_1(bridge_loop, answerer):
    """The tick is C and has no exception path; the publisher is Python: a reading it cannot
    encode (an angle no encoder gives) ends it, and the tick zeroes from then on."""
    h = bridge_loop()
    h.fake.set_angles(Q0_HD, hold=True)
    bridge = h.start_bridge()
    a = answerer(h.cfg, (0.0, 0.05, 0.0))
    a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON, what="with TORQUE_ON")
    h.fake.set_angles((1e9, -0.26, -0.5), hold=True)
    assert bridge.wait(10) == 1
    assert tuple(h.fake.dev(0).torque_mnm) == (0.0, 0.0, 0.0)
    text = h.bridge_log.read_text()
    assert "publisher: " in text and "Traceback" not in text, text


DEFAULT_MAP = {"sign": [1, 1, 1], "offset_rad": [0.0, 0.0, 0.0], "hd_elbow": "absolute",
               "frame_offset_mm": [0.0, 0.0, 0.0]}


@pytest.mark.parametrize("raised_at", ["check_calibration", "end_frame"])
def test_a_comm_error_a_calibration_update_could_swallow_ends_the_bridge(bridge_loop, answerer, raised_at):
    """Two devices, the second one needing a calibration update at every tick. HD_COMM_ERROR
    raised after the tick's first drain and before the update (from the second device's
    calibration check, or from the first device's hdEndFrame in the same tick): the update's
    own drain must not take it. The bridge zeroes every device from the next tick on and
    exits 1."""
    h = bridge_loop(**{"bridge.devices": [
        {"device_id": "omni0", "hd_device_name": None, "joint_map": DEFAULT_MAP},
        {"device_id": "omni1", "hd_device_name": "Omni2", "joint_map": DEFAULT_MAP}]})
    for i in (0, 1):
        h.fake.set_angles(Q0_HD, i, hold=True)
    stuck = h.fake.dev(1)
    stuck.calibration, stuck.calibration_update_sticks = fakehd.HD_CALIBRATION_NEEDS_UPDATE, 1
    bridge = h.start_bridge()
    a = answerer(h.cfg, (0.0, 0.05, 0.0))
    a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON, what="with TORQUE_ON on omni0")
    h.fake.wait(lambda: stuck.calibration_updates > 20, what="updates of the stuck device")
    target = stuck if raised_at == "check_calibration" else h.fake.dev(0)
    t0 = time.monotonic()
    setattr(target, f"inject_error_{raised_at}", fakehd.HD_COMM_ERROR)
    assert bridge.wait(10) == 1
    exit_s = time.monotonic() - t0
    fired = target.inject_fired_tick
    assert fired > 0
    after = [(k, dev, t) for k, dev, _, t in h.fake.torques() if h.fake.c.log[k % fakehd.LOG].tick > fired]
    assert after and {dev for _, dev, _ in after} == {0, 1}
    assert all(t == (0.0, 0.0, 0.0) for *_, t in after), after[:3]
    assert all(tuple(h.fake.dev(i).torque_mnm) == (0.0, 0.0, 0.0) for i in (0, 1))
    # zero from the tick after the error on: 1 ms at 1 kHz, far inside 100 ms
    first_zero = min(h.fake.c.log[k % fakehd.LOG].tick for k, *_ in after)
    assert first_zero == fired + 1, (first_zero, fired)
    text = h.bridge_log.read_text()
    assert "HD error 0x0302" in text and h.bridge_report()["fatal"].startswith("HD error 0x0302")
    print(f"{raised_at}: zero from tick {first_zero - fired} after the error; the process exited after {exit_s:.3f} s")


def test_the_servo_thread_alone_runs_at_the_real_time_priority_and_the_report_says(bridge_loop):
    """realtime.sched_fifo_priority and bridge.servo_cpus go to the HD servo thread alone,
    set from inside its first tick: the main thread, the publisher, Zenoh's threads stay at
    normal scheduling (a process set to SCHED_FIFO before hdStartScheduler would give every
    one of them the servo thread's priority). The exit report lists every thread."""
    import os

    cpu = min(os.sched_getaffinity(0))
    h = bridge_loop(**{"realtime.sched_fifo_priority": 10, "bridge.servo_cpus": [cpu]})
    h.fake.set_angles(Q0_HD, hold=True)
    assert h.start_bridge("--duration", "2").wait(20) == 0
    rep = h.bridge_report()["threads"]
    rows = rep["threads"]
    roles = [r["role"] for r in rows]
    assert roles.count("servo") == 1 and roles.count("main") == 1 and roles.count("publisher") == 1, rows
    assert len(rows) > 3                                # Zenoh's threads too
    servo = next(r for r in rows if r["role"] == "servo")
    if "refused" in rep["servo"]:
        pytest.skip(f"the OS refused the servo thread's priority here: {rep['servo']}")
    assert rep["servo"] == f"servo thread: SCHED_FIFO 10; CPUs [{cpu}]"
    assert servo["policy"] == "SCHED_FIFO" and servo["priority"] == 10 and servo["cpus"] == [cpu]
    others = [r for r in rows if r["role"] != "servo"]
    assert all(r["policy"] not in ("SCHED_FIFO", "SCHED_RR") for r in others), others
    assert rep["servo_above_others"] is True
    assert "servo thread: SCHED_FIFO 10" in h.bridge_log.read_text()


def test_an_encoder_reset_only_at_start_with_calibrate_after_the_operator_confirms(bridge_loop):
    """A unit that offers only an encoder reset and is not calibrated: refused without
    --calibrate, naming the command; --calibrate with anything but yes resets nothing; with
    yes it resets once, before the servo loop, and serves."""
    h = bridge_loop()
    d = h.fake.dev(0)
    d.calibration_styles, d.calibration = fakehd.HD_CALIBRATION_ENCODER_RESET, fakehd.HD_CALIBRATION_NEEDS_MANUAL_INPUT
    h.fake.set_angles(Q0_HD, hold=True)
    assert h.start_bridge("--duration", "5").wait(20) == 1
    text = h.bridge_log.read_text()
    assert "offers only an encoder reset" in text and f"run `omni-bridge --calibrate --config {h.cfg_path}`" in text, text
    assert "Traceback" not in text and d.encoder_resets == 0 and d.torque_sets == 0
    assert h.start_bridge("--calibrate", "--duration", "5", stdin="no\n").wait(20) == 1
    assert "the encoder reset was not confirmed: nothing was reset" in h.bridge_log.read_text()
    assert d.encoder_resets == 0 and d.calibration == fakehd.HD_CALIBRATION_NEEDS_MANUAL_INPUT
    assert h.start_bridge("--calibrate", "--duration", "2", stdin="yes\n").wait(20) == 0
    assert d.encoder_resets == 1 and d.encoder_resets_running == 0 and d.calibration == fakehd.HD_CALIBRATION_OK
    assert "Put the arm at the unit's reset pose" in h.bridge_log.read_text()
    assert h.bridge_report()["devices"]["omni0"]["encoder_reset_at_start"] is True


def test_no_encoder_reset_inside_a_tick(bridge_loop, answerer):
    """The same unit, calibrated at start, needing calibration again while it serves: the
    tick never resets the encoders (wherever the arm is, that would leave an offset nothing
    sees): calibration fault, no torque, and the bridge says what to run."""
    h = bridge_loop()
    d = h.fake.dev(0)
    d.calibration_styles = fakehd.HD_CALIBRATION_ENCODER_RESET
    h.fake.set_angles(Q0_HD, hold=True)
    bridge = h.start_bridge()
    a = answerer(h.cfg, (0.0, 0.05, 0.0))
    a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON, what="with TORQUE_ON")
    d.calibration = fakehd.HD_CALIBRATION_NEEDS_UPDATE
    a.wait(lambda m: m.faults & wire.FAULT_CALIBRATION, what="with the calibration fault")
    n = h.fake.c.log_n
    time.sleep(0.3)
    assert all(t == (0.0, 0.0, 0.0) for *_, t in h.fake.torques(since=n))
    assert d.calibration_updates == 0 and d.encoder_resets == 0 and d.calibration == fakehd.HD_CALIBRATION_NEEDS_UPDATE
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    text = h.bridge_log.read_text()
    assert "offers only an encoder reset, which the bridge never does while it serves: no torque" in text, text
    assert "omni-bridge --calibrate" in text


def test_a_motor_temperature_that_never_changes_is_said_the_budget_is_the_only_guard(bridge_loop, answerer, tmp_path):
    """The fake's temperatures stay at 0.2 (as a USB Touch's have been reported flat): once
    torque has been on for bridge.motor_temperature_flat_after_s, a line, systemd's status
    and the exit report say that the i²t budget is the only thermal guard. A temperature
    that moves (the second device) is a guard."""
    h = bridge_loop(**{"bridge.motor_temperature_flat_after_s": 0.3, "bridge.devices": [
        {"device_id": "omni0", "hd_device_name": None, "joint_map": DEFAULT_MAP},
        {"device_id": "omni1", "hd_device_name": "Omni2", "joint_map": DEFAULT_MAP}]})
    for i in (0, 1):
        h.fake.set_angles(Q0_HD, i, hold=True)
    notify = NotifyListener(str(tmp_path / "notify.sock"))
    try:
        bridge = h.start_bridge(env={"NOTIFY_SOCKET": notify.path})
        a = answerer(h.cfg, (0.0, 0.05, 0.0))
        a.wait(lambda m: m.flags & wire.FLAG_TORQUE_ON, what="with TORQUE_ON")
        h.fake.dev(1).temperature[0] = 0.25                  # omni1's motor warms (nobody drives it)
        h.fake.wait(lambda: "the i²t budget is the only thermal guard" in notify.text(), what="the status line")
        bridge.send_signal(signal.SIGTERM)
        assert bridge.wait(15) == 0
    finally:
        notify.close()
    status = [m for m in notify.messages if "thermal guard" in m][-1]
    assert "omni0: the motor temperature never changed" in status and "omni1" not in status, status
    assert "omni0: the motor temperature never changed" in h.bridge_log.read_text()
    rep = h.bridge_report()["devices"]
    t0, t1 = rep["omni0"], rep["omni1"]
    assert t0["motor_temperature"]["changed"] is False and t0["torque_on_s"] >= 0.3
    assert t0["thermal_guard"].startswith("the i²t budget only: the motor temperature never changed")
    assert t1["motor_temperature"]["changed"] is True and t1["motor_temperature"]["spread"] == pytest.approx(0.05)
    assert t1["thermal_guard"] == "the motor temperature (motor_warm_fraction) and the i²t budget"
