"""Reading omni-hil MCAP logs with the independent ``mcap`` library, whole or truncated.

``open_log`` returns the effective config and software version from the metadata, and an
iterator over (topic, log_time_ns, payload bytes) in file order. A file without its
summary (after a kill -9) is read sequentially up to the last complete chunk; the
``LogInfo.truncated`` flag and ``end_note`` say so.

A finished file is read chunk by chunk from its summary's chunk index: the library reads
the summary and each Chunk record, and ``_chunk_messages`` splits the decompressed chunk
with one ``struct.unpack_from`` per record (the MCAP spec's Message layout). The library's
own record-by-record reader spends ~12 µs per message, which was half of replay's time."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import lz4.frame
import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Chunk

from omni_hil.config import OmniConfig, config_from_recorded
from omni_hil.protocol import wire
from omni_hil.recording import schemas


class LogError(Exception):
    """A file that is not an omni-hil log (or not MCAP at all)."""


@dataclass
class LogInfo:
    path: Path
    config: OmniConfig
    software: dict[str, str]
    kind: str
    truncated: bool = False
    end_note: str = ""
    messages: int = 0
    last_log_time_ns: int | None = None
    topics: dict[str, int] = field(default_factory=dict)
    defaults_filled: list[str] = field(default_factory=list)   # config fields the log predates
    file_index: int = 0          # 0: the run's first file; more: a rotation's continuation
    provenance: dict[str, str] = field(default_factory=dict)   # version, git_commit, config_sha256 (newer logs)

    def defaults_note(self) -> str:
        return defaults_note(self.software, self.defaults_filled)


def defaults_note(software: dict[str, str], filled: list[str]) -> str:
    """One line for a log older than some config fields, else empty."""
    if not filled:
        return ""
    return (f"note: this log (omni-hil {software.get('omni_hil', '?')}) predates the config fields "
            f"{', '.join(filled)}: they take today's defaults")


def _metadata_from_records(path: Path) -> dict[str, dict[str, str]]:
    """Metadata records, read sequentially up to the first data: they come before it in our files."""
    out: dict[str, dict[str, str]] = {}
    from mcap.records import Chunk, Message, Metadata
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Metadata):
                    out[rec.name] = dict(rec.metadata)
                elif isinstance(rec, (Chunk, Message)):
                    break
        except (McapError, EOFError, ValueError, OSError):
            pass
    return out


def read_info(path: Path) -> LogInfo:
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    meta = _metadata_from_records(path)
    if "omni_hil.config" not in meta:
        raise LogError(f"{path}: not an omni-hil log (no omni_hil.config metadata)")
    try:
        cfg, filled = config_from_recorded(yaml.safe_load(meta["omni_hil.config"]["yaml"]), source=f"{path} metadata")
    except Exception as exc:
        raise LogError(f"{path}: the recorded config does not load here: {exc}") from None
    run = meta.get("omni_hil.run", {})
    index = run.get("file_index", "0")
    return LogInfo(path, cfg, meta.get("omni_hil.software", {}), run.get("kind", "?"), defaults_filled=filled,
                   file_index=int(index) if index.isdigit() else 0, provenance=meta.get("omni_hil.provenance", {}))


_RECORD_HEAD = struct.Struct("<BQ")        # opcode, record length (MCAP spec)
_MESSAGE_HEAD = struct.Struct("<HIQQ")     # channel id, sequence, log time, publish time
_DECOMPRESS = {"": lambda c: c.data, "zstd": lambda c: zstandard.decompress(c.data, c.uncompressed_size),
               "lz4": lambda c: lz4.frame.decompress(c.data)}


def _chunk_messages(chunk: Chunk, topic_of: dict[int, str]) -> Iterator[tuple[str, int, bytes]]:
    """The messages of one chunk on the channels in ``topic_of``, in record order."""
    if chunk.compression not in _DECOMPRESS:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    data = _DECOMPRESS[chunk.compression](chunk)
    pos, end = 0, len(data)
    head, msg_head = _RECORD_HEAD.size, _MESSAGE_HEAD.size
    while pos < end:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body, pos = pos + head, pos + head + length
        if pos > end:
            raise McapError(f"a record runs past the end of its chunk ({pos} > {end})")
        if opcode == Opcode.MESSAGE:
            channel_id, _seq, log_time, _pub = _MESSAGE_HEAD.unpack_from(data, body)
            topic = topic_of.get(channel_id)
            if topic is not None:
                yield topic, log_time, data[body + msg_head:pos]


def _indexed_messages(f, topics: list[str] | None) -> Iterator[tuple[str, int, bytes]] | None:
    """Messages of a finished file, via its chunk index; None if it has no summary."""
    summary = SeekingReader(f).get_summary()
    if summary is None or not summary.chunk_indexes:
        return None
    topic_of = {cid: ch.topic for cid, ch in summary.channels.items() if topics is None or ch.topic in topics}

    def gen() -> Iterator[tuple[str, int, bytes]]:
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            if ci.message_index_offsets and not topic_of.keys() & ci.message_index_offsets.keys():
                continue                      # nothing wanted in this chunk
            f.seek(ci.chunk_start_offset + _RECORD_HEAD.size)
            yield from _chunk_messages(Chunk.read(ReadDataStream(f)), topic_of)
    return gen()


def iter_messages(info: LogInfo, topics: list[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
    """Messages in file order. Falls back to a sequential read when the file has no
    summary, and stops cleanly at the first damaged or missing record."""
    wanted = set(topics) if topics else None
    with open(info.path, "rb") as f:
        try:
            source = _indexed_messages(f, topics)
            if source is None:
                raise McapError("no summary")
            info.truncated = False
        except (McapError, EOFError, ValueError, OSError, struct.error):
            f.seek(0)
            source = ((ch.topic, m.log_time, m.data) for _, ch, m in
                      NonSeekingReader(f).iter_messages(topics=topics, log_time_order=False))
            info.truncated = True
        try:
            for topic, log_time, data in source:
                if wanted is not None and topic not in wanted:
                    continue
                info.messages += 1
                info.topics[topic] = info.topics.get(topic, 0) + 1
                info.last_log_time_ns = log_time
                yield topic, log_time, data
        except (McapError, EOFError, ValueError, OSError, Exception) as exc:  # damaged tail
            info.truncated = True
            info.end_note = f"stopped at a damaged record ({exc.__class__.__name__})"
    if info.truncated and not info.end_note:
        info.end_note = "no summary section: the file was not finished (the writer was killed?)"


def iter_io(info: LogInfo) -> Iterator[tuple[wire.StateMsg, wire.CommandMsg | None]]:
    """Each /omni/io record decoded, in file order: the state the daemon got, and the command
    it sent in answer (None when it sent none, or the payload was rejected). A record whose
    state does not decode is skipped, and so is a command that does not."""
    codec = wire.Codec.from_config(info.config)
    for _topic, _t, data in iter_messages(info, [schemas.TOPIC_IO]):
        _seq, _rx, _run, state_bytes, command_bytes, rejected = schemas.decode_io(data)
        try:
            state = codec.decode_state(state_bytes)
        except wire.WireError:
            continue
        command = None
        if command_bytes is not None and rejected is None:
            try:
                command = codec.decode_command(command_bytes)
            except wire.WireError:
                pass
        yield state, command
