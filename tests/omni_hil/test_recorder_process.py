"""The daemon's recorder process (omni_hil/recording/recorder_process.py), driven from the test as the
daemon drives it: real child process, real pipe, real MCAP files read back."""

from __future__ import annotations

import json
import os
import signal

import pytest

from omni_hil.config import with_overrides
from omni_hil.recording import logs, schemas
from omni_hil.tools import sim
from omni_hil.recording.recorder_process import RecorderProcess

pytestmark = pytest.mark.process


def _records(cfg, n_s: float = 1.0) -> list[tuple]:
    """Real cycle records, as the sim hands them to a recorder."""
    items: list[tuple] = []

    class Capture:
        def cycle(self, *args):
            items.append(args)

    sim.run(cfg, n_s, recorder=Capture())
    return items


@pytest.mark.parametrize("batch", [1, 7])     # 7: the last batch is not full, and close writes it
def test_every_record_reaches_the_file_and_the_counters_say_so(cfg, tmp_path, batch):
    items = _records(cfg)
    assert len(items) % batch or batch == 1
    cfg = with_overrides(cfg, {"recording.batch_records": batch})
    rec = RecorderProcess(cfg, tmp_path, "p", "daemon")
    for args in items:
        rec.cycle(*args)
    rec.event(items[-1][1], schemas.LOG_INFO, "a line")
    c = rec.close()
    assert c["error"] is None and c["records_dropped"] == 0
    assert c["records_enqueued"] == len(items) + 1
    (path,) = [tmp_path / "p.mcap"]
    assert c["files"] == [str(path)]
    info = logs.read_info(path)
    assert not info.truncated
    seqs = [json.loads(d)["seq"] for _, _, d in logs.iter_messages(info, [schemas.TOPIC_CYCLE])]
    assert seqs == [a[0] for a in items]
    assert rec.close() == c                       # twice is fine


@pytest.mark.parametrize("batch", [1, 10])    # 10: frames over PIPE_BUF, dropped whole; one taken in part finishes later
def test_a_recorder_that_falls_behind_drops_and_counts_and_never_blocks_the_loop(cfg, tmp_path, batch):
    """The child stopped (SIGSTOP): the pipe fills, the loop's puts drop and count, and go on
    dropping without ever waiting; a frame the pipe took in part is finished later, so the
    file still reads back whole, every record that was not dropped in it."""
    items = _records(cfg, 2.0)
    cfg = with_overrides(cfg, {"recording.batch_records": batch})
    rec = RecorderProcess(cfg, tmp_path, "s", "daemon")
    os.kill(rec._proc.pid, signal.SIGSTOP)
    try:
        n = 0
        while rec.dropped == 0 and n < 200_000:   # ~1 MiB of pipe: a few thousand records
            rec.cycle(*items[n % len(items)])
            n += 1
        assert rec.dropped > 0, "the pipe never filled"
        for _ in range(1000):                     # a full pipe: these return at once, dropped
            rec.cycle(*items[n % len(items)])
            n += 1
    finally:
        os.kill(rec._proc.pid, signal.SIGCONT)
    c = rec.close()
    assert c["records_enqueued"] + c["records_dropped"] == n
    assert c["records_dropped"] % batch == 0 or batch == 1     # a batch goes whole or not at all
    assert c["messages_written"] >= c["records_enqueued"]     # each cycle record is at least one message
    assert c["error"] is None
    info = logs.read_info(tmp_path / "s.mcap")
    assert not info.truncated
    assert sum(1 for _ in logs.iter_messages(info, [schemas.TOPIC_IO])) == c["records_enqueued"]


def _half_sent(cfg, tmp_path, monkeypatch, stem: str, n: int, then=lambda rec: None):
    """A recorder on a one-page pipe (frames of 10 records take two or more pages), its
    child stopped while the loop hands it the first n records: the first frame goes in
    part, and its rest waits in the loop's process. ``then(rec)`` runs before the child
    goes on. Returns the recorder and the records."""
    from omni_hil.recording import recorder_process

    monkeypatch.setattr(recorder_process, "PIPE_BYTES", 4096)
    items = _records(cfg, 1.0)
    rec = RecorderProcess(with_overrides(cfg, {"recording.batch_records": 10}), tmp_path, stem, "daemon")
    os.kill(rec._proc.pid, signal.SIGSTOP)
    try:
        for args in items[:n]:
            rec.cycle(*args)
        assert len(rec._rest) > 0, "no frame went in part"
        then(rec)
    finally:
        os.kill(rec._proc.pid, signal.SIGCONT)
    return rec, items


