"""The MCAP flight recorder. The control loop never waits for it.

The loop hands each cycle over as a tuple of references (no encoding, no IO) to a bounded
deque; a full deque drops the record and counts it. Three parts, each testable alone:

* ``RecordEncoder``: a record tuple -> the (topic, log time, bytes) messages it becomes
  (omni_hil.recording.schemas); pure, no IO.
* ``McapSink``: the foxglove-sdk channels those messages are logged on. Its MCAP file is
  written by the SDK (in Rust, ~1 µs a message against ~20 µs for the pure-Python
  writer) and rotates by size or age; each file carries the effective config and the
  software version as MCAP metadata, so every file describes itself. With ``live=True``
  a Foxglove WebSocket server on 127.0.0.1 streams the very same channels.
* ``Recorder``: the queue and the writer thread that feeds the encoder's messages to the
  sink. A chunk is closed at least every ``recording.chunk_interval_s``, so a kill -9
  loses at most that much. ``close`` drains the queue, finishes the file (summary and
  index) and returns the counters.

Reading (replay, analysis, tests) uses the independent ``mcap`` library. A write that
fails (disk full, I/O error) stops the recording and sets ``error``; the loop decides what
that means (``recording.on_write_error``).
"""

from __future__ import annotations

import collections
import platform
import threading
import time
from pathlib import Path
from typing import Any

import foxglove
import orjson
import yaml
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from omni_hil import __version__
from omni_hil.provenance import provenance
from omni_hil.control import laws
from omni_hil.recording import schemas
from omni_hil.config import OmniConfig
from omni_hil.control.cycle import CycleState, Diagnostics

_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}

# record kinds in the queue
_CYCLE, _REJECTED, _EVENT, _STATUS, _INPUT = 0, 1, 2, 3, 4


def metadata(cfg: OmniConfig, kind: str, file_index: int = 0) -> dict[str, dict[str, str]]:
    import mcap
    import numpy

    return {
        "omni_hil.config": {"yaml": yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)},
        "omni_hil.software": {"omni_hil": __version__, "python": platform.python_version(),
                              "numpy": numpy.__version__, "mcap": getattr(mcap, "__version__", "?"),
                              "platform": platform.platform()},
        "omni_hil.run": {"kind": kind, "file_index": str(file_index)},   # 0: the run's first file
        # version, git_commit (from a checkout), config_sha256 (of the config above): as summary.json's
        "omni_hil.provenance": provenance(cfg),
    }


class RecordIntake:
    """The loop's side of a recorder: each call hands one record over, as a tuple of
    references, to ``_put`` (cheap, never blocking, never failing). ``Recorder`` queues it
    for its writer thread; ``recorder_process.RecorderProcess`` sends it to a process of
    its own."""

    def _put(self, item: tuple) -> None:
        raise NotImplementedError

    def cycle(self, seq: int, rx_ns: int, run: int | None, state: bytes, command: bytes,
              diag: Diagnostics | None, ctrl: CycleState | None, compute_ns: int | None,
              latency_ns: int | None, decisions: list[str] | None = None) -> None:
        self._put((_CYCLE, seq, rx_ns, run, state, command, diag, ctrl, compute_ns, latency_ns, decisions))

    def rejected(self, rx_ns: int, payload: bytes, reason: str, decisions: list[str] | None = None) -> None:
        self._put((_REJECTED, rx_ns, payload, reason, decisions))

    def input(self, kind: str, t_ns: int, request: bytes, decisions: list[str]) -> None:
        """A daemon input other than a state (an operator request, the stale timer, the stop)."""
        self._put((_INPUT, kind, t_ns, request, decisions))

    def event(self, t_ns: int, level: int, message: str) -> None:
        self._put((_EVENT, t_ns, level, message))

    def status(self, t_ns: int, status: dict[str, Any]) -> None:
        self._put((_STATUS, t_ns, status))


Message = tuple[str, int, bytes]       # (topic, log time [ns], the message's bytes)


