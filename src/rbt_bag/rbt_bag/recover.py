"""Rebuild a valid bag from a damaged one (SIGKILL, power loss, full disk).

A recorder that dies leaves MCAP files without summary and footer, possibly cut inside a record.
Every record that reached the disk completely is still readable sequentially, so :func:`recover`
re-streams the records of each file (``mcap.stream_reader``, chunk CRCs checked), stops at the first
incomplete or corrupt record, and writes what it read into a new, finished bag (same topics, QoS,
schemas and custom metadata). The damaged input is never modified.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from .errors import BagFormatError
from .writer import CUSTOM_METADATA_RECORD, BagWriter

#: Largest record we attempt to load from a damaged file (a corrupt length must not exhaust memory).
MAX_RECORD_BYTES = 1 << 30
_SPLIT_INDEX = re.compile(r"_(\d+)\.mcap$")


@dataclass
class FileRecovery:
    """What was read from one damaged MCAP file."""

    path: Path
    size_bytes: int
    good_bytes: int = 0            # offset just after the last complete, valid record
    messages: int = 0
    complete: bool = False         # the file had its footer (was closed properly)
    stop_reason: str = ""          # why reading stopped early ('' when complete)

    @property
    def lost_bytes(self) -> int:
        return self.size_bytes - self.good_bytes


@dataclass
class RecoveryReport:
    """Result of :func:`recover`."""

    source: Path
    out: Path
    files: list[FileRecovery] = field(default_factory=list)
    messages_per_topic: dict[str, int] = field(default_factory=dict)

    @property
    def messages(self) -> int:
        return sum(self.messages_per_topic.values())

    @property
    def bytes_lost(self) -> int:
        return sum(f.lost_bytes for f in self.files)

    def summary(self) -> str:
        lines = [f"recovered {self.messages} messages from {self.source} into {self.out}"]
        for f in self.files:
            state = "complete" if f.complete else f"truncated: {f.stop_reason}"
            lines.append(f"  {f.path.name}: {f.messages} messages, {f.good_bytes}/{f.size_bytes} bytes "
                         f"usable ({f.lost_bytes} lost), {state}")
        lines.extend(f"  {topic}: {n}" for topic, n in sorted(self.messages_per_topic.items()))
        return "\n".join(lines)


def _input_files(damaged: Path) -> list[Path]:
    if damaged.is_file():
        return [damaged]
    if damaged.is_dir():
        def key(p: Path) -> tuple[int, str]:
            m = _SPLIT_INDEX.search(p.name)
            return (int(m.group(1)) if m else -1, p.name)

        files = sorted(damaged.glob("*.mcap"), key=key)
        if files:
            return files
        raise BagFormatError(f"{damaged}: no .mcap files to recover")
    raise BagFormatError(f"{damaged}: no such bag directory or .mcap file")


class _Recoverer:
    def __init__(self, out: BagWriter, report: RecoveryReport) -> None:
        self.out = out
        self.report = report

    def file(self, path: Path) -> FileRecovery:
        info = FileRecovery(path=path, size_bytes=path.stat().st_size)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        with open(path, "rb") as f:
            reader = StreamReader(f, emit_chunks=True, validate_crcs=True, record_size_limit=MAX_RECORD_BYTES)
            records = reader.records
            while True:
                try:
                    record = next(records)
                    inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
                except StopIteration:
                    break
                except Exception as exc:
                    info.stop_reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                    break
                for rec in inner:
                    self._record(rec, schemas, channels, info)
                info.good_bytes = f.tell()
                if isinstance(record, Footer):
                    info.complete = True
                    info.good_bytes = info.size_bytes  # trailing magic was read by the stream reader
                    break
                if isinstance(record, DataEnd):
                    continue
        if not info.complete and not info.stop_reason:
            info.stop_reason = "end of file before the footer"
        return info

    def _record(self, rec: object, schemas: dict[int, Schema], channels: dict[int, Channel],
                info: FileRecovery) -> None:
        if isinstance(rec, Header):
            if rec.profile != "ros2":
                raise BagFormatError(f"{info.path}: MCAP profile {rec.profile!r}, expected 'ros2'")
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
            schema = schemas.get(rec.schema_id)
            if schema is not None:
                self._add_topic(rec, schema)
        elif isinstance(rec, Metadata) and rec.name == CUSTOM_METADATA_RECORD:
            for key, value in rec.metadata.items():
                if key not in self.out.custom_metadata:
                    self.out.set_custom_metadata(key, value)
        elif isinstance(rec, Message):
            chan = channels.get(rec.channel_id)
            if chan is None or chan.schema_id not in schemas:
                return  # message without a known channel/schema cannot be typed: skip it
            self._add_topic(chan, schemas[chan.schema_id])
            self.out.write(chan.topic, rec.data, rec.log_time, rec.publish_time)
            info.messages += 1
            self.report.messages_per_topic[chan.topic] = self.report.messages_per_topic.get(chan.topic, 0) + 1

    def _add_topic(self, chan: Channel, schema: Schema) -> None:
        if self.out.has_topic(chan.topic):
            return
        self.out.add_topic(chan.topic, schema.name, chan.metadata.get("offered_qos_profiles", ""),
                           msgdef=schema.data.decode("utf-8"), schema_encoding=schema.encoding,
                           type_description_hash=chan.metadata.get("topic_type_hash", ""))
        self.report.messages_per_topic.setdefault(chan.topic, 0)


def recover(damaged: str | os.PathLike[str], out: str | os.PathLike[str]) -> RecoveryReport:
    """Rebuild a finished bag at ``out`` from the readable part of ``damaged`` (bag dir or .mcap).

    Raises:
        BagFormatError: ``damaged`` holds no MCAP file or is not a ros2-profile MCAP.
        BagExistsError, BagPathError, DiskFullError: ``out`` cannot be written.
    """
    src = Path(damaged)
    files = _input_files(src)
    report = RecoveryReport(source=src, out=Path(out))
    # the damaged bag's own custom data (its rbt.recorded_by too) is copied from its files; this
    # tool adds only where the data was recovered from
    with BagWriter(out, custom_metadata={"rbt_recovered_from": str(src.resolve())}, recorded_by="") as writer:
        rec = _Recoverer(writer, report)
        for path in files:
            report.files.append(rec.file(path))
    return report