def test_a_frame_the_pipe_takes_in_part_is_finished_later_and_the_loop_never_waits(cfg, tmp_path, monkeypatch):
    """Every frame goes in part. Its rest goes first at a later write (new records dropped
    until then); the file reads back whole."""
    def dropped_meanwhile(rec):
        assert rec.dropped == 40 and rec.enqueued == 10      # the first batch in part, the rest dropped

    rec, items = _half_sent(cfg, tmp_path, monkeypatch, "p", 50, dropped_meanwhile)
    for args in items[50:]:
        rec.cycle(*args)
    c = rec.close()
    assert c["error"] is None and c["records_enqueued"] + c["records_dropped"] == len(items)
    info = logs.read_info(tmp_path / "p.mcap")
    assert not info.truncated
    assert sum(1 for _ in logs.iter_messages(info, [schemas.TOPIC_IO])) == c["records_enqueued"] >= 10


def test_a_daemon_gone_with_a_frame_half_sent_leaves_a_finished_file(cfg, tmp_path, monkeypatch):
    """The daemon's end of the pipe closes (a kill -9) while the rest of a frame waits on
    its side: the child reads a frame cut short as the end, and finishes the file."""
    rec, _ = _half_sent(cfg, tmp_path, monkeypatch, "k", 10,
                        lambda rec: rec._proc.stdin.close())   # as a kill -9 of the daemon would: the rest never goes
    c = rec.close()
    assert c["error"] is None, c
    assert not logs.read_info(tmp_path / "k.mcap").truncated


def test_an_unwritable_place_fails_at_start_with_the_os_reason(cfg, tmp_path):
    """In the daemon's process, before the link opens (cmd_run prints 'cannot record to')."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(OSError) as exc:
        RecorderProcess(cfg, blocker / "out", "x", "daemon")     # a directory inside a file: even root cannot
    assert exc.value.strerror and "directory" in exc.value.strerror.lower()


def test_a_recorder_process_that_dies_is_an_error_the_loop_sees(cfg, tmp_path):
    items = _records(cfg, 0.2)
    rec = RecorderProcess(cfg, tmp_path, "d", "daemon")
    rec.cycle(*items[0])
    rec._proc.kill()
    rec._proc.wait()
    for args in items[1:]:
        rec.cycle(*args)
    assert rec.error is not None and "recorder process" in rec.error
    c = rec.close()
    assert c["error"] is not None and c["records_dropped"] >= 1


def _thread_policies(pid: int) -> dict[int, tuple[int, int]]:
    """(scheduling policy, nice) of each thread of process pid."""
    out = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(t)] = (os.sched_getscheduler(int(t)), os.getpriority(os.PRIO_PROCESS, int(t)))
        except OSError:
            pass                                  # a thread that ended meanwhile
    return out


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
@pytest.mark.parametrize("sched", ["idle", "normal"])
def test_once_started_every_thread_of_the_recorder_yields(cfg, tmp_path, sched):
    """Once its file is open, every thread the child has, the writer's among them, takes
    recording.writer_sched (idle) or the nice of writer_nice (normal): the policy is per
    thread, and the writer starts before the child yields. (That the file is opened at the
    daemon's priority, before the yield, is not checked here: it is seen as a start time on
    a busy host, 22 s before and 0.9 s after, which a test cannot assert.)"""
    import time

    cfg = with_overrides(cfg, {"recording.writer_sched": sched, "recording.writer_nice": 7})
    rec = RecorderProcess(cfg, tmp_path, "p", "daemon")
    try:
        want = (os.SCHED_IDLE, os.getpriority(os.PRIO_PROCESS, 0)) if sched == "idle" else \
            (os.SCHED_OTHER, min(19, os.getpriority(os.PRIO_PROCESS, 0) + 7))
        for _ in range(100):                      # the child yields right after its first report
            got = _thread_policies(rec._proc.pid)
            if len(got) > 1 and all(v == want for v in got.values()):
                break
            time.sleep(0.05)
        assert len(got) > 1 and all(v == want for v in got.values()), (want, got)
    finally:
        c = rec.close()
    assert c["error"] is None
