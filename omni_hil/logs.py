"""Reading omni-hil MCAP logs with the independent ``mcap`` library, whole or truncated.

``open_log`` returns the effective config and software version from the metadata, and an
iterator over (topic, log_time_ns, payload bytes) in file order. A file without its
summary (after a kill -9) is read sequentially up to the last complete chunk; the
``LogInfo.truncated`` flag and ``end_note`` say so."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader

from .config import OmniConfig, config_from_dict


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


def _metadata_from_records(path: Path) -> dict[str, dict[str, str]]:
    """Metadata records, read sequentially (they come before the data in our files)."""
    out: dict[str, dict[str, str]] = {}
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Metadata):
                    out[rec.name] = dict(rec.metadata)
                    if "omni_hil.run" in out and "omni_hil.config" in out and "omni_hil.software" in out:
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
        cfg = config_from_dict(yaml.safe_load(meta["omni_hil.config"]["yaml"]), source=f"{path} metadata")
    except Exception as exc:
        raise LogError(f"{path}: the recorded config does not load here: {exc}") from None
    return LogInfo(path, cfg, meta.get("omni_hil.software", {}), meta.get("omni_hil.run", {}).get("kind", "?"))


def iter_messages(info: LogInfo, topics: list[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
    """Messages in file order. Falls back to a sequential read when the file has no
    summary, and stops cleanly at the first damaged or missing record."""
    wanted = set(topics) if topics else None
    with open(info.path, "rb") as f:
        try:
            reader = SeekingReader(f)
            reader.get_summary()
            if reader.get_summary() is None:
                raise McapError("no summary")
            source = reader.iter_messages(topics=topics, log_time_order=False)
            info.truncated = False
        except (McapError, EOFError, ValueError, OSError):
            f.seek(0)
            source = NonSeekingReader(f).iter_messages(topics=topics, log_time_order=False)
            info.truncated = True
        try:
            for schema, channel, message in source:
                if wanted is not None and channel.topic not in wanted:
                    continue
                info.messages += 1
                info.topics[channel.topic] = info.topics.get(channel.topic, 0) + 1
                info.last_log_time_ns = message.log_time
                yield channel.topic, message.log_time, message.data
        except (McapError, EOFError, ValueError, OSError, Exception) as exc:  # damaged tail
            info.truncated = True
            info.end_note = f"stopped at a damaged record ({exc.__class__.__name__})"
    if info.truncated and not info.end_note:
        info.end_note = "no summary section: the file was not finished (the writer was killed?)"
