"""Read rosbag2 MCAP bags (a bag directory or a bare ``.mcap``) without ROS, through rosbags.

``rosbags.rosbag2.Reader`` opens the bag (metadata.yaml up to version 9, the files of a split bag,
topics, counts, offered QoS, the stored schemas) and yields the raw CDR messages in log-time order.
Types are built *per topic* from the schema the bag stores, with rosbags' ``.msg`` and IDL parsers,
so bags from other machines and versions decode without an installed type, and a topic whose schema
cannot be used -- an IDL rosbags cannot parse, an empty schema (rosbag2 writes one when it found no
definition), the ``.srv`` text stored for a service-event type ``pkg/srv/X_Event`` -- affects only
that topic: :meth:`Bag.topics` lists it with its :attr:`TopicInfo.problem`, its raw messages can
still be copied or replayed, and the decoding calls skip it with a :class:`SchemaWarning` naming
the topic and the type.

What the libraries do not give is added here: damage diagnosis (each file's header, footer and
summary CRC are checked when the bag is opened, chunk CRCs while reading; whatever goes wrong while
opening, iterating or decoding is raised as :class:`BagFormatError` naming the file and
``recover``), the custom metadata of bare files, and :meth:`Bag.records` /
:meth:`Bag.record_batches`: the stored records with their publish times (rosbags does not read
them), which a faithful copy writes. For speed, :meth:`Bag.read_columns` decodes whole topics
column-wise (:mod:`rbt_bag.cdr`) from one rosbags pass.

When metadata.yaml disagrees with the files' channels on a topic (type, encoding, QoS), rosbags'
directory reader would yield none of its messages; the files' own channels are read instead, with a
:class:`SchemaWarning`.
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import os
import re
import struct
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, NamedTuple

import lz4.frame
import numpy as np
import numpy.typing as npt
import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinitionFormat
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .cdr import Column, decode_columns
from .errors import BagFormatError, QosError, SchemaError, SchemaWarning, TopicError
from .qos import dump_offered_qos, normalize_qos, parse_offered_qos
from .writer import CUSTOM_METADATA_RECORD, METADATA_FILENAME, ROSBAG2_METADATA_RECORD


class BagMessage(NamedTuple):
    """One stored message. ``publish_time_ns`` is None from :meth:`Bag.messages` (rosbags does not
    read it) and the stored value from :meth:`Bag.records`."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int | None
    data: bytes


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag (merged over its files)."""

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: str  # version-8 YAML string, whatever version the bag has
    msgdef: str  # the stored schema text
    qos: list[dict[str, Any]] = field(default_factory=list)
    #: encoding of ``msgdef`` as stored: 'ros2msg', 'ros2idl' (or 'omgidl'), '' = no definition
    schema_encoding: str = "ros2msg"
    type_description_hash: str = ""
    #: why the stored schema cannot decode this topic ('' = it can)
    problem: str = ""

    @property
    def readable(self) -> bool:
        """Messages of this topic can be decoded with the bag's own schema."""
        return not self.problem


_SPLIT_INDEX = re.compile(r"_(\d+)\.mcap$")
#: libyaml's loader when PyYAML has it (metadata with a large custom_data parses 10x faster)
_YAML_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, crc
#: schema encodings rosbags reads (its MCAP reader refuses a file with any other)
_ROSBAGS_ENCODINGS = {"ros2msg", "ros2idl", "omgidl", ""}
_IDL_SEPARATOR = "=" * 80 + "\n"
_FORMAT_NAMES = {MessageDefinitionFormat.MSG: "ros2msg", MessageDefinitionFormat.IDL: "ros2idl",
                 MessageDefinitionFormat.NONE: ""}
#: What the mcap/zstd/lz4/rosbags libraries raise on damaged bytes (no common base class exists;
#: zstd and lz4 raise their own error types, rosbags ReaderError/SerdeError/TypesysError).
_DAMAGE = (McapError, EOFError, ValueError, OSError, struct.error, KeyError, IndexError, RuntimeError,
           AssertionError, TypeError, OverflowError, MemoryError)


def _damage_error(path: Path, what: str, exc: BaseException) -> BagFormatError:
    return BagFormatError(f"{path}: cannot {what} ({type(exc).__name__}: {exc}); the bag is damaged: "
                          "rebuild its readable part with `recover`")


def _is_damage(exc: BaseException) -> bool:
    if isinstance(exc, _DAMAGE):
        return True
    # zstd (backports.zstd / compression.zstd / zstandard), lz4, rosbags, mcap: match by module
    mod = type(exc).__module__ or ""
    return mod.startswith(("zstandard", "backports", "compression", "_zstd", "lz4", "rosbags", "mcap"))


