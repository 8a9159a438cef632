"""A small MCAP file writer: the records rosbag2's MCAP plugin writes, with a cheap message path.

The mcap library's ``Writer`` builds a record object and several buffer writes per message; a
recorder or an offline tool writing tens of thousands of small messages spends most of its time
there. This writer packs each message record with one ``struct`` call into the open chunk and keeps
the message index as flat integer lists, so a message costs about a microsecond. The layout is the
one ``mcap.writer.Writer`` produces with its defaults: schema and channel records inside the
chunks, zstd/lz4 chunks with uncompressed CRCs, one message index record per channel after each
chunk, metadata records between chunks, a ``DataEnd`` record and a summary (schemas, channels,
statistics, chunk indexes, metadata indexes, summary offsets) whose CRC is stored in the footer.
Records follow the MCAP specification (https://mcap.dev/spec).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import lz4.frame
import numpy as np
import numpy.typing as npt
import zstandard

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS = 0x06, 0x07, 0x08, 0x0B
OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0C, 0x0D, 0x0E, 0x0F

#: opcode, record length, channel id, sequence, log time, publish time (then the data)
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_MESSAGE_DTYPE = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                           ("log", "<u8"), ("publish", "<u8")])  # packed: the same 31 bytes as _MESSAGE
assert _MESSAGE_DTYPE.itemsize == struct.calcsize("<BQHIQQ")
_RECORD_HEAD = struct.Struct("<BQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_FOOTER_HEAD = struct.Struct("<BQQQ")  # opcode, length (20), summary start, summary offset start
_FOOTER_LENGTH = 8 + 8 + 4

_COMPRESSORS: dict[str, Callable[[bytes], bytes]] = {
    "zstd": zstandard.compress,
    "lz4": lz4.frame.compress,
    "": lambda data: data,
}
COMPRESSIONS = tuple(_COMPRESSORS)


class Stream(Protocol):
    """What the writer needs from its output: an unbuffered, position-tracking byte sink."""

    def write(self, data: bytes | memoryview, /) -> int: ...
    def tell(self) -> int: ...


def _string(text: str) -> bytes:
    raw = text.encode("utf-8")
    return _U32.pack(len(raw)) + raw


def _bytes(raw: bytes) -> bytes:
    return _U32.pack(len(raw)) + raw


def _string_map(items: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in items.items())
    return _U32.pack(len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD_HEAD.pack(opcode, len(body)) + body


@dataclass
class _ChunkIndex:
    start_ns: int
    end_ns: int
    offset: int
    length: int
    index_offsets: dict[int, int]
    index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int

    def record(self) -> bytes:
        offsets = b"".join(_U16.pack(cid) + _U64.pack(off) for cid, off in self.index_offsets.items())
        return _record(OP_CHUNK_INDEX, struct.pack("<QQQQ", self.start_ns, self.end_ns, self.offset, self.length)
                       + _U32.pack(len(offsets)) + offsets + _U64.pack(self.index_length)
                       + _string(self.compression) + struct.pack("<QQ", self.compressed_size,
                                                                 self.uncompressed_size))


@dataclass
class _Stats:
    message_count: int = 0
    start_ns: int = 0
    end_ns: int = 0
    chunk_count: int = 0
    metadata_count: int = 0
    channel_counts: dict[int, int] = field(default_factory=dict)


class McapFileWriter:
    """Writes one MCAP file to ``stream``; chunks are closed once larger than ``chunk_size``.

    Not thread-safe. Every record goes to ``stream`` as soon as it is complete (a chunk when it is
    closed), so a crash loses at most the open chunk.
    """

    def __init__(self, stream: Stream, chunk_size: int, compression: str) -> None:
        if compression not in _COMPRESSORS:
            raise ValueError(f"compression={compression!r}: expected one of {sorted(_COMPRESSORS)}")
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._compress = _COMPRESSORS[compression]
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._chunk_start_ns = 0
        self._chunk_end_ns = 0
        #: channel id -> flat [log time, offset in chunk, log time, offset, ...]
        self._chunk_index: dict[int, list[int]] = {}
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[_ChunkIndex] = []
        self._metadata_indexes: list[bytes] = []
        self._stats = _Stats()

    # ------------------------------------------------------------------ records
    def start(self, profile: str, library: str) -> None:
        self._stream.write(MAGIC + _record(OP_HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema (ids 1, 2, ...); its record goes into the open chunk, as the mcap library does."""
        schema_id = len(self._schemas) + 1
        rec = _record(OP_SCHEMA, _U16.pack(schema_id) + _string(name) + _string(encoding) + _bytes(data))
        self._schemas.append(rec)
        self._chunk += rec
        self._maybe_close_chunk()
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str]) -> int:
        channel_id = len(self._channels) + 1
        rec = _record(OP_CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id) + _string(topic)
                      + _string(message_encoding) + _string_map(metadata))
        self._channels.append(rec)
        self._chunk += rec
        self._maybe_close_chunk()
        return channel_id

    def add_message(self, channel_id: int, log_time_ns: int, data: bytes | memoryview, publish_time_ns: int,
                    sequence: int) -> bool:
        """Append one message record to the open chunk; True when this closed (wrote) the chunk."""
        chunk = self._chunk
        index = self._chunk_index.get(channel_id)
        if index is None:
            index = self._chunk_index[channel_id] = []
        index += (log_time_ns, len(chunk))
        chunk += _MESSAGE.pack(OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time_ns,
                               publish_time_ns)
        chunk += data
        if self._chunk_messages:
            if log_time_ns < self._chunk_start_ns:
                self._chunk_start_ns = log_time_ns
            elif log_time_ns > self._chunk_end_ns:
                self._chunk_end_ns = log_time_ns
        else:
            self._chunk_start_ns = self._chunk_end_ns = log_time_ns
        self._chunk_messages += 1
        if len(chunk) > self._chunk_size:
            self.close_chunk()
            return True
        return False

    def add_messages(self, channel_ids: npt.NDArray[np.int64], log_times_ns: npt.NDArray[np.int64],
                     datas: Sequence[bytes], publish_times_ns: npt.NDArray[np.int64],
                     sequences: npt.NDArray[np.int64]) -> None:
        """Append many message records; the same file as :meth:`add_message` one by one (chunks
        close where they would), with the record headers and the message index built by numpy."""
        n = len(datas)
        if not n:
            return
        if int(log_times_ns.min()) < 0 or int(publish_times_ns.min()) < 0:
            raise ValueError("MCAP times are unsigned: a log or publish time < 0")
        sizes = np.fromiter(map(len, datas), dtype=np.int64, count=n) + _MESSAGE.size
        heads = np.empty(n, dtype=_MESSAGE_DTYPE)
        heads["op"] = OP_MESSAGE
        heads["length"] = sizes - 9
        heads["channel"] = channel_ids
        heads["sequence"] = sequences & 0xFFFFFFFF
        heads["log"] = log_times_ns
        heads["publish"] = publish_times_ns
        head_bytes = heads.tobytes()
        step = _MESSAGE.size
        a = 0
        while a < n:
            # the chunk closes after the first message that takes it over chunk_size (as add_message)
            fill = len(self._chunk) + np.cumsum(sizes[a:])
            over = np.flatnonzero(fill > self._chunk_size)
            b = a + (int(over[0]) + 1 if len(over) else n - a)
            offsets = fill[: b - a] - sizes[a:b]  # record offsets in the chunk
            parts: list[bytes] = []
            for i in range(a, b):
                parts.append(head_bytes[i * step:(i + 1) * step])
                parts.append(datas[i])
            self._chunk += b"".join(parts)
            logs = log_times_ns[a:b]
            cids = channel_ids[a:b]
            for cid in dict.fromkeys(cids.tolist()):  # first appearance: the order add_message indexes in
                sel = cids == cid
                flat = np.stack([logs[sel], offsets[sel]], axis=1).ravel().tolist()
                self._chunk_index.setdefault(cid, []).extend(flat)
            lo, hi = int(logs.min()), int(logs.max())
            if self._chunk_messages:
                self._chunk_start_ns = min(self._chunk_start_ns, lo)
                self._chunk_end_ns = max(self._chunk_end_ns, hi)
            else:
                self._chunk_start_ns, self._chunk_end_ns = lo, hi
            self._chunk_messages += b - a
            if len(self._chunk) > self._chunk_size:
                self.close_chunk()
            a = b

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record, written at once (between chunks; the open chunk stays open)."""
        rec = _record(OP_METADATA, _string(name) + _string_map(data))
        offset = self._stream.tell()
        self._stream.write(rec)
        self._metadata_indexes.append(_record(OP_METADATA_INDEX, struct.pack("<QQ", offset, len(rec))
                                              + _string(name)))
        self._stats.metadata_count += 1

    @property
    def chunk_bytes(self) -> int:
        """Uncompressed size of the open chunk."""
        return len(self._chunk)

    def close_chunk(self) -> None:
        """Compress and write the open chunk and its message indexes (nothing without messages)."""
        if not self._chunk_messages:
            return
        raw = bytes(self._chunk)
        compressed = self._compress(raw)
        head = (struct.pack("<QQQI", self._chunk_start_ns, self._chunk_end_ns, len(raw), zlib.crc32(raw))
                + _string(self._compression) + _U64.pack(len(compressed)))
        chunk_offset = self._stream.tell()
        self._stream.write(_RECORD_HEAD.pack(OP_CHUNK, len(head) + len(compressed)) + head)
        self._stream.write(compressed)
        chunk_length = self._stream.tell() - chunk_offset
        index_offsets: dict[int, int] = {}
        parts: list[bytes] = []
        pos = self._stream.tell()
        counts = self._stats.channel_counts
        for cid, flat in self._chunk_index.items():
            entries = struct.pack(f"<{len(flat)}Q", *flat)
            rec = _RECORD_HEAD.pack(OP_MESSAGE_INDEX, 2 + 4 + len(entries)) + _U16.pack(cid) \
                + _U32.pack(len(entries)) + entries
            index_offsets[cid] = pos
            pos += len(rec)
            parts.append(rec)
            counts[cid] = counts.get(cid, 0) + len(flat) // 2
        index_bytes = b"".join(parts)
        self._stream.write(index_bytes)
        st = self._stats
        if st.message_count:
            st.start_ns = min(st.start_ns, self._chunk_start_ns)
            st.end_ns = max(st.end_ns, self._chunk_end_ns)
        else:
            st.start_ns, st.end_ns = self._chunk_start_ns, self._chunk_end_ns
        st.message_count += self._chunk_messages
        st.chunk_count += 1
        self._chunk_indexes.append(_ChunkIndex(self._chunk_start_ns, self._chunk_end_ns, chunk_offset, chunk_length,
                                               index_offsets, len(index_bytes), self._compression,
                                               len(compressed), len(raw)))
        self._chunk = bytearray()
        self._chunk_index = {}
        self._chunk_messages = 0

    def finish(self) -> None:
        """Close the open chunk, then write DataEnd, the summary, the footer and the closing magic."""
        self.close_chunk()
        self._stream.write(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = self._stream.tell()
        groups: list[tuple[int, bytes]] = [
            (OP_SCHEMA, b"".join(self._schemas)),
            (OP_CHANNEL, b"".join(self._channels)),
            (OP_STATISTICS, self._statistics_record()),
            (OP_CHUNK_INDEX, b"".join(c.record() for c in self._chunk_indexes)),
            (OP_METADATA_INDEX, b"".join(self._metadata_indexes)),
        ]
        body = bytearray()
        offsets = bytearray()
        for opcode, data in groups:
            if data:
                offsets += _record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, summary_start + len(body),
                                                                  len(data)))
                body += data
        summary_offset_start = summary_start + len(body)
        body += offsets
        footer_head = _FOOTER_HEAD.pack(OP_FOOTER, _FOOTER_LENGTH, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(body))
        self._stream.write(bytes(body) + footer_head + _U32.pack(crc) + MAGIC)

    def _statistics_record(self) -> bytes:
        st = self._stats
        counts = b"".join(_U16.pack(cid) + _U64.pack(n) for cid, n in sorted(st.channel_counts.items()))
        return _record(OP_STATISTICS, struct.pack("<QHIIIIQQ", st.message_count, len(self._schemas),
                                                  len(self._channels), 0, st.metadata_count, st.chunk_count,
                                                  st.start_ns, st.end_ns) + _U32.pack(len(counts)) + counts)

    def _maybe_close_chunk(self) -> None:
        if len(self._chunk) > self._chunk_size:
            self.close_chunk()
