"""Read rosbag2 MCAP bags (a bag directory or a bare ``.mcap``) without ROS.

Messages come out raw (CDR bytes) in log-time order across all files of a split bag, with their
topic, type, log and publish times. :meth:`Bag.deserialize` decodes them with types built from the
schemas stored in the bag itself (rosbags' parser), so bags from other machines and versions decode
without an installed type.

Damaged input never hangs and never leaks a library exception: CRCs are validated, and whatever
goes wrong while opening, iterating or decoding (truncation, flipped bits, bad schema text) is
raised as :class:`BagFormatError` naming the file; ``recover`` salvages the readable part.
"""

from __future__ import annotations

import heapq
import os
import re
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import BagFormatError, TopicError
from .qos import parse_offered_qos
from .writer import CUSTOM_METADATA_RECORD, METADATA_FILENAME, ROSBAG2_METADATA_RECORD


class BagMessage(NamedTuple):
    """One stored message."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag (merged over its files)."""

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: str
    msgdef: str
    qos: list[dict[str, Any]] = field(default_factory=list)


_SPLIT_INDEX = re.compile(r"_(\d+)\.mcap$")
#: What the mcap/zstd/lz4/rosbags libraries raise on damaged bytes (no common base class exists;
#: zstd and lz4 raise their own error types, rosbags SerdeError/TypesysError).
_DAMAGE = (McapError, EOFError, ValueError, OSError, struct.error, KeyError, IndexError, RuntimeError,
           AssertionError, TypeError, OverflowError, MemoryError)


def _damage_error(path: Path, what: str, exc: BaseException) -> BagFormatError:
    return BagFormatError(f"{path}: cannot {what} ({type(exc).__name__}: {exc}); the bag is damaged: "
                          "rebuild its readable part with `recover`")


def _is_damage(exc: BaseException) -> bool:
    if isinstance(exc, _DAMAGE):
        return True
    # zstandard.ZstdError, lz4's errors, rosbags SerdeError/TypesysError: match by module of the type
    mod = type(exc).__module__ or ""
    return mod.startswith(("zstandard", "lz4", "rosbags", "mcap"))


def _mcap_files(path: Path) -> tuple[list[Path], dict[str, Any] | None]:
    """MCAP files of a bag directory (metadata order, else split index) or the bare file."""
    if path.is_file():
        return [path], None
    if not path.is_dir():
        raise BagFormatError(f"{path}: no such bag directory or .mcap file")
    meta: dict[str, Any] | None = None
    meta_path = path / METADATA_FILENAME
    if meta_path.is_file():
        try:
            loaded = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
            meta = dict(loaded["rosbag2_bagfile_information"])
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagFormatError(f"{meta_path}: not a rosbag2 metadata file ({exc})") from None
        if meta.get("storage_identifier", "mcap") != "mcap":
            raise BagFormatError(f"{path}: storage {meta.get('storage_identifier')!r} is not mcap")
        files = [path / p for p in meta.get("relative_file_paths", [])]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagFormatError(f"{path}: files listed in metadata.yaml are missing: {missing}")
        if files:
            return files, meta

    def key(p: Path) -> tuple[int, str]:
        m = _SPLIT_INDEX.search(p.name)
        return (int(m.group(1)) if m else -1, p.name)

    files = sorted(path.glob("*.mcap"), key=key)
    if not files:
        raise BagFormatError(f"{path}: no .mcap files in the bag directory")
    return files, meta