def _mcap_files(path: Path) -> tuple[list[Path], dict[str, Any] | None, bool]:
    """MCAP files of a bag directory (metadata order, else split index) or the bare file; the
    metadata.yaml mapping; whether the files are the ones metadata.yaml lists."""
    if path.is_file():
        return [path], None, False
    if not path.is_dir():
        raise BagFormatError(f"{path}: no such bag directory or .mcap file")
    meta: dict[str, Any] | None = None
    meta_path = path / METADATA_FILENAME
    if meta_path.is_file():
        try:
            loaded = yaml.load(meta_path.read_text(encoding="utf-8"), Loader=_YAML_LOADER)
            meta = dict(loaded["rosbag2_bagfile_information"])
        except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise BagFormatError(f"{meta_path}: not a rosbag2 metadata file ({exc})") from None
        if meta.get("storage_identifier", "mcap") != "mcap":
            raise BagFormatError(f"{path}: storage {meta.get('storage_identifier')!r} is not mcap")
        files = [path / Path(str(p)).name for p in meta.get("relative_file_paths") or []]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagFormatError(f"{path}: files listed in metadata.yaml are missing: {missing}")
        if files:
            return files, meta, True

    def key(p: Path) -> tuple[int, str]:
        m = _SPLIT_INDEX.search(p.name)
        return (int(m.group(1)) if m else -1, p.name)

    files = sorted(path.glob("*.mcap"), key=key)
    if not files:
        raise BagFormatError(f"{path}: no .mcap files in the bag directory")
    return files, meta, False


def _check_summary_crc(fpath: Path) -> None:
    """The footer's summary CRC over the summary section (the mcap library does not check it)."""
    with open(fpath, "rb") as f:
        size = f.seek(0, os.SEEK_END)
        if size < 8 + _FOOTER_BYTES + 8:
            raise BagFormatError(f"{fpath}: {size} bytes is too short for an MCAP file; if it is an "
                                 "unfinished recording, rebuild it with `recover`")
        f.seek(size - 8 - _FOOTER_BYTES)
        tail = f.read(8 + _FOOTER_BYTES)
        opcode, length, summary_start, _offsets, crc = struct.unpack("<BQQQI", tail[:_FOOTER_BYTES])
        if tail[-8:] != _MAGIC or opcode != 0x02 or length != 20:
            raise BagFormatError(f"{fpath}: no MCAP footer (not closed, or cut); rebuild it with `recover`")
        if not summary_start or not crc:
            return
        footer_start = size - 8 - _FOOTER_BYTES
        if not 8 <= summary_start <= footer_start:
            raise BagFormatError(f"{fpath}: summary offset {summary_start} outside the file; the bag is "
                                 "damaged: rebuild its readable part with `recover`")
        f.seek(summary_start)
        summary = f.read(footer_start - summary_start)
        if zlib.crc32(tail[: _FOOTER_BYTES - 4], zlib.crc32(summary)) != crc:
            raise BagFormatError(f"{fpath}: summary CRC mismatch; the bag is damaged: rebuild its readable "
                                 "part with `recover`")


@dataclass
class _FileFacts:
    """What the mcap library tells about one file beyond rosbags: metadata records, channel hashes."""

    custom: dict[str, str] = field(default_factory=dict)
    serialized_metadata: str | None = None
    summary: Any = None  # the mcap library's Summary (chunk indexes, channels, schemas)
    ros_distro: str | None = None
    type_hashes: dict[str, str] = field(default_factory=dict)
    #: topic -> (schema name, message encoding, offered_qos_profiles text) of its channel
    channels: dict[str, tuple[str, str, str]] = field(default_factory=dict)

    @property
    def rosbag2(self) -> dict[str, Any] | None:
        """The ``rosbag2`` record's metadata (parsed when asked: a large custom_data is slow YAML)."""
        if self.serialized_metadata is None:
            return None
        try:
            loaded = yaml.load(self.serialized_metadata, Loader=_YAML_LOADER)
        except yaml.YAMLError:
            return None
        return loaded if isinstance(loaded, dict) else None


def _file_facts(fpath: Path) -> _FileFacts:
    """Check one file's header, footer and summary (CRC), and collect its metadata records.

    Raises:
        BagFormatError: not a ros2-profile MCAP, unfinished, damaged, or a schema encoding rosbags
            cannot read.
    """
    _check_summary_crc(fpath)
    facts = _FileFacts()
    with open(fpath, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        header = reader.get_header()
        if header.profile != "ros2":
            raise BagFormatError(f"{fpath}: MCAP profile {header.profile!r}, expected 'ros2'")
        summary = reader.get_summary()
        if summary is None:
            raise BagFormatError(f"{fpath}: MCAP file has no summary (not closed); run `recover`")
        facts.summary = summary
        for chan in summary.channels.values():
            schema = summary.schemas.get(chan.schema_id)
            if schema is not None and schema.encoding not in _ROSBAGS_ENCODINGS:
                raise BagFormatError(f"{fpath}: topic {chan.topic!r} ({schema.name}) has schema encoding "
                                     f"{schema.encoding!r}; rosbags reads only {sorted(_ROSBAGS_ENCODINGS)}")
            if chan.metadata.get("topic_type_hash"):
                facts.type_hashes[chan.topic] = chan.metadata["topic_type_hash"]
            facts.channels[chan.topic] = (schema.name if schema is not None else "", chan.message_encoding,
                                          chan.metadata.get("offered_qos_profiles", ""))
        for rec in reader.iter_metadata():
            if rec.name == CUSTOM_METADATA_RECORD:
                facts.custom.update(rec.metadata)
            elif rec.name == ROSBAG2_METADATA_RECORD:
                facts.ros_distro = rec.metadata.get("ROS_DISTRO", facts.ros_distro)
                facts.serialized_metadata = rec.metadata.get("serialized_metadata", facts.serialized_metadata)
    return facts


_RECORD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, uncompressed crc


def _zstd(data: bytes, size: int) -> bytes:
    return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))