class RecordEncoder:
    """A record tuple (as ``RecordIntake`` builds it) -> the messages it becomes. No IO.

    It keeps what encoding needs between records: the law (which serialises its own state
    in each cycle record), the arm's geometry, the log-time offset, and when the next
    joints and tf messages are due (at most ``recording.viz_rate_hz``)."""

    def __init__(self, cfg: OmniConfig, log_time_offset_ns: int = 0):
        self.offset_ns = log_time_offset_ns
        self._law = laws.make(cfg)
        self._geo = schemas.geometry(cfg)
        self._viz_period_ns = round(1e9 / cfg.recording.viz_rate_hz)
        self._next_viz_ns = 0
        self._by_kind = {_CYCLE: self._cycle, _REJECTED: self._rejected, _INPUT: self._input,
                         _EVENT: self._event, _STATUS: self._status}

    def encode(self, item: tuple) -> list[Message]:
        return self._by_kind[item[0]](item)

    def _cycle(self, item: tuple) -> list[Message]:
        _, seq, rx_ns, run, state, command, diag, ctrl, compute_ns, latency_ns, decisions = item
        t = rx_ns + self.offset_ns
        out = [(schemas.TOPIC_IO, t, schemas.encode_io(seq, rx_ns, run, state, command, None, decisions,
                                                       compute_ns if decisions is not None else None))]
        if diag is not None:
            out.append((schemas.TOPIC_CYCLE, t, schemas.encode_cycle(seq, run, diag, ctrl, rx_ns, compute_ns,
                                                                     latency_ns, self._law)))
            if t >= self._next_viz_ns:
                self._next_viz_ns = t + self._viz_period_ns
                out.append((schemas.TOPIC_JOINTS, t, schemas.encode_joints(t, diag)))
                out.append((schemas.TOPIC_TF, t, schemas.encode_tf(t, self._geo, diag)))
        return out

    def _rejected(self, item: tuple) -> list[Message]:
        _, rx_ns, payload, reason, decisions = item
        return [(schemas.TOPIC_IO, rx_ns + self.offset_ns,
                 schemas.encode_io(-1, rx_ns, None, payload, None, reason, decisions))]

    def _input(self, item: tuple) -> list[Message]:
        _, what, t_ns, request, decisions = item
        return [(schemas.TOPIC_IO, t_ns + self.offset_ns,
                 schemas.encode_io(-1, t_ns, None, b"", None, None, decisions, None, what, request))]

    def _event(self, item: tuple) -> list[Message]:
        _, t_ns, level, message = item
        t = t_ns + self.offset_ns
        return [(schemas.TOPIC_LOG, t, schemas.encode_log(t, level, message))]

    def _status(self, item: tuple) -> list[Message]:
        _, t_ns, status = item
        return [(schemas.TOPIC_STATUS, t_ns + self.offset_ns, orjson.dumps(status))]


