"""The controller daemon and the emulator as real processes over real Zenoh sessions on
loopback (multicast off, free ports): startup, lock-step equality with sim, kill -9 of
either side, restart, SIGTERM, sd_notify, bad config."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import time

import pytest

from omni_hil.tools import sim
from omni_hil.protocol import wire
from tests.support import CONFIGS
from tests.support.cli import run_cli
from tests.support.config import TOLERANT
from tests.support.harness import start_running
from tests.support.net import free_port
from tests.support.notify import NotifyListener

pytestmark = pytest.mark.process


def _lockstep_matches_the_sim(h, tmp_path, seconds: float, daemon_env=None, emulator_config=None) -> None:
    """The daemon, then the lock-step emulator for `seconds`, enabled: every torque it was
    sent is the sim's, bit for bit."""
    trace = tmp_path / "trace.txt"
    h.start_daemon(env=daemon_env)
    emu = h.start_emulator("--mode", "lockstep", "--duration", f"{seconds:g}", "--trace", str(trace),
                           config=emulator_config)
    h.wait_status(lambda s: s["link_up"], what="link up")
    assert h.ctl("enable")["ok"]
    assert emu.wait(timeout=120) == 0
    got = [line.split() for line in trace.read_text().splitlines()]
    expected = []
    sim.run(h.cfg, seconds, on_cycle=lambda s, d: expected.append([str(s.seq)] + [t.hex() for t in d.torque_nm]))
    assert len(got) == round(seconds * h.cfg.loop.rate_hz)
    assert got == expected


def test_lockstep_over_zenoh_gives_the_sims_torques_bit_for_bit(loop, tmp_path):
    # Lock-step has no real-time deadline: a stall of the shared test machine must not fault it.
    _lockstep_matches_the_sim(loop(daemon__stale_after_periods=1000.0), tmp_path, 10.0)


@pytest.mark.parametrize("emulator_low_latency", [True, False], ids=["both", "daemon-only"])
def test_low_latency_on_one_end_or_both_runs_the_loop_bit_for_bit(loop, tmp_path, emulator_low_latency):
    """transport.low_latency is negotiated: with both ends on, Zenoh's low-latency transport;
    with one, the default one. Either way the loop runs, and the torques are the sim's."""
    from omni_hil.config import with_overrides
    from omni_hil.tools.demo import write_config

    h = loop(daemon__stale_after_periods=1000.0, transport__low_latency=True)
    emu_cfg = write_config(with_overrides(h.cfg, {"transport.low_latency": emulator_low_latency}), tmp_path / "emu.yaml")
    _lockstep_matches_the_sim(h, tmp_path, 3.0, emulator_config=emu_cfg,
                              daemon_env={"RUST_LOG": "error,zenoh_transport::unicast::manager=debug"})  # it logs the transport it opened
    # the daemon's transport to its peer, the emulator; the test's ctl clients are operator
    # sessions, never low-latency (a suspended one must not hold up the daemon's puts)
    lines = [line for line in (tmp_path / "daemon.log").read_text().splitlines() if "New transport opened" in line]
    peers = [line for line in lines if "whatami: peer" in line]
    clients = [line for line in lines if "whatami: client" in line]
    assert peers and all(f"lowlatency: {str(emulator_low_latency).lower()}" in line for line in peers), peers
    assert clients and all("lowlatency: false" in line for line in clients), clients


def test_an_idle_lockstep_device_repeats_its_state_at_the_loop_rate_not_faster(loop):
    h = loop(daemon__stale_after_periods=1000.0)
    h.start_daemon()
    h.start_emulator("--mode", "lockstep")
    h.wait_status(lambda s: s["link_up"], what="link up")
    c0, t0 = h.status()["samples_handled"], time.monotonic()
    time.sleep(2.0)
    st = h.status()
    # disabled: the plant holds and the device says its state again about once a period
    # (the pair once answered each other as fast as they could: ~7,000 states/s, two cores)
    rate = (st["samples_handled"] - c0) / (time.monotonic() - t0)
    assert st["mode"] == "IDLE" and 0.3 * h.cfg.loop.rate_hz < rate < 1.5 * h.cfg.loop.rate_hz, rate