def _lz4(data: bytes, size: int) -> bytes:
    return bytes(lz4.frame.decompress(data))


def _plain(data: bytes, size: int) -> bytes:
    return data


_DECOMPRESS: dict[str, Callable[[bytes, int], bytes]] = {"": _plain, "zstd": _zstd, "lz4": _lz4}


def _chunk_columns(fpath: Path, stream: IO[bytes], index: Any, chans: Mapping[int, tuple[str, str]]
                   ) -> tuple[list[int], list[int], list[int], list[bytes]]:
    """Channel ids, log times, publish times and data of the wanted message records of one chunk, in
    record order (CRC and sizes checked)."""
    stream.seek(index.chunk_start_offset)
    rec = stream.read(index.chunk_length)
    op, _length, _start, _end, size, crc = _CHUNK_HEAD.unpack_from(rec, 0)
    (clen,) = struct.unpack_from("<I", rec, _CHUNK_HEAD.size)
    pos = _CHUNK_HEAD.size + 4
    compression = rec[pos:pos + clen].decode("utf-8")
    pos += clen
    (dlen,) = struct.unpack_from("<Q", rec, pos)
    pos += 8
    if op != 0x06 or pos + dlen > len(rec) or compression not in _DECOMPRESS:
        raise BagFormatError(f"{fpath}: bad chunk record at offset {index.chunk_start_offset}; the bag "
                             "is damaged: rebuild its readable part with `recover`")
    raw = _DECOMPRESS[compression](rec[pos:pos + dlen], size)
    if len(raw) != size or (crc and zlib.crc32(raw) != crc):
        raise BagFormatError(f"{fpath}: chunk at offset {index.chunk_start_offset} fails its size/CRC "
                             "check; the bag is damaged: rebuild its readable part with `recover`")
    unpack_record, unpack_message = _RECORD.unpack_from, _MESSAGE_HEAD.unpack_from
    cids: list[int] = []
    logs: list[int] = []
    pubs: list[int] = []
    datas: list[bytes] = []
    add_cid, add_log, add_pub, add_data = cids.append, logs.append, pubs.append, datas.append
    pos, end = 0, len(raw)
    while pos < end:
        op, length = unpack_record(raw, pos)
        nxt = pos + 9 + length
        if nxt > end:
            raise BagFormatError(f"{fpath}: record overruns its chunk at offset "
                                 f"{index.chunk_start_offset}; rebuild the bag with `recover`")
        if op == 0x05:
            cid, _seq, log_ns, pub_ns = unpack_message(raw, pos + 9)
            if cid in chans:
                add_cid(cid)
                add_log(log_ns)
                add_pub(pub_ns)
                add_data(raw[pos + 31:nxt])
        pos = nxt
    return cids, logs, pubs, datas


def _chunk_messages(fpath: Path, stream: IO[bytes], index: Any, chans: Mapping[int, tuple[str, str]]
                    ) -> list[BagMessage]:
    """The wanted message records of one chunk in record order."""
    cids, logs, pubs, datas = _chunk_columns(fpath, stream, index, chans)
    return [BagMessage(*chans[c], lt, pt, d) for c, lt, pt, d in zip(cids, logs, pubs, datas, strict=True)]


@dataclass(frozen=True)
class RecordBatch:
    """Consecutive stored records (see :meth:`Bag.record_batches`): one entry per message."""

    topics: list[str]
    log_time_ns: npt.NDArray[np.int64]
    publish_time_ns: npt.NDArray[np.int64]
    data: list[bytes]

    def __len__(self) -> int:
        return len(self.data)


def _file_chunks(summary: Any, wanted: set[str], topics: Mapping[str, TopicInfo]
                 ) -> tuple[Any, dict[int, tuple[str, str]], list[Any]] | None:
    """(summary, wanted channel id -> (topic, type), the chunk indexes holding them in offset
    order) of a file's summary (read when the bag was opened); None without chunk indexes."""
    if summary is None or not summary.chunk_indexes:
        return None
    chans: dict[int, tuple[str, str]] = {}
    for cid, chan in summary.channels.items():
        if chan.topic in wanted:
            schema = summary.schemas.get(chan.schema_id)
            chans[cid] = (chan.topic, schema.name if schema is not None else topics[chan.topic].msgtype)
    indexes = [c for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
               if not c.message_index_offsets or any(cid in chans for cid in c.message_index_offsets)]
    return summary, chans, indexes


