"""The daemon's flight recorder in a process of its own.

Encoding a cycle record and, above all, compressing an MCAP chunk hold the GIL: in the
loop's process a zstd chunk took 0.6-0.9 ms about every 60 records, so at 1 kHz the
state callback waited for the recorder's thread and its reply missed the device's next
tick. Here the loop pays a pickle and one non-blocking write to a pipe (about 10 µs,
after the command has left); the child process runs the same ``Recorder`` under
SCHED_IDLE (``recording.writer_sched``), so it takes only CPU time the loop does not
want. Measured on this 2-core VM at 1 kHz, three 15 s runs each, deadline misses per
10,000 cycles: 367-1288 with the recorder in the loop's process, 255-586 with a niced
child, 161-592 under SCHED_IDLE, 157-500 with recording off (commit c4569c9). The runs
of a shared VM vary widely; the worst run with the child is under half the worst with the
recorder in process.

The loop side never waits: a full pipe drops the record and counts it, as the in-process
queue does. The child reports its counters, its files and a write error about five times
a second on its stdout; the parent reads them on a thread of its own. The child ignores
SIGINT and SIGTERM (the daemon decides when recording ends): it drains and finishes the
file when the parent closes the pipe, and also when the parent dies (kill -9), so a
killed daemon still leaves a complete log up to its last cycle. Only a kill of both
loses the last chunk (``recording.chunk_interval_s``).

Frames on the pipe: a 4-byte little-endian length, then the pickled record tuple (the
same tuples ``RecordIntake`` builds), or a list of them (``recording.batch_records``: at
1 kHz one pickle and one write per batch halve the pickling and wake the child a tenth as
often; a kill -9 of the daemon then loses its unfinished batch too); the first frame is
the child's setup.
"""

from __future__ import annotations

import fcntl
import json
import os
import pickle
import select
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any, BinaryIO

from omni_hil.config import OmniConfig
from omni_hil.recording.recorder import RecordIntake

REPORT_PERIOD_S = 0.2
CHILD_TIMEOUT_S = 60.0        # the child's start, and its drain and finish at close
PIPE_BYTES = 1 << 20          # the pipe's capacity (Linux F_SETPIPE_SZ; the default 64 KiB is 70 ms at 1 kHz)
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)


def _frame(obj: Any) -> bytes:
    data = pickle.dumps(obj, protocol=5)
    return len(data).to_bytes(4, "little") + data


