"""Fault injection with real processes on real Zenoh sessions: SIGSTOP/SIGCONT of either
side, a burst of duplicated and reordered states, a jump of the device clock, the disk
filling while recording, SIGTERM at random moments. For each fault:
- the daemon latches FAULT and answers with zero torque (enable off);
- the emulator applies zero torque once commands go stale;
- after the cause is gone nothing moves until reset and enable, and the re-armed run starts
  from zero torque, within the slew limit (no torque step);
- the log is complete up to the fault and holds it
(tests/support/faults.py checks these). The router faults (killed, restarted) are in
test_security.py, next to the router."""

from __future__ import annotations

import json
import math
import random
import resource
import signal
import time

import pytest

from omni_hil.recording import logs, schemas
from omni_hil.protocol import wire
from tests.support.cli import run_cli
from tests.support.config import TOLERANT as STALE   # this VM's stalls; the faults below are longer
from tests.support.faults import assert_rearm_without_a_step, assert_zero_after, stop_and_read_log, torque_on
from tests.support.harness import start_running

pytestmark = pytest.mark.process


def _latched_at(status: dict) -> float:
    """When the daemon latched its fault (monotonic s), plus 1 ms: a cycle that had the
    lock at that moment may still send its command just after."""
    return status["faults"][-1]["t_mono_s"] + 0.001


def test_sigstop_of_the_daemon_past_the_ride_through_zeroes_the_device_and_faults_on_sigcont(loop):
    h = loop(**STALE)
    watcher = h.watch_states()
    start_running(h)
    daemon = h.procs[0]
    t_stop = time.monotonic()
    daemon.send_signal(signal.SIGSTOP)
    time.sleep(0.4)                                   # past daemon.ride_through_s (0.25 s)
    during = watcher.since(t_stop + h.cfg.device.watchdog_periods * h.period_s + 0.1)
    assert during and all(m.flags & wire.FLAG_WATCHDOG and not torque_on(m) for _, m in during)
    daemon.send_signal(signal.SIGCONT)
    st = h.wait_status(lambda s: s["mode"] == "FAULT", timeout_s=5.0, what="FAULT after SIGCONT")
    reason = st["fault"]
    assert reason in ("stale_input", "stall_not_recovered"), st["faults"]
    assert_zero_after(watcher, _latched_at(st), settle_s=0.3)
    assert_rearm_without_a_step(h, watcher)
    stop_and_read_log(h, reason)


def test_sigstop_of_the_emulator_past_the_ride_through_faults_the_daemon_and_the_resumed_device_gets_no_torque(loop):
    h = loop(**STALE)
    watcher = h.watch_states()
    emu = start_running(h)
    emu.send_signal(signal.SIGSTOP)
    st = h.wait_status(lambda s: s["mode"] == "FAULT", timeout_s=5.0, what="FAULT")
    assert st["fault"] == "stale_input"
    time.sleep(0.5)
    t_cont = time.monotonic()
    emu.send_signal(signal.SIGCONT)
    time.sleep(0.5)
    # The stop may have caught the device between applying a period's torque and publishing
    # its state: that state (or one queued in its Zenoh thread) arrives after SIGCONT and
    # honestly reports the period before the stop. The first period after the resume is the
    # one where the pacer skips the ticks the stop took: a jump in sequence.
    states = watcher.since(0.0)
    i0 = next(i for i, (ts, _) in enumerate(states) if ts >= t_cont)
    jump = next(i for i in range(max(i0, 1), len(states)) if states[i][1].seq - states[i - 1][1].seq > 1)
    assert jump - i0 <= 2, "more than two states of the stopped device were in flight"
    resumed = states[jump:]
    assert len(resumed) > 10
    # its last command went stale while it was stopped: the device's own watchdog zeroes it
    assert not any(torque_on(m) for _, m in resumed)
    t_fault = _latched_at(st)
    assert_zero_after(watcher, t_fault, settle_s=max(0.3, resumed[0][0] - t_fault))
    assert_rearm_without_a_step(h, watcher)
    stop_and_read_log(h, "stale_input")