def _disjoint_in_time(indexes: Sequence[Any]) -> list[Any] | None:
    """The chunk indexes in log-time order when their time ranges do not overlap (ties in file
    order), else None."""
    by_time = sorted(indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
    for a, b in itertools.pairwise(by_time):
        if not (a.message_end_time < b.message_start_time or (
                a.message_end_time == b.message_start_time and a.chunk_start_offset < b.chunk_start_offset)):
            return None
    return by_time


def _file_records(fpath: Path, summary: Any, wanted: set[str], topics: Mapping[str, TopicInfo],
                  log_time_order: bool) -> Iterator[BagMessage]:
    """Message records of one file (see :meth:`Bag.records`); a chunk is decompressed when it is
    reached, so memory holds about one chunk (a few while chunks overlap in time)."""
    found = _file_chunks(summary, wanted, topics)
    with open(fpath, "rb") as stream:
        if found is None:  # messages outside chunks: the library reads them
            reader = make_reader(stream, validate_crcs=True)
            for schema, chan, msg in reader.iter_messages(topics=wanted, log_time_order=log_time_order):
                msgtype = schema.name if schema is not None else topics[chan.topic].msgtype
                yield BagMessage(chan.topic, msgtype, msg.log_time, msg.publish_time, msg.data)
            return
        _summary, chans, indexes = found
        if not log_time_order:
            for index in indexes:
                yield from _chunk_messages(fpath, stream, index, chans)
            return
        # log-time order; ties keep file order (chunk offset, record index), as the mcap library sorts
        by_time = _disjoint_in_time(indexes)
        if by_time is not None:  # the usual case: chunks one after the other in time, sorted inside
            for index in by_time:
                msgs = _chunk_messages(fpath, stream, index, chans)
                if any(a.log_time_ns > b.log_time_ns for a, b in itertools.pairwise(msgs)):
                    msgs.sort(key=lambda m: m.log_time_ns)  # stable: ties in record order
                yield from msgs
            return
        # overlapping chunks: a heap of chunk starts and messages, chunks opened when reached
        heap: list[tuple[int, int, int, int, Any]] = [(c.message_start_time, 0, c.chunk_start_offset, 0, c)
                                                     for c in indexes]
        heapq.heapify(heap)
        while heap:
            _log_ns, is_message, offset, _k, item = heapq.heappop(heap)
            if is_message:
                yield item
                continue
            for j, m in enumerate(_chunk_messages(fpath, stream, item, chans)):
                heapq.heappush(heap, (m.log_time_ns, 1, offset, j, m))


def _concat(batches: Sequence[RecordBatch]) -> RecordBatch:
    if len(batches) == 1:
        return batches[0]
    return RecordBatch([t for b in batches for t in b.topics], np.concatenate([b.log_time_ns for b in batches]),
                       np.concatenate([b.publish_time_ns for b in batches]), [d for b in batches for d in b.data])


def _same_qos(text: str, conn: Connection) -> bool:
    """The channel's offered_qos_profiles text holds the profiles rosbags parsed for ``conn``
    (libyaml through rbt_bag.qos; rosbags' own parser for what that refuses)."""
    try:
        return parse_offered_qos(text) == _qos_dicts(conn)
    except QosError:
        ext = conn.ext
        return isinstance(ext, ConnectionExtRosbag2) and parse_qos(text) == list(ext.offered_qos_profiles)


def _chunked(items: Iterable[BagMessage], size: int) -> Iterator[tuple[BagMessage, ...]]:
    it = iter(items)
    while group := tuple(itertools.islice(it, size)):
        yield group


def _qos_dicts(conn: Connection) -> list[dict[str, Any]]:
    """rosbags' parsed QoS of a connection as the version-8 profile dicts of :mod:`rbt_bag.qos`."""
    ext = conn.ext
    if not isinstance(ext, ConnectionExtRosbag2):
        return []
    out = []
    for q in ext.offered_qos_profiles:
        out.append(normalize_qos({
            "history": q.history.value, "depth": int(q.depth), "reliability": q.reliability.value,
            "durability": q.durability.value, "liveliness": q.liveliness.value,
            "deadline": {"sec": q.deadline.sec, "nsec": q.deadline.nsec},
            "lifespan": {"sec": q.lifespan.sec, "nsec": q.lifespan.nsec},
            "liveliness_lease_duration": {"sec": q.liveliness_lease_duration.sec,
                                          "nsec": q.liveliness_lease_duration.nsec},
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)}))
    return out


_NODE_NAME, _NODE_ARRAY, _NODE_SEQUENCE = 2, 3, 4