class RecorderProcess(RecordIntake):
    """``Recorder``'s interface (the intake, ``files``, ``dropped``, ``error``,
    ``counters``, ``close``) over a child process that runs one."""

    def __init__(self, cfg: OmniConfig, out_dir: Path, stem: str, kind: str,
                 log_time_offset_ns: int = 0, live: bool = False):
        self.enqueued = 0
        self._dropped_here = 0            # the pipe was full, or the child gone
        self._child: dict[str, Any] = {"files": [], "records_dropped": 0, "messages_written": 0, "error": None}
        self._error_here: str | None = None
        self._finished = False            # the child's final report came: the file is finished
        self._done = threading.Event()
        self._lock = threading.Lock()     # the loop's thread and the main thread both put
        self._batch_size = cfg.recording.batch_records
        self._batch: list[tuple] = []     # records not yet written (batch_records > 1)
        self._rest = memoryview(b"")      # the part of a frame the pipe has not taken yet
        self._proc = subprocess.Popen([sys.executable, "-m", "omni_hil.recording.recorder_process"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._fd = self._proc.stdin.fileno()
        try:
            self._proc.stdin.write(_frame({"config": cfg.model_dump(mode="json"), "out_dir": str(out_dir),
                                           "stem": stem, "kind": kind, "offset_ns": log_time_offset_ns,
                                           "live": live}))
            self._proc.stdin.flush()
            first = self._read_report(CHILD_TIMEOUT_S)
        except BaseException:
            self._kill()
            raise
        if first is None or "start_error" in first:
            self._kill()
            if first is None:
                raise OSError(0, f"the recorder process did not start (exit code {self._proc.returncode})")
            e = first["start_error"]
            raise OSError(e["errno"], e["strerror"], e["filename"])
        self._child.update(first)
        os.set_blocking(self._fd, False)
        try:
            fcntl.fcntl(self._fd, _F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass                          # a smaller pipe drops sooner; the counters say so
        self._reader = threading.Thread(target=self._read_reports, name="recorder-reports", daemon=True)
        self._reader.start()

    # ------------------------------------------------------------ loop side
    def _put(self, item: tuple) -> None:
        if self.error is not None:
            self._dropped_here += 1
            return
        if self._batch_size == 1:
            frame = _frame(item)
            with self._lock:
                self._write(frame, 1)
            return
        with self._lock:
            self._batch.append(item)
            if len(self._batch) >= self._batch_size:
                self._flush()

    def _flush(self) -> None:
        """The pending batch as one frame (a list of records). Holds the lock."""
        if self._batch:
            batch, self._batch = self._batch, []
            self._write(_frame(batch), len(batch))

    def _write(self, frame: bytes, records: int) -> None:
        """One frame of `records` records into the pipe, or all of them dropped. Holds the lock.

        A frame over PIPE_BUF may go in part (the pipe counts its room in pages, so no byte
        count says beforehand whether it fits). Its rest waits here, and goes first, before
        any new frame, at the next write; until it has gone whole, new records are dropped
        and counted. So the stream stays whole and the loop never waits for the child."""
        if self._rest and not self._send_rest():
            self._dropped_here += records       # the child is behind: the rest still waits
            return
        try:
            n = os.write(self._fd, frame)
        except BlockingIOError:
            self._dropped_here += records   # the pipe is full: the child is behind
            return
        except (OSError, ValueError):     # the child is gone (EPIPE), or the pipe closed
            self._dropped_here += records
            self._error_here = self._error_here or self._gone()
            return
        if n < len(frame):
            self._rest = memoryview(frame)[n:]
        self.enqueued += records

    def _send_rest(self) -> bool:
        """More of a frame the pipe took in part; True once all of it is in."""
        while self._rest:
            try:
                self._rest = self._rest[os.write(self._fd, self._rest):]
            except BlockingIOError:
                return False
            except (OSError, ValueError):     # the child is gone: its records (counted as
                self._rest = memoryview(b"")  # enqueued) are lost with it, as the error says
                self._error_here = self._error_here or self._gone()
                return False
        return True

    # ------------------------------------------------------------ what the child says
    def _read_report(self, timeout_s: float) -> dict[str, Any] | None:
        out = self._proc.stdout
        assert out is not None
        ready, _, _ = select.select([out], [], [], timeout_s)
        line = out.readline() if ready else b""
        return json.loads(line) if line else None

    def _read_reports(self) -> None:
        out = self._proc.stdout
        assert out is not None
        for line in out:
            try:
                msg = json.loads(line)
            except ValueError:
                continue                  # not a report (the child keeps its stdout for them alone)
            if "final" in msg:
                self._child.update(msg["final"])
                self._finished = True
            else:
                self._child.update(msg)
        self._done.set()

    def _gone(self) -> str:
        code = self._proc.poll()
        return f"the recorder process exited (code {code})" if code is not None else "the recorder process stopped reading"

    @property
    def files(self) -> list[Path]:
        return [Path(p) for p in self._child["files"]]

    @property
    def dropped(self) -> int:
        return self._child["records_dropped"] + self._dropped_here

    @property
    def error(self) -> str | None:
        return self._error_here or self._child["error"]

    def counters(self) -> dict[str, Any]:
        return {"files": [str(p) for p in self._child["files"]], "records_enqueued": self.enqueued,
                "records_dropped": self.dropped, "messages_written": self._child["messages_written"],
                "error": self.error}

    # ------------------------------------------------------------ end
    def close(self) -> dict[str, Any]:
        """Close the pipe; the child drains, finishes the file and reports. Safe to call twice."""
        with self._lock:
            if self._proc.stdin is not None and not self._proc.stdin.closed:
                if self._error_here is None:           # the child reads: the rest of a frame goes
                    os.set_blocking(self._fd, True)    # whole (and, without an error, the last batch),
                    self._send_rest()                  # however full the pipe
                    if self.error is None:
                        self._flush()
                try:
                    self._proc.stdin.close()
                except OSError:
                    pass
        self._done.wait(CHILD_TIMEOUT_S)
        try:
            self._proc.wait(timeout=CHILD_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._kill()
        if not self._finished and self._error_here is None:
            self._error_here = f"the recorder process ended without finishing the log (code {self._proc.returncode})"
        return self.counters()

    def _kill(self) -> None:
        self._proc.kill()
        self._proc.wait()


# ---------------------------------------------------------------- the child
def _read_frame(inp: BinaryIO) -> Any:
    """The next frame, or None at the end of the stream. A frame cut short is its end too:
    the daemon was killed (or closed on an error) with the rest of a frame still waiting on
    its side (RecorderProcess._write), and the file is finished with what came whole."""
    head = inp.read(4)
    if len(head) < 4:
        return None
    size = int.from_bytes(head, "little")
    data = inp.read(size)
    return pickle.loads(data) if data and len(data) == size else None


def _threads() -> list[int]:
    """This process's thread ids (a scheduling policy and a nice value are per thread on
    Linux); [0], the calling thread, where /proc is not there."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def _yield_to_the_loop(sched: str, nice: int) -> None:
    """SCHED_IDLE: the writer runs on CPU time nothing else wants, and any loop thread that
    wakes preempts it at once; "normal": niced by ``nice``. Refused (not Linux): niced.
    Applied to every thread the process has by then (the writer's among them); threads
    started later inherit it."""
    if sched == "idle" and hasattr(os, "SCHED_IDLE"):
        try:
            for tid in _threads():
                try:
                    os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
                except ProcessLookupError:
                    pass                  # a thread that ended meanwhile
            return
        except OSError:
            pass                          # refused (EPERM, EINVAL): niced instead
    for tid in _threads():
        try:
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
        except OSError:
            pass                          # a thread that ended meanwhile


def _finish_at_normal_priority() -> None:
    """The loop is over (the daemon closed the pipe, or died): the rest of the file is
    written at normal priority where the OS lets this process back (root, or RLIMIT_NICE),
    so that on a busy host it takes seconds, not what idle CPU time is left. Refused
    elsewhere, and then it is written as before."""
    if not hasattr(os, "SCHED_OTHER"):
        return
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def child_main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the daemon ends the recording, not a signal
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from omni_hil.config import config_from_dict
    from omni_hil.recording.recorder import Recorder

    # reports go to the original stdout; anything else a library prints goes to stderr
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    inp = sys.stdin.buffer
    write_lock = threading.Lock()

    def report(msg: dict[str, Any]) -> None:
        with write_lock:
            try:
                out.write(json.dumps(msg).encode() + b"\n")
                out.flush()
            except OSError:
                pass                      # the daemon is gone: finish the file all the same

    setup = _read_frame(inp)
    if setup is None:
        return 1
    cfg = config_from_dict(setup["config"], source="the daemon's config")
    # The file is opened at normal priority and only then does the process yield: the
    # daemon waits for this first report before it opens its link, and under SCHED_IDLE on
    # a busy host the start took 22 s where it takes 0.7 s (issue 26: links that took over
    # 20 s to come up).
    try:
        rec = Recorder(cfg, Path(setup["out_dir"]), setup["stem"], setup["kind"],
                       log_time_offset_ns=setup["offset_ns"], live=setup["live"])
    except OSError as exc:
        report({"start_error": {"errno": exc.errno, "strerror": exc.strerror or str(exc), "filename": exc.filename}})
        return 1
    stop = threading.Event()

    def reporter() -> None:
        while not stop.wait(REPORT_PERIOD_S):
            report(rec.counters())

    report(rec.counters())
    _yield_to_the_loop(cfg.recording.writer_sched, cfg.recording.writer_nice)
    t = threading.Thread(target=reporter, name="reports", daemon=True)
    t.start()
    while (item := _read_frame(inp)) is not None:
        if type(item) is list:            # a batch (recording.batch_records)
            for one in item:
                rec.put(one)
        else:
            rec.put(item)
    _finish_at_normal_priority()
    stop.set()
    t.join()
    report({"final": rec.close()})
    return 0


if __name__ == "__main__":
    sys.exit(child_main())