@pytest.mark.parametrize("who, stop_s", [("daemon", 0.03), ("daemon", 0.1), ("emulator", 0.03), ("emulator", 0.1)])
def test_a_short_stop_is_ridden_through(loop, who, stop_s):
    """SIGSTOP of the daemon or of the emulator for 30 or 100 ms, the default config (15 ms
    is stale, the device zeroes after 30 ms): the daemon stays RUNNING and counts the stall,
    the device never applies a stale command nor a torque step beyond the slew limit, 2 s
    later the arm tracks within 0.1 mm of how it did before the stop, and the log replays
    exactly. After 100 ms the arm has fallen for 70 ms (a stop of the daemon) and is caught
    (docs/timing.md "Timing on shared machines: stalls"; in-process, test_sim.py)."""
    h = loop()
    watcher = h.watch_states()
    emu = start_running(h)
    proc = h.procs[0] if who == "daemon" else emu
    time.sleep(2.0)
    t_stop = time.monotonic()
    proc.send_signal(signal.SIGSTOP)
    time.sleep(stop_s)
    proc.send_signal(signal.SIGCONT)
    time.sleep(2.2)
    st = h.status()
    assert st["mode"] == "RUNNING", st["faults"]
    assert st["stalls"]["count"] >= 1, st["stalls"]
    period = h.cfg.loop.period_ns
    states = [m for ts, m in watcher.since(t_stop - 1.0)]
    watchdog = h.cfg.device.watchdog_periods
    # a torque applied answers a state at most the watchdog old (seq steps are periods)
    assert all(m.seq - m.applied_cmd_seq <= watchdog + 1 for m in states if torque_on(m)), "a stale torque"
    # the torque the device applied, state by state: never a step up beyond the slew limit
    cmds = {m.answers_seq: m for _, m in watcher.commands_since(t_stop - 1.0)}
    slew = [s * period * 1e-9 for s in h.cfg.safety.slew_limit_nm_per_s]
    # (zero under WATCHDOG; unknown: a command this test did not see)
    applied = [(cmds[m.applied_cmd_seq].torque_nm if m.applied_cmd_seq in cmds else None) if torque_on(m)
               else (0.0, 0.0, 0.0) for m in states]
    steps = [max(abs(b[i] - a[i]) - slew[i] for i in range(3))
             for a, b in zip(applied, applied[1:]) if a is not None and b is not None and any(b)]
    assert max(steps) <= 1e-9, f"a torque step {max(steps):.4f} N·m beyond the slew limit"
    summary = stop_and_read_log(h, "", daemon=h.procs[0], fault_expected=False)
    assert summary["stalls"]["count"] >= 1
    (path,) = sorted((h.tmp / "out").glob("*.mcap"))
    # the error by receive time (the daemon's monotonic clock is this test's)
    errs = [(m["timing"]["rx_ns"] * 1e-9, math.sqrt(sum(e * e for e in m["e_m"])))
            for topic, _, data in logs.iter_messages(logs.read_info(path), [schemas.TOPIC_CYCLE])
            for m in [json.loads(data)]]
    before = max(e for t, e in errs if t_stop - 0.5 <= t <= t_stop)
    after = [e for t, e in errs if t >= t_stop + stop_s + 2.0]
    assert after and max(after) <= before + 1e-4, (before, max(after))   # within 0.1 mm of before
    # and the log replays exactly, the stall's decisions and the torques from zero included
    res = run_cli("omni_hil.cli", "replay", str(path), "--check")
    assert res.returncode == 0 and "decisions identical" in res.stdout, res.stdout + res.stderr


def _running_with_a_second_state_publisher(h):
    """The loop RUNNING, a watcher, and a second publisher on the state key (connected to
    the daemon's listener): what puts the injected samples in. Returns (watcher, put, codec)."""
    watcher = h.watch_states()
    start_running(h)
    keys = wire.keys(h.cfg.transport.key_prefix, h.cfg.transport.device_id)
    codec = wire.Codec.from_config(h.cfg)
    return watcher, h.publisher(keys.state, h.cfg.transport.daemon.listen), codec