def _missing_types(store: Typestore, msgtype: str) -> list[str]:
    """Types ``msgtype`` refers to (transitively) that ``store`` has no definition of."""
    missing: list[str] = []
    seen = {msgtype}
    todo = [msgtype]
    while todo:
        name = todo.pop()
        if name not in store.fielddefs:
            missing.append(name)
            continue
        for _field, desc in store.fielddefs[name][1]:
            sub: str | None = None
            if desc[0] == _NODE_NAME:
                sub = str(desc[1])
            elif desc[0] in (_NODE_ARRAY, _NODE_SEQUENCE):
                inner: Any = desc[1]
                (subkind, subname), _count = inner
                if subkind == _NODE_NAME:
                    sub = str(subname)
            if sub is not None and sub not in seen:
                seen.add(sub)
                todo.append(sub)
    return sorted(missing)


def _is_service_text(text: str) -> bool:
    """A ``.srv``/``.action`` text (sections split by ``---``) rather than one message definition."""
    own = text.split("=" * 80, 1)[0]
    return any(line.strip() == "---" for line in own.splitlines())


def build_typestore(msgtype: str, encoding: str, text: str) -> tuple[Typestore | None, str]:
    """Types of one stored schema, in a store of their own; ``(None, problem)`` when unusable."""
    if not text.strip():
        return None, "empty schema: the bag stores no definition of this type"
    try:
        if encoding == "ros2msg":
            if _is_service_text(text):
                kind = "action" if "/action/" in msgtype else "service"
                return None, (f"the stored schema is {kind} text ('---' sections), not a message "
                              "definition rosbags can build this type from")
            types = get_types_from_msg(text, msgtype)
        elif encoding in ("ros2idl", "omgidl"):
            types = {}
            if text.startswith(f"{_IDL_SEPARATOR}IDL: "):
                for section in text.split(_IDL_SEPARATOR)[1:]:
                    _hdr, idl = section.split("\n", 1)
                    types.update(get_types_from_idl(idl))
            else:
                types.update(get_types_from_idl(text))
        else:
            return None, f"schema encoding {encoding!r} is not one rosbags parses"
        store = get_typestore(Stores.EMPTY)
        store.register(types)
    except Exception as exc:  # rosbags' parsers raise TypesysError, but also lark/other errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return None, f"{encoding} schema rosbags cannot parse ({type(exc).__name__}: {first})"
    missing = _missing_types(store, msgtype)
    if missing:
        return None, f"{encoding} schema does not define {', '.join(missing)}"
    return store, ""


@dataclass(frozen=True)
class TopicColumns:
    """Topics read in one pass and decoded column-wise (see :meth:`Bag.read_columns`)."""

    topics: list[str]
    #: index into ``topics`` of every message, in log-time order over all of them
    order: npt.NDArray[np.int64]
    log_time_ns: dict[str, npt.NDArray[np.int64]]
    #: topic -> field path -> column (:mod:`rbt_bag.cdr`)
    columns: dict[str, dict[str, Column]]


