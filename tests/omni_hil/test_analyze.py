"""``omni-hil analyze`` on the logs of each kind, in process: a daemon's (the runner on the
in-memory transport with the test's clock, recorded as ``omni-hil run`` records), a sim's
and a what-if replay's; what it prints, writes and draws for each."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from omni_hil import cli
from omni_hil.control.metrics import format_timing
from omni_hil.daemon.memory_port import MemoryPort
from omni_hil.daemon.runner import Daemon, publish_status
from omni_hil.protocol import wire
from omni_hil.recording.recorder import Recorder
from omni_hil.tools import sim
from omni_hil.tools.analyze import analyze
from omni_hil.tools.replay import replay

MS = 1_000_000
STILL = (0, -620, -1194)          # the paper's θ(0) in counts
STALL_MS = 60                     # past the default's stale threshold (2.5 periods), within its ride-through


def _daemon_log(cfg, out: Path) -> tuple[Path, dict]:
    """A daemon's run: enable, RUNNING, one stall ridden through, its status, the stop;
    the log and the daemon's summary."""
    now = [1_000 * MS]
    d = Daemon(cfg, clock=lambda: now[0])
    port = MemoryPort()
    d.attach(port, prepare=lambda: None)
    d.rec = Recorder(cfg, out, "run", "daemon")
    codec, period = wire.Codec.from_config(cfg), cfg.loop.period_ns
    seq, answered = [-1], [wire.NO_SEQ]

    def state(after_ns: int = period, skip: int = 0) -> None:
        seq[0] += 1 + skip
        now[0] += after_ns
        ap = answered[0]
        m = wire.StateMsg(seq[0], seq[0] * period, STILL, 0, 0, 0, ap, 200_000 if ap != wire.NO_SEQ else -1, 0, 0)
        n = len(port.commands)
        port.state(codec.encode_state(m), now[0])
        if len(port.commands) > n:
            answered[0] = codec.decode_command(port.commands[-1]).answers_seq

    state()
    port.request("enable")
    d.serve_ctl(now[0])
    for _ in range(100):
        state()
    assert d.core.modes.mode.value == "RUNNING"
    state(after_ns=STALL_MS * MS, skip=STALL_MS * MS // period - 1)
    for _ in range(50):
        state()
    publish_status(d.status(now[0]), now[0], port, d.rec, d.notify)
    d.journal.input("stop", now[0], b"", d.core.stop(now[0]))
    files = d.rec.close()["files"]
    return Path(files[0]), d.summary()


@pytest.fixture
def sim_log_in_process(cfg, tmp_path) -> Path:
    rec = Recorder(cfg, tmp_path / "sim", "sim", "sim")
    try:
        sim.run(cfg, 1.0, recorder=rec)
    finally:
        rec.close()
    return tmp_path / "sim" / "sim.mcap"


def test_a_daemon_logs_timing_is_the_summarys_gap_and_stalls_included(cfg, tmp_path, capsys):
    """The largest sample gap and the stalls come from the daemon's status in the log
    (they printed "—" though summary.json had them)."""
    log, summary = _daemon_log(cfg, tmp_path / "run")
    assert summary["stalls"]["count"] == 1 and summary["max_sample_gap_ms"] == pytest.approx(STALL_MS)
    m = analyze(log, tmp_path / "a", show_progress=False)
    for key in ("max_sample_gap_ms", "stalls", "deadline_misses", "seq_gaps"):
        assert m[key] == summary[key], key
    assert json.loads((tmp_path / "a" / "metrics.json").read_text())["stalls"] == summary["stalls"]
    assert format_timing(m) == format_timing(summary)
    assert "largest sample gap        60.0 ms" in format_timing(m)
    assert (tmp_path / "a" / "timing.png").is_file() and m["figures_not_drawn"] == {}


def test_a_sim_log_draws_no_timing_figure_and_says_why(sim_log_in_process, tmp_path):
    """A sim has no wall-clock timing: timing.png was two empty plots."""
    m = analyze(sim_log_in_process, tmp_path / "a", show_progress=False)
    assert not (tmp_path / "a" / "timing.png").exists()
    assert sorted(Path(p).name for p in m["figures"]) == ["fig3_error.png", "fig4_trajectory.png",
                                                          "fig5_torque.png", "fig6_phi_hat.png"]
    written = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert "no wall-clock timing in a sim log" in written["figures_not_drawn"]["timing.png"]
    assert written["deadline_misses"] is None


def test_a_what_if_replay_has_no_deadline(cfg_with, sim_log_in_process, tmp_path):
    """An open-loop replay ran against no deadline: a dash, not 0 misses."""
    what_if = cfg_with(controller__robust_adaptive__torque_unit_nm=0.02)
    rec = Recorder(what_if, tmp_path / "w", "whatif", "replay")
    try:
        replay(sim_log_in_process, config=what_if, recorder=rec)
    finally:
        rec.close()
    m = analyze(tmp_path / "w" / "whatif.mcap", tmp_path / "a", show_progress=False)
    assert m["kind"] == "replay" and m["deadline_misses"] is None
    assert "  deadline misses           —" in format_timing(m).splitlines()
    assert not (tmp_path / "a" / "timing.png").exists()


def test_the_progress_bar_leaves_stdout_alone(sim_log_in_process, tmp_path, capsys):
    """With the bar on and stderr no terminal, no bar at all; the output starts with its
    first line (a bar drawn on stdout left a blank line there)."""
    assert cli.main(["analyze", str(sim_log_in_process), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"omni-hil analyze: {sim_log_in_process}", out[:200]
    assert "omni-hil analyze: no timing.png: " in out and "no wall-clock timing in a sim log" in out
