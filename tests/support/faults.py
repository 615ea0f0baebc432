"""What every injected fault must leave behind, checked on a running LoopHarness (the
fault tests of test_faults.py, and the router's in test_security.py):
- the daemon answers with zero torque (enable off), the device applies none once settled;
- nothing moves until reset and enable, and the re-armed run starts from zero torque,
  within the slew limit (no torque step);
- the log is complete up to the fault and holds it."""

from __future__ import annotations

import json
import signal
import time

from omni_hil.protocol import wire
from omni_hil.recording import logs, schemas


def torque_on(m: wire.StateMsg) -> bool:
    return bool(m.flags & wire.FLAG_TORQUE_ON)


def assert_zero_after(watcher, t_fault_mono: float, settle_s: float) -> None:
    """Every command the daemon sent after the fault is zero and disabled; the device
    applies no torque once settle_s has passed (waits until there are states that late)."""
    time.sleep(max(0.0, t_fault_mono + settle_s + 0.3 - time.monotonic()))
    cmds = [m for _, m in watcher.commands_since(0.0) if m.daemon_time_ns * 1e-9 > t_fault_mono]
    assert cmds, "no command seen after the fault"
    assert all(not m.enable and m.torque_nm == (0.0, 0.0, 0.0) for m in cmds)
    late = watcher.since(t_fault_mono + settle_s)
    assert late and not any(torque_on(m) for _, m in late), "the device kept applying torque"


def assert_rearm_without_a_step(h, watcher) -> None:
    """Stays FAULT until reset; after reset and enable the first enabled command is zero
    and each next one within the slew limit of the one before."""
    time.sleep(0.3)
    assert h.status()["mode"] == "FAULT"
    assert h.ctl("enable")["ok"] is False
    assert h.ctl("reset")["ok"]
    t_arm = time.monotonic()
    assert h.ctl("enable")["ok"]
    h.wait_status(lambda s: s["mode"] in ("RUNNING", "FAULT") and s["cycles_this_run"] > 20, what="re-armed")
    enabled = [m for ts, m in watcher.commands_since(t_arm) if m.enable]
    assert len(enabled) > 10
    assert enabled[0].torque_nm == (0.0, 0.0, 0.0), "re-arming gave a torque step"
    slew = h.cfg.safety.slew_limit_nm_per_s
    for a, b in zip(enabled, enabled[1:]):
        dt = (b.answers_seq - a.answers_seq) * h.period_s
        assert all(abs(tb - ta) <= s * dt + 1e-12 for ta, tb, s in zip(a.torque_nm, b.torque_nm, slew))


def stop_and_read_log(h, fault_reason: str, daemon=None, fault_expected: bool = True) -> dict:
    """SIGTERM the daemon (default: the first process started); its log is finished, holds
    the fault as an event, and has a record for every sample the daemon handled, none dropped."""
    daemon = daemon or h.procs[0]
    daemon.send_signal(signal.SIGTERM)
    assert daemon.wait(timeout=15) == 0
    summary = json.loads((h.tmp / "out" / "summary.json").read_text())
    (path,) = sorted((h.tmp / "out").glob("*.mcap"))
    info = logs.read_info(path)
    events, io_seqs = [], []
    for topic, _, data in logs.iter_messages(info, [schemas.TOPIC_LOG, schemas.TOPIC_IO]):
        if topic == schemas.TOPIC_LOG:
            events.append(json.loads(data)["message"])
        else:
            rec = json.loads(data)
            if rec["input"] == "sample" and rec["rejected"] is None:    # not a ctl request, the timer, the stop
                io_seqs.append(rec["seq"])
    assert not info.truncated, info.end_note
    assert summary["recording"]["records_dropped"] == 0
    assert not fault_expected or any("-> FAULT" in e and fault_reason in e for e in events), events
    assert len(io_seqs) == summary["samples_handled"], "a handled sample is missing from the log"
    return summary