class Bag:
    """An opened bag. Use :func:`open_bag`; a context manager."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.files, self.metadata_yaml = _mcap_files(self.path)
        self._streams: list[IO[bytes]] = []
        self._readers: list[McapReader] = []
        self._topics: dict[str, TopicInfo] = {}
        self._custom: dict[str, str] = {}
        self._rosbag2_meta: dict[str, Any] | None = None
        self._store: Typestore | None = None
        self._schemas: dict[str, str] = {}
        try:
            for fpath in self.files:
                stream = open(fpath, "rb")  # noqa: SIM115  (closed in close())
                self._streams.append(stream)
                reader = make_reader(stream, validate_crcs=True)
                self._readers.append(reader)
                self._scan(reader, fpath)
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

    def _scan(self, reader: McapReader, fpath: Path) -> None:
        header = reader.get_header()
        if header.profile != "ros2":
            raise BagFormatError(f"{fpath}: MCAP profile {header.profile!r}, expected 'ros2'")
        summary = reader.get_summary()
        if summary is None:
            raise BagFormatError(f"{fpath}: MCAP file has no summary (not closed); run `recover`")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        for cid, chan in summary.channels.items():
            schema = summary.schemas.get(chan.schema_id)
            if schema is None or schema.encoding != "ros2msg" or chan.message_encoding != "cdr":
                raise BagFormatError(f"{fpath}: channel {chan.topic!r} is not ros2msg/cdr")
            msgdef = schema.data.decode("utf-8")
            self._schemas.setdefault(schema.name, msgdef)
            qos_text = chan.metadata.get("offered_qos_profiles", "")
            old = self._topics.get(chan.topic)
            n = counts.get(cid, 0) + (old.message_count if old else 0)
            if old is not None and old.msgtype != schema.name:
                raise BagFormatError(f"{fpath}: topic {chan.topic!r} changes type "
                                     f"{old.msgtype} -> {schema.name}")
            self._topics[chan.topic] = TopicInfo(
                name=chan.topic, msgtype=schema.name, message_count=n, offered_qos_profiles=qos_text,
                msgdef=msgdef, qos=parse_offered_qos(qos_text))
        for rec in reader.iter_metadata():
            if rec.name == CUSTOM_METADATA_RECORD:
                self._custom.update(rec.metadata)
            elif rec.name == ROSBAG2_METADATA_RECORD and "serialized_metadata" in rec.metadata:
                try:
                    loaded = yaml.safe_load(rec.metadata["serialized_metadata"])
                except yaml.YAMLError:
                    loaded = None
                if isinstance(loaded, dict):
                    self._rosbag2_meta = loaded

    # --------------------------------------------------------------- queries
    def topics(self) -> dict[str, TopicInfo]:
        return dict(self._topics)

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self._topics.values())

    @property
    def custom_data(self) -> dict[str, str]:
        """rosbag2 ``custom_data`` (metadata.yaml, else the MCAP records)."""
        for meta in (self.metadata_yaml, self._rosbag2_meta):
            if meta and isinstance(meta.get("custom_data"), dict):
                return {str(k): str(v) for k, v in meta["custom_data"].items()}
        return dict(self._custom)

    @property
    def metadata(self) -> dict[str, Any] | None:
        """``rosbag2_bagfile_information`` from metadata.yaml, else from the last file's record."""
        return self.metadata_yaml if self.metadata_yaml is not None else self._rosbag2_meta

    def time_range_ns(self) -> tuple[int, int] | None:
        """(first, last) log time over all files, None for an empty bag."""
        lo: int | None = None
        hi: int | None = None
        for reader in self._readers:
            summary = reader.get_summary()
            st = summary.statistics if summary else None
            if st and st.message_count:
                lo = st.message_start_time if lo is None else min(lo, st.message_start_time)
                hi = st.message_end_time if hi is None else max(hi, st.message_end_time)
        return None if lo is None or hi is None else (lo, hi)

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Messages in log-time order (all files merged); ``end_ns`` exclusive."""
        wanted = None if topics is None else list(topics)
        if wanted is not None:
            unknown = [t for t in wanted if t not in self._topics]
            if unknown:
                raise TopicError(f"topics {unknown} are not in {self.path}; it has {sorted(self._topics)}")

        def one(reader: McapReader) -> Iterator[tuple[int, int, BagMessage]]:
            for seq, (schema, chan, msg) in enumerate(reader.iter_messages(
                    topics=wanted, starting_at=start_ns, ending_before=end_ns, log_time_order=True)):
                assert schema is not None
                yield msg.log_time, seq, BagMessage(chan.topic, schema.name, msg.log_time, msg.publish_time,
                                                    msg.data)

        try:
            for _t, _s, item in heapq.merge(*(one(r) for r in self._readers), key=lambda x: (x[0], x[1])):
                yield item
        except BagFormatError:
            raise
        except Exception as exc:
            if not _is_damage(exc):
                raise
            raise _damage_error(self.path, "read its messages", exc) from exc

    def typestore(self) -> Typestore:
        """Types built from the bag's own schemas."""
        if self._store is None:
            store = get_typestore(Stores.EMPTY)
            for name, text in self._schemas.items():
                try:
                    store.register(get_types_from_msg(text, name))
                except Exception as exc:
                    if not _is_damage(exc):
                        raise
                    raise _damage_error(self.path, f"parse the stored schema of {name}", exc) from exc
            self._store = store
        return self._store

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> Any:
        """Decode CDR bytes of ``msgtype`` with the bag's own definitions (rosbags message object).

        Raises:
            BagFormatError: the bytes or the stored schema are damaged.
        """
        store = self.typestore()
        try:
            return store.deserialize_cdr(data, msgtype)
        except Exception as exc:
            if not _is_damage(exc):
                raise
            raise _damage_error(self.path, f"decode a {msgtype} message", exc) from exc

    def close(self) -> None:
        for s in self._streams:
            s.close()
        self._streams.clear()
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
    """Topics of a bag with type, message count and offered QoS."""
    with open_bag(path) as bag:
        return bag.topics()


def read_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Convenience: raw messages of a bag in log-time order."""
    with open_bag(path) as bag:
        yield from bag.messages(topics)


def read_decoded(path: str | os.PathLike[str], topics: Iterable[str] | None = None
                 ) -> Iterator[tuple[BagMessage, Any]]:
    """Convenience: ``(raw message, decoded message)`` pairs in log-time order."""
    with open_bag(path) as bag:
        for msg in bag.messages(topics):
            yield msg, bag.deserialize(msg.data, msg.msgtype)
