"""The MCAP flight recorder. The control loop never waits for it.

The loop hands each cycle over as a tuple of references (no encoding, no IO) to a bounded
deque; a full deque drops the record and counts it. A writer thread encodes the records
(omni_hil.recording.schemas) and logs them on foxglove-sdk channels: the MCAP sink writes them (in
Rust, ~1 µs a message against ~20 µs for the pure-Python writer), and with ``live=True``
a Foxglove WebSocket server on 127.0.0.1 streams the very same channels. A chunk is closed
at least every ``recording.chunk_interval_s``, so a kill -9 loses at most that much.
``close`` drains the queue, finishes the file (summary and index) and returns the counters.
Reading (replay, analysis, tests) uses the independent ``mcap`` library.

Files rotate by size or age; each one carries the effective config and the software
version as MCAP metadata, so every file describes itself. A write that fails (disk full,
I/O error) stops the recording and sets ``error``; the loop decides what that means
(``recording.on_write_error``).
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


class Recorder(RecordIntake):
    def __init__(self, cfg: OmniConfig, out_dir: Path, stem: str, kind: str,
                 log_time_offset_ns: int = 0, live: bool = False):
        self.cfg = cfg
        self.rcfg = cfg.recording
        self.out_dir = out_dir
        self.stem = stem
        self.kind = kind
        self.offset_ns = log_time_offset_ns
        self._law = laws.make(cfg)            # serialises its own state in each cycle record
        self._ctx = foxglove.Context()
        self._ch = {topic: foxglove.Channel(topic, schema=foxglove.Schema(
                        name=schema["title"], encoding="jsonschema", data=schemas.schema_bytes(schema)),
                        message_encoding="json", context=self._ctx)
                    for topic, schema in schemas.CHANNELS.items()}
        self.server = None
        if live:
            self.server = foxglove.start_server(name=f"omni-hil {cfg.transport.device_id}", host="127.0.0.1",
                                                port=self.rcfg.foxglove_port, context=self._ctx)
        self._queue: collections.deque = collections.deque()
        self._max = self.rcfg.queue_records
        self._stop = threading.Event()
        self._geo = schemas.geometry(cfg)
        self._viz_period_ns = round(1e9 / self.rcfg.viz_rate_hz)
        self._next_viz_ns = 0
        self.files: list[Path] = []
        self.enqueued = 0
        self.dropped = 0
        self.written = 0
        self.error: str | None = None
        self._writer: foxglove.mcap.MCAPWriter | None = None
        self._file_started = 0.0
        out_dir.mkdir(parents=True, exist_ok=True)
        self._open_file()           # fail here, at start, if the path is not writable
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

    # ------------------------------------------------------------ writer thread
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

    def _finish_file(self) -> None:
        if self._writer is not None:
            w, self._writer = self._writer, None
            w.close()

    def _emit(self, topic: str, log_ns: int, data: bytes) -> None:
        self._ch[topic].log(data, log_time=log_ns)
        self.written += 1

    def _write(self, item: tuple) -> None:
        kind = item[0]
        if kind == _CYCLE:
            _, seq, rx_ns, run, state, command, diag, ctrl, compute_ns, latency_ns, decisions = item
            t = rx_ns + self.offset_ns
            self._emit(schemas.TOPIC_IO, t, schemas.encode_io(seq, rx_ns, run, state, command, None, decisions,
                                                              compute_ns if decisions is not None else None))
            if diag is not None:
                self._emit(schemas.TOPIC_CYCLE, t, schemas.encode_cycle(seq, run, diag, ctrl, rx_ns, compute_ns, latency_ns,
                                                                        self._law))
                if t >= self._next_viz_ns:
                    self._next_viz_ns = t + self._viz_period_ns
                    self._emit(schemas.TOPIC_JOINTS, t, schemas.encode_joints(t, diag))
                    self._emit(schemas.TOPIC_TF, t, schemas.encode_tf(t, self._geo, diag))
        elif kind == _REJECTED:
            _, rx_ns, payload, reason, decisions = item
            self._emit(schemas.TOPIC_IO, rx_ns + self.offset_ns,
                       schemas.encode_io(-1, rx_ns, None, payload, None, reason, decisions))
        elif kind == _INPUT:
            _, what, t_ns, request, decisions = item
            self._emit(schemas.TOPIC_IO, t_ns + self.offset_ns,
                       schemas.encode_io(-1, t_ns, None, b"", None, None, decisions, None, what, request))
        elif kind == _EVENT:
            _, t_ns, level, message = item
            t = t_ns + self.offset_ns
            self._emit(schemas.TOPIC_LOG, t, schemas.encode_log(t, level, message))
        elif kind == _STATUS:
            _, t_ns, status = item
            self._emit(schemas.TOPIC_STATUS, t_ns + self.offset_ns, orjson.dumps(status))

    def _run(self) -> None:
        q = self._queue
        interval = self.rcfg.chunk_interval_s
        next_flush = time.monotonic() + interval
        try:
            while True:
                stopping = self._stop.is_set()
                while q:
                    self._write(q.popleft())
                now = time.monotonic()
                if stopping:
                    break
                if now >= next_flush:
                    next_flush = now + interval
                    self._writer.flush()  # type: ignore[union-attr]
                    if (self.files[-1].stat().st_size >= self.rcfg.rotate_max_bytes
                            or now - self._file_started >= self.rcfg.rotate_max_s):
                        self._finish_file()
                        self._open_file()
                time.sleep(min(0.005, interval))
            self._finish_file()
        except Exception as exc:  # disk full, I/O error: the writer stops, the loop is told
            where = ""
            if self.files:
                try:   # the MCAP writer's message has no OS reason: say where it stopped
                    where = f"writing {self.files[-1].name} stopped at {self.files[-1].stat().st_size} bytes: "
                except OSError:
                    where = f"writing {self.files[-1].name}: "
            self.error = f"{where}{exc.__class__.__name__}: {getattr(exc, 'strerror', None) or exc}"
            w, self._writer = self._writer, None
            if w is not None:
                try:
                    w.close()
                except Exception:
                    pass
            q.clear()

    def close(self) -> dict[str, Any]:
        """Drain, finish and close; returns the counters. Safe to call twice."""
        self._stop.set()
        self._thread.join()
        if self.server is not None:
            self.server.stop()
            self.server = None
        return self.counters()

    def counters(self) -> dict[str, Any]:
        return {"files": [str(p) for p in self.files], "records_enqueued": self.enqueued,
                "records_dropped": self.dropped, "messages_written": self.written, "error": self.error}