def test_daemon_started_first_waits_idle_not_ready_and_arms_only_on_enable(loop, tmp_path):
    h = loop(**TOLERANT)
    notify = NotifyListener(str(tmp_path / "notify.sock"))
    sock_path = notify.path
    try:
        h.start_daemon(env={"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "400000"})
        st = h.wait_status(lambda s: True, what="daemon answers")
        time.sleep(1.0)
        st = h.status()
        assert st["mode"] == "IDLE" and not st["link_up"]
        refused = h.ctl("enable")
        assert not refused["ok"] and "link is down" in refused["message"]
        msgs = notify.text()
        assert "READY=1" not in msgs and "WATCHDOG=1" in msgs

        h.start_emulator()
        h.wait_status(lambda s: s["link_up"], what="link up")
        time.sleep(0.5)
        assert h.status()["mode"] == "IDLE"           # the link alone arms nothing
        assert "READY=1" in notify.text()
        assert h.ctl("enable")["ok"]
        st = h.wait_status(lambda s: s["mode"] == "RUNNING", what="RUNNING")
        assert st["fault"] is None
    finally:
        notify.close()


def _span(counts: list) -> int:
    return max(max(c[i] for c in counts) - min(c[i] for c in counts) for i in range(3))


def test_enable_on_a_falling_arm_waits_until_it_is_still(loop):
    h = loop(**TOLERANT)
    watcher = h.watch_states()
    start_running(h)
    time.sleep(0.3)
    t_off = time.monotonic()
    assert h.ctl("disable")["ok"]              # zero torque: the arm falls
    time.sleep(0.02)
    res = h.ctl("enable")                      # at once, while it falls
    assert res["ok"] and res["status"]["mode"] == "ARMED", res
    assert res["status"]["arming"]["waiting_for"] == "the arm to be still"
    h.wait_status(lambda s: s["mode"] == "RUNNING" and s["cycles_this_run"] > 5, timeout_s=10.0, what="running again")
    cmds = [m for _, m in watcher.commands_since(t_off)]
    i_off = next(i for i, m in enumerate(cmds) if not m.enable)
    start = next(m for m in cmds[i_off:] if m.enable).answers_seq   # RUNNING began at this sample
    by_seq = {m.seq: m.counts for _, m in watcher.since(t_off - 0.1)}
    window_n = round(h.cfg.daemon.start_at_rest_window_s * h.cfg.loop.rate_hz)
    tol = h.cfg.daemon.start_at_rest_motion_rad * h.cfg.device.counts_per_rev / (2 * math.pi)
    window = [by_seq[q] for q in range(start - window_n + 1, start + 1) if q in by_seq]
    assert len(window) >= window_n - 3                 # (the watcher's own session may miss one)
    assert _span(window) <= tol, "RUNNING began on a moving arm"
    # and the gate did hold it: between the disable and the start the arm moved well past that
    fell = [c for q, c in by_seq.items() if q <= start]
    assert _span(fell) > 3 * tol, _span(fell)


def test_kill_9_of_the_emulator_faults_the_daemon_stale_past_the_ride_through(loop):
    h = loop()
    emu = start_running(h)
    t_kill = time.monotonic()
    emu.send_signal(signal.SIGKILL)
    emu.wait()
    st = h.wait_status(lambda s: s["mode"] == "FAULT", timeout_s=5.0, what="FAULT")
    fault = st["faults"][-1]
    assert fault["reason"] == "stale_input" and fault["t_mono_s"] >= t_kill
    # The daemon's own record: after the stale threshold it rode through, as for a stall, and
    # faulted ride_through_s after the last sample, to within scheduling jitter; within that
    # and a period of the kill, with a margin for this shared machine. (The device's side is
    # gone, so nothing applies torque meanwhile.)
    ride = h.cfg.daemon.ride_through_s
    assert ride <= fault["t_mono_s"] - st["last_sample_mono_s"] <= ride + 0.01
    assert fault["t_mono_s"] - t_kill <= ride + h.period_s + 0.05
    assert h.ctl("enable")["ok"] is False  # latched


def test_kill_9_of_the_daemon_zeroes_the_torque_within_the_watchdog(loop):
    h = loop(**TOLERANT)
    watcher = h.watch_states()
    start_running(h)
    daemon = h.procs[0]
    time.sleep(0.3)
    before = watcher.since(time.monotonic() - 0.2)
    assert sum(1 for _, m in before if m.flags & wire.FLAG_TORQUE_ON) >= 0.8 * len(before) > 5
    t_kill = time.monotonic()
    daemon.send_signal(signal.SIGKILL)
    daemon.wait()
    time.sleep(0.5)
    after = watcher.since(t_kill)
    zeroed = [ts for ts, m in after if m.flags & wire.FLAG_WATCHDOG and not m.flags & wire.FLAG_TORQUE_ON]
    assert zeroed, "the emulator never reported zero torque"
    watchdog_s = h.cfg.device.watchdog_periods * h.period_s
    assert zeroed[0] - t_kill <= watchdog_s + 2 * h.period_s + 0.05
    assert all(m.flags & wire.FLAG_WATCHDOG for ts, m in after if ts >= zeroed[0])


def test_restarted_emulator_gets_no_torque_until_reset_and_enable(loop):
    h = loop(**TOLERANT)  # a kill stops the samples for good: it faults at any threshold
    watcher = h.watch_states()
    emu = start_running(h)
    emu.send_signal(signal.SIGKILL)
    emu.wait()
    h.wait_status(lambda s: s["mode"] == "FAULT", what="FAULT")
    t_restart = time.monotonic()
    h.start_emulator(name="emulator2")
    h.wait_status(lambda s: s["link_up"], what="link up again")
    time.sleep(1.0)
    assert h.status()["mode"] == "FAULT"
    fresh = watcher.since(t_restart)
    assert len(fresh) > 20
    assert not any(m.flags & wire.FLAG_TORQUE_ON for _, m in fresh), "a torque reached the restarted device"
    assert h.ctl("reset")["ok"] and h.status()["mode"] == "IDLE"
    time.sleep(0.3)
    assert not any(m.flags & wire.FLAG_TORQUE_ON for _, m in watcher.since(t_restart))
    assert h.ctl("enable")["ok"]
    h.wait_status(lambda s: s["mode"] == "RUNNING", what="re-armed")
    time.sleep(0.3)
    assert any(m.flags & wire.FLAG_TORQUE_ON for _, m in watcher.since(t_restart))


def test_sigterm_leaves_zero_torque_writes_the_summary_and_exits_0(loop, tmp_path):
    h = loop(**TOLERANT)
    watcher = h.watch_states()
    start_running(h)
    daemon = h.procs[0]
    t_term = time.monotonic()
    daemon.send_signal(signal.SIGTERM)
    assert daemon.wait(timeout=10) == 0
    time.sleep(0.5)
    after = [m for ts, m in watcher.since(t_term)]
    off = [m for m in after if not m.flags & wire.FLAG_TORQUE_ON]
    assert off, "the device kept applying torque"
    # the first state without torque: the daemon's last command said "disabled", so the
    # device stopped pushing on that command, before its watchdog had to
    assert not off[0].flags & wire.FLAG_WATCHDOG
    assert not any(m.flags & wire.FLAG_TORQUE_ON for m in after[after.index(off[0]):])
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    for key in ("deadline_misses", "seq_gaps", "latency_us", "compute_us", "rms_error_m", "cycles"):
        assert key in s
    assert s["cycles"] > 50 and s["mode_at_stop"] == "RUNNING"
    # and the log is complete: finished, with its summary and index
    from mcap.reader import make_reader

    (log,) = sorted((tmp_path / "out").glob("*.mcap"))
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 100
    # and it said what it was doing, at start and at exit (omni-hil run: a line each)
    said = [line for line in (tmp_path / "daemon.log").read_text().splitlines() if line.startswith("omni-hil run: ")]
    assert said[0].startswith(f"omni-hil run: config {h.cfg_path}: device {h.cfg.transport.device_id} at 100 Hz")
    assert f"recording to {tmp_path / 'out'}" in said[0]
    assert said[-1].startswith("omni-hil run: stopped ") and "no fault, RUNNING at stop; wrote " in said[-1]
    assert str(tmp_path / "out" / "summary.json") in said[-1] and str(log) in said[-1]


def test_run_with_an_invalid_config_exits_2_and_opens_nothing(tmp_path):
    port = free_port()
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"extends: {CONFIGS / 'default.yaml'}\n"
                   f"transport:\n  daemon:\n    listen: ['tcp/127.0.0.1:{port}']\n"
                   "safety:\n  torque_limit_nm: [0.2, -0.35, 0.2]\n")
    res = run_cli("omni_hil.cli", "run", "--config", str(bad), "--out", str(tmp_path / "out"))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "safety.torque_limit_nm.1" in lines[0]
    assert not (tmp_path / "out").exists()
    with socket.socket() as s:  # the listen port was never taken
        s.bind(("127.0.0.1", port))


def test_ctl_without_a_daemon_says_so(tmp_path):
    res = run_cli("omni_hil.cli", "ctl", "status", "--timeout", "0.5",
                  "--set", f"transport.daemon.listen=['tcp/127.0.0.1:{free_port()}']")
    assert res.returncode == 1 and "no daemon answered" in res.stderr


@pytest.mark.skipif(os.environ.get("OMNI_HIL_SKIP_DEMO") == "1", reason="demo disabled")
def test_demo_command_runs_both_processes_and_reports_timing(tmp_path):
    res = run_cli("omni_hil.cli", "demo", "--duration", "4", "--out", str(tmp_path / "d"),
                  "--set", "daemon.stale_after_periods=20", "--set", "device.watchdog_periods=20", timeout=120)
    assert res.returncode == 0, res.stderr + res.stdout
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert s["latency_us"]["count"] > 100 and s["compute_us"]["p50"] is not None
    assert "reply latency" in res.stdout and "deadline misses" in res.stdout
    assert "\x1b" not in res.stdout + res.stderr          # no progress bar off a terminal


def test_a_demo_that_ends_in_a_fault_exits_1_and_says_why(tmp_path):
    """A deadline no reply can meet: the run faults, and the exit code says so (README: exit
    codes); the demo stops there, not at the end of its --duration (run_cli's timeout is
    far below it)."""
    res = run_cli("omni_hil.cli", "demo", "--duration", "900", "--out", str(tmp_path / "d"),
                  "--set", "daemon.reply_deadline_periods=0.001", "--set", "daemon.max_consecutive_misses=1",
                  "--set", "daemon.ride_through_s=0.001",      # off: a run of misses is FAULT at once
                  # and the stale rule at 50 periods, not 1.5: with no ride-through a 15 ms gap of
                  # a busy host (tests on two workers) faulted stale_input first
                  "--set", "daemon.stale_after_periods=50",
                  timeout=120)
    assert res.returncode == 1, res.stderr + res.stdout
    assert "the run ended in FAULT (deadline_misses)" in res.stderr
    assert "the daemon faulted (deadline_misses): stopping, " in res.stdout
    assert json.loads((tmp_path / "d" / "summary.json").read_text())["faults"]


def test_a_daemon_that_exits_before_the_link_is_reported_with_its_last_line(cfg, tmp_path):
    """demo and bench start the daemon themselves: when it dies, say what it said."""
    import subprocess
    import sys

    from omni_hil.tools import demo

    log = tmp_path / "daemon.log"
    with open(log, "w") as f:
        p = subprocess.Popen([sys.executable, "-c", "print('omni-hil run: daemon.x: bad'); raise SystemExit(2)"],
                             stdout=f, stderr=subprocess.STDOUT)
        p.wait(timeout=10)
    with pytest.raises(RuntimeError, match=r"exited with code 2 before the link came up: omni-hil run: daemon.x: bad"):
        demo.wait_link(demo.loopback_config(cfg), p, 5.0, log)