def test_a_burst_of_duplicated_and_reordered_states_is_never_answered_and_faults(loop):
    h = loop(**STALE)
    watcher, put, codec = _running_with_a_second_state_publisher(h)
    recent = [m for _, m in watcher.since(time.monotonic() - 0.3)][-20:]
    burst = recent + recent[::-1] + random.Random(3).sample(recent, len(recent))
    for m in burst:
        put(codec.encode_state(m))
    st = h.wait_status(lambda s: s["mode"] == "FAULT", timeout_s=5.0, what="FAULT")
    assert st["fault"] == "out_of_order_samples"
    assert st["rejected"].get("old_seq", 0) > h.cfg.daemon.max_out_of_order_samples
    answered = [m.answers_seq for _, m in watcher.commands_since(0.0) if m.enable]
    assert len(answered) == len(set(answered)), "a state was answered twice with torque"
    time.sleep(0.8)
    assert_zero_after(watcher, _latched_at(st), settle_s=0.3)
    assert_rearm_without_a_step(h, watcher)
    stop_and_read_log(h, "out_of_order_samples")


def _limit_file_size(limit: int):
    def set_limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return set_limit


@pytest.mark.parametrize("policy", ["continue", "stop"])
def test_a_full_disk_while_recording_follows_the_policy_and_never_hangs(loop, policy):
    # The daemon's files may not grow past 300 kB (RLIMIT_FSIZE): about 5 s of recording.
    # writer_sched normal: the test needs the writer to reach the limit, and under SCHED_IDLE
    # on a saturated host it got no CPU at all (records dropped, the file never grew)
    h = loop(recording__on_write_error=policy, recording__chunk_interval_s=0.2, recording__writer_sched="normal", **STALE)
    watcher = h.watch_states()
    h.start_daemon(preexec_fn=_limit_file_size(300_000))
    h.start_emulator()
    h.wait_status(lambda s: s["link_up"], what="link up")
    assert h.ctl("enable")["ok"]
    st = h.wait_status(lambda s: (s["recording"] or {}).get("error") is not None, timeout_s=60.0,
                       what="the recording to fail")
    assert "I/O error" in st["recording"]["error"] and "stopped at 300000 bytes" in st["recording"]["error"]
    time.sleep(1.0)
    st = h.status()
    if policy == "stop":
        assert st["mode"] == "FAULT" and st["fault"] == "recording_failed"
        t_fault = next(f["t_mono_s"] for f in st["faults"] if f["reason"] == "recording_failed")
        assert_zero_after(watcher, t_fault, settle_s=0.3)
    else:
        assert st["mode"] == "RUNNING", st["faults"]    # the arm is controlled, unrecorded
        assert any(torque_on(m) for _, m in watcher.since(time.monotonic() - 0.3))
    daemon = h.procs[0]
    daemon.send_signal(signal.SIGTERM)
    assert daemon.wait(timeout=15) == 0                 # no hang on the failed writer
    summary = json.loads((h.tmp / "out" / "summary.json").read_text())
    assert "stopped at 300000 bytes" in summary["recording"]["error"]
    (path,) = sorted((h.tmp / "out").glob("*.mcap"))
    info = logs.read_info(path)
    n = sum(1 for _ in logs.iter_messages(info, [schemas.TOPIC_IO]))
    assert info.truncated and n > 100                   # readable up to the last chunk written


def test_sigterm_at_a_random_moment_always_leaves_a_complete_log(loop):
    """Five daemons, each stopped at a random moment: before the device is there, while
    IDLE, while running. Each exits 0 with a finished MCAP (summary and index)."""
    from mcap.reader import make_reader

    h = loop(**STALE)
    h.start_emulator()
    rng = random.Random(20261214)
    for i in range(5):
        out = h.tmp / f"out{i}"
        d = h.start_daemon("--out", str(out))   # the later --out wins
        time.sleep(rng.uniform(0.0, 2.5))
        if rng.random() < 0.6:
            try:
                h.ctl("enable")
            except Exception:
                pass   # not up yet: that is one of the moments
            time.sleep(rng.uniform(0.0, 1.0))
        d.send_signal(signal.SIGTERM)
        rc = d.wait(timeout=15)
        files = sorted(out.glob("*.mcap"))
        if rc == -signal.SIGTERM:   # still importing: the default action, before any file existed
            assert not files
            continue
        assert rc == 0 and len(files) == 1, (rc, files)
        with open(files[0], "rb") as f:
            reader = make_reader(f)
            assert reader.get_summary() is not None, f"{files[0]} has no summary"
            sum(1 for _ in reader.iter_messages())
        assert (out / "summary.json").is_file()
