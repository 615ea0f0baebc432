"""omni-bridge on the fake OpenHaptics library (fakehd.c), with a real daemon over Zenoh on
loopback: the whole loop on a "real" device side, its faults and its shutdown."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from omni_bridge.bridge import joint_map
from omni_hil.protocol import wire
from tests.support import REPO, fakehd
from tests.support.conformance import conformance, rows
from tests.support.config import TOLERANT
from tests.support.net import free_port
from tests.support.notify import NotifyListener

pytestmark = pytest.mark.process

# the fake arm's start pose: HD angles whose paper-frame image is the paper's θ(0)
Q0_HD = (0.0, -0.26, -0.5)


def _mapped(h, tau_nm):
    """The HD joint torque [mN·m] a paper-frame command torque must become (before the clamp)."""
    jm = joint_map(h.cfg.bridge.devices[0].joint_map)
    return tuple(1000.0 * v for v in jm.torque_to_hd(tau_nm))


def _sent_torques(h) -> set:
    """Every enabled torque the daemon sent, from its MCAP log (/omni/io)."""
    from omni_hil.recording import logs, schemas

    codec = wire.Codec.from_config(h.cfg)
    (path,) = sorted((h.tmp / "out").glob("*.mcap"))
    out = set()
    for _, _, data in logs.iter_messages(logs.read_info(path), [schemas.TOPIC_IO]):
        command = schemas.decode_io(data)[4]
        if command is not None:
            c = codec.decode_command(command)
            if c.enable:
                out.add(c.torque_nm)
    return out


def _start(h, *bridge_args):
    h.fake.set_angles(Q0_HD, hold=False)
    h.start_daemon()
    return h.start_bridge(*bridge_args)


# 1 kHz is slow: on two workers it once stayed ARMED past start_at_rest_timeout_s and fell
# back to IDLE (a busy host's 1 kHz loop); make test-slow runs it alone, as CI does
@pytest.mark.parametrize("rate", [100.0, pytest.param(1000.0, marks=pytest.mark.slow)])
def test_the_loop_runs_on_the_bridge_and_torques_arrive_mapped_in_mnm_within_the_clamp(bridge_loop, rate):
    # a unit whose turret turns the other way, and the config that says so: the torques
    # must arrive through the map, not as sent
    overrides = {**TOLERANT, "bridge.devices.0.joint_map.sign": [-1, 1, 1]}
    if rate == 1000.0:
        overrides.update({"loop__rate_hz": 1000.0, "estimator__stages": 2, "device__watchdog_periods": 50.0,
                          "daemon__stale_after_periods": 100.0})
    h = bridge_loop(**overrides)
    h.fake.set_true_map(sign=(-1, 1, 1))
    bridge = _start(h)
    watcher = h.watch_states()
    h.running()
    time.sleep(3.0)
    st = h.status()
    # the fault, its time, the misses and stalls: what a loaded machine did to the run
    assert st["mode"] == "RUNNING", (st["fault"], st["faults"], st["deadline_misses_by_kind"], st["stalls"])
    assert st["cycles_this_run"] >= 0.5 * 2.5 * rate, st
    logged = [t for _, dev, on, t in h.fake.torques() if on and any(t)]
    assert len(logged) > 100
    limit = [1000.0 * v for v in h.cfg.device.torque_limit_nm]
    assert all(abs(t[i]) <= limit[i] for t in logged for i in range(3))
    states = [m for _, m in watcher.samples]
    assert all(b.seq == a.seq + 1 and b.device_time_ns - a.device_time_ns == h.cfg.loop.period_ns
               for a, b in zip(states, states[1:]) if b.seq == a.seq + 1)
    assert any(m.flags & wire.FLAG_TORQUE_ON for m in states)
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    rep = h.bridge_report()
    assert rep["callbacks"] > 2.5 * h.cfg.bridge.servo_rate_hz
    assert rep["callback_us"]["count"] == rep["callbacks"] and rep["callback_us"]["p99"] > 0
    # the non-zero joint torques the device got are the daemon's commands, mapped (the
    # turret's sign flipped) and in mN·m, bit for bit: every one of them, against the
    # daemon's own log of every command it sent (a watcher on a loaded machine misses some)
    daemon = h.procs[0]
    daemon.send_signal(signal.SIGTERM)
    assert daemon.wait(15) == 0
    expected = {_mapped(h, t) for t in _sent_torques(h)}
    unmatched = set(logged) - expected
    assert not unmatched, (len(unmatched), len(set(logged)), sorted(unmatched)[:3])


@pytest.mark.parametrize("model, disabled", [(b"Touch (fake)", 1), (b"PHANTOM Omni (fake)", 0)])
def test_sigterm_of_the_bridge_zeroes_stops_the_scheduler_and_disables_the_device(bridge_loop, model, disabled):
    """bridge.disable_device_on_exit: auto: hdDisableDevice on a USB or Ethernet Touch, not on
    a FireWire Omni (public drivers report it crashes there); force output off on both."""
    h = bridge_loop(**TOLERANT)
    h.fake.dev(0).model = model
    bridge = _start(h)
    h.running()
    h.fake.wait(lambda: any(h.fake.dev(0).torque_mnm), what="a torque")
    n = h.fake.c.log_n
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    c, d = h.fake.c, h.fake.dev(0)
    assert c.stopped == 1 and c.scheduler_running == 0 and c.unscheduled == 1
    assert d.disabled == disabled and d.force_enabled == 0
    last = h.fake.torques(since=n)
    tail = last[-h.cfg.bridge.stop_zero_ticks:]
    assert len(tail) == h.cfg.bridge.stop_zero_ticks and all(t == (0.0, 0.0, 0.0) for *_, t in tail), tail
    assert tuple(d.torque_mnm) == (0.0, 0.0, 0.0)
    assert c.max_priority_seen == 0xFFFF


def test_kill_9_of_the_daemon_zeroes_the_torque_within_the_watchdog(bridge_loop):
    h = bridge_loop(**TOLERANT)
    _start(h)
    daemon = h.procs[0]
    h.running()
    h.fake.wait(lambda: any(h.fake.dev(0).torque_mnm), what="a torque")
    daemon.kill()
    t_kill = time.monotonic()
    daemon.wait(10)
    watchdog_s = h.cfg.device.watchdog_periods * h.period_s
    h.fake.wait(lambda: h.fake.dev(0).torque_mnm[:] == [0.0, 0.0, 0.0], timeout_s=5.0, what="zero torque")
    zero_after_s = time.monotonic() - t_kill
    # within the watchdog, plus the 10 ms poll of this test and a stall's margin
    assert zero_after_s <= watchdog_s + 0.15, zero_after_s
    n = h.fake.c.log_n
    time.sleep(0.3)
    assert all(t == (0.0, 0.0, 0.0) for *_, t in h.fake.torques(since=n))


def test_an_hd_error_sets_its_fault_bit_faults_the_daemon_and_zeroes(bridge_loop):
    code, bit = fakehd.HD_EXCEEDED_MAX_FORCE, wire.FAULT_MAX_FORCE     # every code's bit: test_hd.py
    h = bridge_loop(**TOLERANT)
    bridge = _start(h)
    watcher = h.watch_states()
    h.running()
    h.fake.wait(lambda: any(h.fake.dev(0).torque_mnm), what="a torque")
    h.fake.dev(0).inject_error = code
    st = h.wait_status(lambda s: s["mode"] == "FAULT", 5.0, "FAULT")
    assert st["fault"] == f"device_fault_0x{bit:x}", st
    assert any(m.faults & bit for _, m in watcher.samples)
    n = h.fake.c.log_n
    time.sleep(0.3)
    assert all(t == (0.0, 0.0, 0.0) for *_, t in h.fake.torques(since=n))
    assert bridge.poll() is None          # a device fault is the daemon's to act on: the bridge serves on


def test_calibration_needed_means_no_torque_ever(bridge_loop):
    h = bridge_loop(**TOLERANT)
    h.fake.dev(0).calibration = fakehd.HD_CALIBRATION_NEEDS_MANUAL_INPUT
    _start(h)
    watcher = h.watch_states()
    h.wait_status(lambda s: s["link_up"], what="link up")
    h.ctl("enable")
    st = h.wait_status(lambda s: s["mode"] != "ARMED", 5.0, "the daemon leaves ARMED")
    assert st["mode"] == "FAULT" and st["fault"] == f"device_fault_0x{wire.FAULT_CALIBRATION:x}", st
    time.sleep(0.3)
    assert all(m.faults & wire.FAULT_CALIBRATION for _, m in watcher.samples)
    assert h.fake.dev(0).torque_sets > 100
    assert not any(any(t) for *_, t in h.fake.torques())


def test_needs_update_is_calibrated_with_a_supported_style(bridge_loop):
    h = bridge_loop(**TOLERANT)
    h.fake.dev(0).calibration = fakehd.HD_CALIBRATION_NEEDS_UPDATE
    _start(h)
    h.running()
    assert h.fake.dev(0).calibration == fakehd.HD_CALIBRATION_OK and h.fake.dev(0).calibration_updates >= 1


def test_a_scheduler_error_zeroes_publishes_the_fault_and_exits_non_zero(bridge_loop):
    h = bridge_loop(**TOLERANT)
    bridge = _start(h)
    watcher = h.watch_states()
    h.running()
    h.fake.wait(lambda: any(h.fake.dev(0).torque_mnm), what="a torque")
    h.fake.dev(0).inject_error = fakehd.HD_TIMER_ERROR
    assert bridge.wait(10) == 1
    assert any(m.faults & wire.FAULT_COMM for _, m in watcher.samples)
    assert tuple(h.fake.dev(0).torque_mnm) == (0.0, 0.0, 0.0) and h.fake.dev(0).force_enabled == 0
    assert "HD error 0x0304" in h.bridge_log.read_text()
    assert h.bridge_report()["fatal"].startswith("HD error 0x0304")


def test_a_5_ms_callback_shows_in_the_callback_timing(bridge_loop):
    h = bridge_loop(**TOLERANT)
    bridge = _start(h, "--duration", "2")
    h.fake.wait(lambda: h.fake.c.ticks > 300, what="the scheduler")
    h.fake.c.slow_next_ms = 5
    assert bridge.wait(15) == 0
    assert h.bridge_report()["callback_us"]["max"] >= 5000


def test_a_device_that_does_not_open_is_one_clear_line_and_exit_1(bridge_loop):
    h = bridge_loop(**{"bridge.devices": [{"device_id": None, "hd_device_name": "Default PHANToM",
                                            "joint_map": {"sign": [1, 1, 1], "offset_rad": [0, 0, 0],
                                                          "hd_elbow": "absolute", "frame_offset_mm": [0, 0, 0]}}]})
    bridge = h.start_bridge("--duration", "5")
    assert bridge.wait(15) == 1
    text = h.bridge_log.read_text()
    assert "hdInitDevice('Default PHANToM') failed" in text and "Traceback" not in text, text


def test_a_library_that_is_not_there_is_one_clear_line(tmp_path):
    res = subprocess.run([sys.executable, "-m", "omni_bridge.cli", "--set", f"bridge.library={tmp_path}/libHD.so",
                          "--duration", "1"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and "cannot load the OpenHaptics HD library" in res.stderr
    assert "Traceback" not in res.stderr


def test_check_pose_prints_the_pose_and_never_enables_force(bridge_loop):
    h = bridge_loop()
    h.fake.set_angles((0.1, 0.2, 0.3))
    p = h.start_bridge("--check-pose", "--count", "2")
    assert p.wait(20) == 0
    text = h.bridge_log.read_text()
    jm = joint_map(h.cfg.bridge.devices[0].joint_map)
    theta = jm.to_paper((0.1, 0.2, 0.3))
    assert f"theta_rad [{', '.join(f'{v:+.4f}' for v in theta)}]" in text, text
    assert "hd_rad [+0.1000, +0.2000, +0.3000]" in text and "x_mm [" in text and "gravity_mNm [" in text
    assert h.fake.dev(0).force_enabled == 0 and h.fake.dev(0).torque_sets == 0


def test_one_bridge_serves_two_devices_each_under_its_own_id(bridge_loop, tmp_path):
    """Two Omnis on one host (teleoperation, bimanual): one HD scheduler, each device
    opened by name, under its own device id, driven by its own daemon."""
    from omni_hil.tools import ctl
    from omni_hil.config import with_overrides
    from omni_hil.tools.demo import write_config

    dmap = {"sign": [1, 1, 1], "offset_rad": [0.0, 0.0, 0.0], "hd_elbow": "absolute", "frame_offset_mm": [0.0, 0.0, 0.0]}
    h = bridge_loop(**TOLERANT, **{"bridge.devices": [
        {"device_id": "omni0", "hd_device_name": None, "joint_map": dmap},
        {"device_id": "omni1", "hd_device_name": "Omni2", "joint_map": dmap}]})
    cfg1 = with_overrides(h.cfg, {"transport.device_id": "omni1",
                                  "transport.daemon.listen": [f"tcp/127.0.0.1:{free_port()}"]})
    path1 = write_config(cfg1, tmp_path / "omni1.yaml")
    for i in (0, 1):
        h.fake.set_angles(Q0_HD, i, hold=False)
    h.start_daemon()
    log1 = open(tmp_path / "daemon1.log", "a")
    h.procs.append(subprocess.Popen([sys.executable, "-m", "omni_hil.cli", "run", "--config", str(path1),
                                     "--out", str(tmp_path / "out1")], env=h._env(), stdout=log1,
                                    stderr=subprocess.STDOUT))
    bridge = h.start_bridge()
    h.running()
    h.wait_status(lambda s: True)
    end = time.monotonic() + 20
    while time.monotonic() < end and not ctl.request(cfg1, "status", 2.0)["status"]["link_up"]:
        time.sleep(0.05)
    assert ctl.request(cfg1, "enable", 2.0)["ok"]
    while time.monotonic() < end and ctl.request(cfg1, "status", 2.0)["status"]["mode"] != "RUNNING":
        time.sleep(0.05)
    time.sleep(1.0)
    st0, st1 = h.status(), ctl.request(cfg1, "status", 2.0)["status"]
    assert st0["mode"] == st1["mode"] == "RUNNING", (st0, st1)
    assert st0["device_id"] == "omni0" and st1["device_id"] == "omni1"
    for i in (0, 1):
        assert any(any(t) for *_, t in h.fake.torques(dev=i)), i
        assert h.fake.dev(i).initialized == 1 and h.fake.dev(i).force_enabled == 1
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    rep = h.bridge_report()
    assert set(rep["devices"]) == {"omni0", "omni1"}
    # force off on both; hdDisableDevice skipped on the fake's FireWire model name (disable_device_on_exit: auto)
    assert all(h.fake.dev(i).force_enabled == 0 and tuple(h.fake.dev(i).torque_mnm) == (0.0, 0.0, 0.0) for i in (0, 1))


def test_conformance_passes_against_the_bridge(bridge_loop):
    h = bridge_loop()
    h.fake.set_angles(Q0_HD, hold=True)     # nobody drives it: zero torques only
    h.start_bridge()
    res = conformance(h)
    r = rows(res)
    assert res.returncode == 0, res.stdout + res.stderr
    assert len(r) >= 15 and all(r.values()), res.stdout


def test_the_bridge_tells_systemd_ready_once_the_servo_loop_runs_and_pings_the_watchdog(bridge_loop, tmp_path):
    h = bridge_loop()
    h.fake.c.fail_init = 1            # first: a device that does not open is never READY
    notify = NotifyListener(str(tmp_path / "notify.sock"))
    try:
        env = {"NOTIFY_SOCKET": notify.path, "WATCHDOG_USEC": "400000"}
        assert h.start_bridge("--duration", "2", env=env).wait(15) == 1
        assert "READY=1" not in notify.text()
        h.fake.c.fail_init = 0
        assert h.start_bridge("--duration", "2", env=env).wait(15) == 0
        msgs = notify.text()
        assert "READY=1" in msgs and "WATCHDOG=1" in msgs and "STOPPING=1" in msgs
    finally:
        notify.close()


def test_force_output_the_library_turned_off_comes_back_only_on_a_reset(bridge_loop):
    """Force output off (the library's safety shutdown): the daemon faults, and force stays
    off however long nobody resets (an enable is refused in FAULT). `ctl reset` (the
    daemon leaves FAULT) is what turns it on again: the bridge says so, and the next
    enable runs with torque."""
    h = bridge_loop(**TOLERANT)
    bridge = _start(h)
    h.running()
    h.fake.wait(lambda: any(h.fake.dev(0).torque_mnm), what="a torque")
    h.fake.dev(0).force_off_next = 1
    st = h.wait_status(lambda s: s["mode"] == "FAULT", 5.0, "FAULT")
    assert st["fault"] == f"device_fault_0x{wire.FAULT_FORCE_OFF:x}", st
    time.sleep(0.5)                               # several status messages in FAULT: nothing turns it on
    assert h.fake.dev(0).force_enabled == 0
    assert not h.ctl("enable")["ok"]
    assert h.fake.dev(0).force_enabled == 0
    assert h.ctl("reset")["ok"]
    h.fake.wait(lambda: h.fake.dev(0).force_enabled == 1, what="force output on again after the reset")
    n = h.fake.c.log_n
    h.running()
    h.fake.wait(lambda: any(on and any(t) for _, _, on, t in h.fake.torques(since=n)), what="a torque after the reset")
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(15) == 0
    rep = h.bridge_report()["devices"]["omni0"]
    assert rep["force_reenables"] == 1 and rep["daemon_resets_seen"] >= 1, rep
    assert "force output was off; on again after the daemon's reset" in h.bridge_log.read_text()