class Bag:
    """An opened bag. Use :func:`open_bag`; a context manager."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.files, self.metadata_yaml, listed = _mcap_files(self.path)
        self._readers: list[Reader] = []
        self._topics: dict[str, TopicInfo] = {}
        self._conns: dict[str, list[Connection]] = {}
        self._stores: dict[str, Typestore] = {}  # topic -> store
        self._type_stores: dict[str, Typestore] = {}  # msgtype -> store of its first readable topic
        self._warned: set[str] = set()
        try:
            self._facts = [_file_facts(f) for f in self.files]
            # a directory with metadata.yaml is one rosbags reader (split files merged by it); a bare
            # file, or a directory without usable metadata (a recovered or copied set), one per file
            units = [self.path] if listed else self.files
            for unit in units:
                reader = Reader(unit)
                reader.open()
                self._readers.append(reader)
            if listed and (disagree := self._metadata_disagrees()):
                # rosbags reads a topic's messages only from channels that match metadata.yaml (type,
                # encoding, QoS): read the files themselves rather than lose those messages
                warnings.warn(f"{self.path}: metadata.yaml and the MCAP channels disagree on {disagree}; "
                              "reading the channels of the files", SchemaWarning, stacklevel=3)
                self.close()
                for f in self.files:
                    reader = Reader(f)
                    reader.open()
                    self._readers.append(reader)
            self._index_topics()
        except BagFormatError:
            self.close()
            raise
        except Exception as exc:
            self.close()
            if not _is_damage(exc):
                raise
            raise BagFormatError(f"{self.path}: cannot read MCAP ({type(exc).__name__}: {exc}); "
                                 "if it is damaged, rebuild it with `recover`") from exc
        except BaseException:
            self.close()
            raise

    def _metadata_disagrees(self) -> list[str]:
        """Topics with messages whose metadata.yaml entry no channel of the files matches as rosbags
        requires (type, message encoding, offered QoS)."""
        out: list[str] = []
        for reader in self._readers:
            for conn in reader.connections:
                if not conn.msgcount:
                    continue
                ext = conn.ext
                ok = False
                for facts in self._facts:
                    chan = facts.channels.get(conn.topic)
                    if chan is not None and isinstance(ext, ConnectionExtRosbag2) and chan[0] == conn.msgtype \
                            and chan[1] == ext.serialization_format and _same_qos(chan[2], conn):
                        ok = True
                if not ok:
                    out.append(conn.topic)
        return out

    def _index_topics(self) -> None:
        hashes: dict[str, str] = {}
        for facts in self._facts:
            hashes.update(facts.type_hashes)
        built: dict[tuple[str, str, str], tuple[Typestore | None, str]] = {}
        for reader in self._readers:
            for conn in reader.connections:
                self._conns.setdefault(conn.topic, []).append(conn)
        for name, conns in self._conns.items():
            first = conns[0]
            msgtypes = list(dict.fromkeys(c.msgtype for c in conns))
            defs = list(dict.fromkeys((_FORMAT_NAMES.get(c.msgdef.format, ""), c.msgdef.data) for c in conns))
            encoding, text = defs[0]
            problem = ""
            store: Typestore | None = None
            if len(msgtypes) > 1:
                problem = f"the topic changes type between files: {' -> '.join(msgtypes)}"
            elif len(defs) > 1:
                problem = "the files store different schemas of this type"
            else:
                key = (first.msgtype, encoding, text)
                if key not in built:
                    built[key] = build_typestore(*key)
                store, problem = built[key]
            qos = _qos_dicts(first)
            self._topics[name] = TopicInfo(
                name=name, msgtype=first.msgtype, message_count=sum(c.msgcount for c in conns),
                offered_qos_profiles=dump_offered_qos(qos), msgdef=text, qos=qos, schema_encoding=encoding,
                type_description_hash=first.digest or hashes.get(name, ""), problem=problem)
            if store is not None:
                self._stores[name] = store
                self._type_stores.setdefault(first.msgtype, store)

    # --------------------------------------------------------------- queries
    def topics(self) -> dict[str, TopicInfo]:
        """Every topic, decodable or not (see :attr:`TopicInfo.problem`)."""
        return dict(self._topics)

    def unreadable_topics(self) -> dict[str, TopicInfo]:
        """The topics whose stored schema cannot decode them."""
        return {k: v for k, v in self._topics.items() if v.problem}

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self._topics.values())

    @property
    def custom_data(self) -> dict[str, str]:
        """rosbag2 ``custom_data`` (metadata.yaml, else the MCAP records)."""
        for meta in (self.metadata_yaml, *(f.rosbag2 for f in reversed(self._facts))):
            if meta and isinstance(meta.get("custom_data"), dict):
                return {str(k): str(v) for k, v in meta["custom_data"].items()}
        custom: dict[str, str] = {}
        for f in self._facts:
            custom.update(f.custom)
        return custom

    @property
    def metadata(self) -> dict[str, Any] | None:
        """``rosbag2_bagfile_information`` from metadata.yaml, else from the last file's record."""
        if self.metadata_yaml is not None:
            return self.metadata_yaml
        return next((m for f in reversed(self._facts) if (m := f.rosbag2) is not None), None)

    @property
    def ros_distro(self) -> str | None:
        """``ros_distro`` the bag records (metadata, else the MCAP ``rosbag2`` record); None if absent."""
        meta = self.metadata
        if meta is not None and meta.get("ros_distro") is not None:
            return str(meta["ros_distro"])
        return next((f.ros_distro for f in reversed(self._facts) if f.ros_distro is not None), None)

    def time_range_ns(self) -> tuple[int, int] | None:
        """(first, last) log time over all files, None for an empty bag."""
        spans = [(r.start_time, r.end_time - 1) for r in self._readers if r.message_count]
        if not spans:
            return None
        return min(s[0] for s in spans), max(s[1] for s in spans)

    def _check_topics(self, topics: Iterable[str] | None) -> list[str]:
        if topics is None:
            return list(self._topics)
        wanted = list(dict.fromkeys(topics))
        unknown = [t for t in wanted if t not in self._topics]
        if unknown:
            raise TopicError(f"topics {unknown} are not in {self.path}; it has {sorted(self._topics)}")
        return wanted

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Raw messages through rosbags in log-time order (a split bag's files one after the other,
        as rosbags reads them; :meth:`records` merges them); ``end_ns`` exclusive.

        Every requested topic is read, decodable or not; ``publish_time_ns`` is None.
        """
        for conn, log_ns, data in self._raw(self._check_topics(topics), start_ns, end_ns):
            yield BagMessage(conn.topic, conn.msgtype, log_ns, None, data)

    def _raw(self, topics: Iterable[str], start_ns: int | None = None, end_ns: int | None = None
             ) -> Iterator[tuple[Connection, int, bytes]]:
        """rosbags' (connection, log time, data) of ``topics``, merged over the readers."""
        wanted = set(topics)
        groups: list[Iterator[tuple[Connection, int, bytes]]] = []
        for reader in self._readers:
            conns = [c for c in reader.connections if c.topic in wanted]
            if conns:  # rosbags reads every connection when given none
                groups.append(reader.messages(connections=conns, start=start_ns, stop=end_ns))
        if not groups:
            return
        merged = groups[0] if len(groups) == 1 else heapq.merge(*groups, key=lambda x: x[1])
        try:
            yield from merged
        except BagFormatError:
            raise
        except Exception as exc:
            if not _is_damage(exc):
                raise
            raise _damage_error(self.path, "read its messages", exc) from exc

    def read_columns(self, topics: Iterable[str] | None = None) -> TopicColumns:
        """The decodable requested topics (others skipped with a :class:`SchemaWarning`) read in one
        pass and decoded column-wise (:func:`rbt_bag.cdr.decode_columns`: numpy views on the CDR
        arrays, rosbags for what has no column layout)."""
        names = self.readable(topics)
        index = {t: k for k, t in enumerate(names)}
        datas: list[list[bytes]] = [[] for _ in names]
        logs: list[list[int]] = [[] for _ in names]
        order: list[int] = []
        for conn, log_ns, data in self._raw(names):
            k = index[conn.topic]
            order.append(k)
            datas[k].append(data)
            logs[k].append(log_ns)
        columns: dict[str, dict[str, Column]] = {}
        for k, name in enumerate(names):
            msgtype = self._topics[name].msgtype
            try:
                columns[name] = decode_columns(self._stores[name], msgtype, datas[k])
            except Exception as exc:
                if not _is_damage(exc):
                    raise
                raise _damage_error(self.path, f"decode the {msgtype} messages of {name}", exc) from exc
        return TopicColumns(names, np.asarray(order, dtype=np.int64),
                            {t: np.asarray(logs[k], dtype=np.int64) for k, t in enumerate(names)}, columns)

    def records(self, topics: Iterable[str] | None = None, *, log_time_order: bool = True) -> Iterator[BagMessage]:
        """The stored message records with their publish times (what a faithful copy writes; rosbags
        does not read publish times), in log-time order over all files (ties: file order), or with
        ``log_time_order=False`` file by file as stored. Chunks are located through the mcap
        library's summary and checked against their CRC; a file without chunk indexes is read by the
        mcap library record by record."""
        wanted = set(self._check_topics(topics))
        try:
            per_file = [_file_records(f, facts.summary, wanted, self._topics, log_time_order)
                        for f, facts in zip(self.files, self._facts, strict=True)]
            if log_time_order and len(per_file) > 1:
                yield from heapq.merge(*per_file, key=lambda m: m.log_time_ns)
            else:
                for it in per_file:
                    yield from it
        except BagFormatError:
            raise
        except Exception as exc:
            if not _is_damage(exc):
                raise
            raise _damage_error(self.path, "read its messages", exc) from exc

    def record_batches(self, topics: Iterable[str] | None = None, size: int = 4096) -> Iterator[RecordBatch]:
        """:meth:`records` (log-time order) as column batches of about ``size`` messages (whole
        chunks when the bag is one file whose chunks follow each other in time, else runs of
        :meth:`records`): what a copy hands to :meth:`BagWriter.write_batch`."""
        wanted = set(self._check_topics(topics))
        pending: list[RecordBatch] = []
        count = 0
        for batch in self._chunk_batches(wanted):
            pending.append(batch)
            count += len(batch)
            if count >= size:
                yield _concat(pending)
                pending, count = [], 0
        if pending:
            yield _concat(pending)

    def _chunk_batches(self, wanted: set[str]) -> Iterator[RecordBatch]:
        try:
            found = _file_chunks(self._facts[0].summary, wanted, self._topics) if len(self.files) == 1 else None
            by_time = _disjoint_in_time(found[2]) if found is not None else None
            if found is None or by_time is None:
                yield from self._batched(self.records(wanted))
                return
            _summary, chans, _indexes = found
            with open(self.files[0], "rb") as stream:
                for index in by_time:
                    cids, logs, pubs, datas = _chunk_columns(self.files[0], stream, index, chans)
                    if not datas:
                        continue
                    log_arr = np.asarray(logs, dtype=np.int64)
                    pub_arr = np.asarray(pubs, dtype=np.int64)
                    names = [chans[c][0] for c in cids]
                    if (np.diff(log_arr) < 0).any():  # stable: ties keep record order
                        order = np.argsort(log_arr, kind="stable")
                        log_arr, pub_arr = log_arr[order], pub_arr[order]
                        ol = order.tolist()
                        names, datas = [names[i] for i in ol], [datas[i] for i in ol]
                    yield RecordBatch(names, log_arr, pub_arr, datas)
        except BagFormatError:
            raise
        except Exception as exc:
            if not _is_damage(exc):
                raise
            raise _damage_error(self.path, "read its messages", exc) from exc

    @staticmethod
    def _batched(messages: Iterable[BagMessage], size: int = 4096) -> Iterator[RecordBatch]:
        for group in _chunked(messages, size):
            yield RecordBatch([m.topic for m in group], np.asarray([m.log_time_ns for m in group], dtype=np.int64),
                              np.asarray([m.publish_time_ns for m in group], dtype=np.int64),
                              [m.data for m in group])

    def _warn_unreadable(self, names: Iterable[str]) -> None:
        for name in names:
            info = self._topics[name]
            if info.problem and name not in self._warned:
                self._warned.add(name)
                warnings.warn(f"{self.path}: topic {name} ({info.msgtype}) skipped: {info.problem}",
                              SchemaWarning, stacklevel=3)

    def readable(self, topics: Iterable[str] | None = None) -> list[str]:
        """The requested topics (default all) that can be decoded; the others are skipped with a
        :class:`SchemaWarning` naming topic, type and problem (once per topic and bag)."""
        wanted = self._check_topics(topics)
        self._warn_unreadable(wanted)
        return [t for t in wanted if not self._topics[t].problem]

    def decoded(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[tuple[BagMessage, Any]]:
        """``(raw message, decoded message)`` of the decodable requested topics in log-time order;
        the others are skipped with a :class:`SchemaWarning` (see :meth:`readable`)."""
        names = self.readable(topics)
        if not names:
            return
        for m in self.messages(names, start_ns, end_ns):
            yield m, self._deserialize(m.data, m.msgtype, self._stores[m.topic])

    def typestore(self, topic: str | None = None) -> Typestore:
        """Types built from the bag's stored schema of ``topic`` (default: of the first decodable
        topic of each type, all in one store).

        Raises:
            SchemaError: the topic's schema cannot decode it.
        """
        if topic is not None:
            return self._store(topic, None)
        store = get_typestore(Stores.EMPTY)
        for name in self._topics:
            if name in self._stores:
                store.register({k: v for k, v in self._stores[name].fielddefs.items() if k not in store.fielddefs})
        return store

    def _store(self, topic: str | None, msgtype: str | None) -> Typestore:
        if topic is not None:
            if topic not in self._topics:
                raise TopicError(f"topic {topic!r} is not in {self.path}")
            store = self._stores.get(topic)
            if store is None:
                info = self._topics[topic]
                raise SchemaError(f"{self.path}: topic {topic} ({info.msgtype}) cannot be decoded: {info.problem}")
            return store
        assert msgtype is not None
        store = self._type_stores.get(msgtype)
        if store is None:
            topics = [t for t, i in self._topics.items() if i.msgtype == msgtype]
            why = "; ".join(f"topic {t} ({msgtype}) cannot be decoded: {self._topics[t].problem}" for t in topics)
            raise SchemaError(f"{self.path}: {why or f'no topic has the type {msgtype}'}")
        return store

    def deserialize(self, data: bytes | memoryview, msgtype: str, topic: str | None = None) -> Any:
        """Decode CDR bytes of ``msgtype`` with the bag's own definitions (rosbags message object);
        ``topic`` picks that topic's schema (default: the first decodable topic of the type).

        Raises:
            SchemaError: no usable stored schema for the topic/type.
            BagFormatError: the bytes are damaged.
        """
        return self._deserialize(data, msgtype, self._store(topic, msgtype))

    def _deserialize(self, data: bytes | memoryview, msgtype: str, store: Typestore) -> Any:
        try:
            return store.deserialize_cdr(data, msgtype)
        except Exception as exc:
            if not _is_damage(exc):
                raise
            raise _damage_error(self.path, f"decode a {msgtype} message", exc) from exc

    def close(self) -> None:
        for reader in self._readers:
            with contextlib.suppress(Exception):  # closing a half-opened rosbags reader: nothing to keep
                reader.close()
        self._readers.clear()

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def open_bag(path: str | os.PathLike[str]) -> Bag:
    """Open a bag directory or a bare ``.mcap`` file.

    Raises:
        BagFormatError: missing, unreadable, unfinished (use ``recover``) or not a ros2 MCAP bag.
    """
    return Bag(path)


def list_topics(path: str | os.PathLike[str]) -> dict[str, TopicInfo]:
    """Topics of a bag with type, message count, offered QoS and schema problem."""
    with open_bag(path) as bag:
        return bag.topics()


def read_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Convenience: raw messages of a bag in log-time order (rosbags)."""
    with open_bag(path) as bag:
        yield from bag.messages(topics)


def read_decoded(path: str | os.PathLike[str], topics: Sequence[str] | None = None
                 ) -> Iterator[tuple[BagMessage, Any]]:
    """Convenience: ``(raw message, decoded message)`` pairs in log-time order; topics whose stored
    schema cannot decode them are skipped with a :class:`SchemaWarning`."""
    with open_bag(path) as bag:
        yield from bag.decoded(topics)