class McapSink:
    """Where the messages go: a foxglove-sdk channel per topic, logged to the MCAP file
    ``out_dir/stem.mcap`` (then ``stem-001.mcap`` ... as it rotates by size or age, each
    file with its ``metadata``) and, with ``live``, to a Foxglove WebSocket server on
    127.0.0.1. Opening fails at once (OSError) if the place is not writable."""

    def __init__(self, cfg: OmniConfig, out_dir: Path, stem: str, kind: str, live: bool = False):
        self.cfg = cfg
        self.rcfg = cfg.recording
        self.out_dir = out_dir
        self.stem = stem
        self.kind = kind
        self._ctx = foxglove.Context()
        self._ch = {topic: foxglove.Channel(topic, schema=foxglove.Schema(
                        name=schema["title"], encoding="jsonschema", data=schemas.schema_bytes(schema)),
                        message_encoding="json", context=self._ctx)
                    for topic, schema in schemas.CHANNELS.items()}
        self.server = None
        if live:
            self.server = foxglove.start_server(name=f"omni-hil {cfg.transport.device_id}", host="127.0.0.1",
                                                port=self.rcfg.foxglove_port, context=self._ctx)
        self.files: list[Path] = []
        self.written = 0
        self._writer: foxglove.mcap.MCAPWriter | None = None
        self._file_started = 0.0
        self._rotate_due = False
        out_dir.mkdir(parents=True, exist_ok=True)
        self._open_file()           # fail here, at start, if the path is not writable

    def write(self, messages: list[Message]) -> None:
        if self._rotate_due and messages:
            self._rotate_due = False
            self.finish()
            self._open_file()
        for topic, log_ns, data in messages:
            self._ch[topic].log(data, log_time=log_ns)
            self.written += 1

    def flush(self, now: float) -> None:
        """Close the chunk; if this file is big or old enough, the next message starts the
        next file. Not before: a rotation right after the last record left an empty
        continuation, a file with no cycle (seen when the writer caught up at the end)."""
        self._writer.flush()  # type: ignore[union-attr]
        if (self.files[-1].stat().st_size >= self.rcfg.rotate_max_bytes
                or now - self._file_started >= self.rcfg.rotate_max_s):
            self._rotate_due = True

    def finish(self) -> None:
        """Finish the file (summary and index)."""
        if self._writer is not None:
            w, self._writer = self._writer, None
            w.close()

    def abort(self) -> None:
        """After a failed write: close what can be closed, quietly."""
        w, self._writer = self._writer, None
        if w is not None:
            try:
                w.close()
            except Exception:
                pass

    def where(self) -> str:
        """Where writing stopped, for an error (the MCAP writer's message has no OS reason)."""
        if not self.files:
            return ""
        try:
            return f"writing {self.files[-1].name} stopped at {self.files[-1].stat().st_size} bytes: "
        except OSError:
            return f"writing {self.files[-1].name}: "

    def stop_server(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None

    def _path(self) -> Path:
        n = len(self.files)
        return self.out_dir / (f"{self.stem}.mcap" if n == 0 else f"{self.stem}-{n:03d}.mcap")

    def _open_file(self) -> None:
        path = self._path()
        with open(path, "wb"):   # a clear OSError now if the place is not writable
            pass
        options = MCAPWriteOptions(compression=_COMPRESSION[self.rcfg.compression],
                                   profile="omni-hil", compression_threads=0)
        w = foxglove.open_mcap(str(path), allow_overwrite=True, context=self._ctx, writer_options=options)
        for name, data in metadata(self.cfg, self.kind, len(self.files)).items():
            w.write_metadata(name, data)
        self._writer = w
        self.files.append(path)
        self._file_started = time.monotonic()


class Recorder(RecordIntake):
    """The queue and the writer thread between the loop and the sink: the loop's records
    wait in the queue; the thread encodes them (``RecordEncoder``), logs them
    (``McapSink``) and closes a chunk every ``recording.chunk_interval_s``."""

    def __init__(self, cfg: OmniConfig, out_dir: Path, stem: str, kind: str,
                 log_time_offset_ns: int = 0, live: bool = False):
        self.encoder = RecordEncoder(cfg, log_time_offset_ns)
        self.sink = McapSink(cfg, out_dir, stem, kind, live)
        self._queue: collections.deque = collections.deque()
        self._max = cfg.recording.queue_records
        self._interval_s = cfg.recording.chunk_interval_s
        self._stop = threading.Event()
        self.enqueued = 0
        self.dropped = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ loop side (cheap)
    def _put(self, item: tuple) -> None:
        if len(self._queue) >= self._max or self.error is not None:
            self.dropped += 1
            return
        self._queue.append(item)
        self.enqueued += 1

    def put(self, item: tuple) -> None:
        """A record a ``RecordIntake`` built elsewhere (recorder_process: in the daemon)."""
        self._put(item)

    @property
    def queue_depth(self) -> int:
        return len(self._queue)

    @property
    def files(self) -> list[Path]:
        return self.sink.files

    @property
    def written(self) -> int:
        return self.sink.written

    # ------------------------------------------------------------ writer thread
    def _run(self) -> None:
        q, encode, sink = self._queue, self.encoder.encode, self.sink
        next_flush = time.monotonic() + self._interval_s
        try:
            while True:
                stopping = self._stop.is_set()
                while q:
                    sink.write(encode(q.popleft()))
                if stopping:
                    break
                now = time.monotonic()
                if now >= next_flush:
                    next_flush = now + self._interval_s
                    sink.flush(now)
                time.sleep(min(0.005, self._interval_s))
            sink.finish()
        except Exception as exc:  # disk full, I/O error: the writer stops, the loop is told
            self.error = f"{sink.where()}{exc.__class__.__name__}: {getattr(exc, 'strerror', None) or exc}"
            sink.abort()
            q.clear()

    def close(self) -> dict[str, Any]:
        """Drain, finish and close; returns the counters. Safe to call twice."""
        self._stop.set()
        self._thread.join()
        self.sink.stop_server()
        return self.counters()

    def counters(self) -> dict[str, Any]:
        return {"files": [str(p) for p in self.files], "records_enqueued": self.enqueued,
                "records_dropped": self.dropped, "messages_written": self.written, "error": self.error}
