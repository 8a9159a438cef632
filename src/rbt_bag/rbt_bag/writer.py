"""rosbag2-compatible MCAP bag writer (ROS-free).

A bag is a directory ``NAME/`` with ``metadata.yaml`` (rosbag2 version 8) and ``NAME_0.mcap``
(``NAME_1.mcap``, ... after a split). Each MCAP file uses profile ``ros2``, ``ros2msg`` schemas
with full dependency text, ``cdr`` channels carrying ``offered_qos_profiles`` and
``topic_type_hash``, zstd chunks with message indexes, statistics, summary offsets and a final
``rosbag2`` metadata record holding ``serialized_metadata`` and ``ROS_DISTRO``, as rosbag2's MCAP
plugin writes. The MCAP records are packed by :mod:`rbt_bag._mcap` (the mcap library's layout,
about a microsecond per message).

Provenance: ``ros_distro`` is the writing process's ``$ROS_DISTRO`` ('' when unset), and
``custom_data['rbt.recorded_by']`` says which program wrote the bag, on a ROS graph or offline.

Crash behaviour: records go straight to the file descriptor (no user-space buffer), chunks are
closed by size (``chunk_size_bytes``) and by span of log time (``chunk_interval_s``), so a killed
process leaves every closed chunk on disk; :func:`rbt_bag.recover.recover` rebuilds a bag from them.
An ``rbt_custom_data`` metadata record at the start of each file keeps the custom metadata
recoverable too.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NoReturn, Protocol

import numpy as np
import yaml

from ._mcap import COMPRESSIONS, McapFileWriter
from .errors import (
    BagClosedError,
    BagExistsError,
    BagPathError,
    BagWriteError,
    DiskFullError,
    TopicError,
)
from .qos import offered_qos_text
from .types import msg_definition, type_hash

#: rosbag2 metadata version written (read by Humble through Kilted).
METADATA_VERSION = 8
METADATA_FILENAME = "metadata.yaml"
#: MCAP metadata record names.
ROSBAG2_METADATA_RECORD = "rosbag2"
CUSTOM_METADATA_RECORD = "rbt_custom_data"
#: Defaults: 32 KiB chunks lose at most ~0.4 s of the cell's nominal stream on a crash.
DEFAULT_CHUNK_SIZE_BYTES = 32 * 1024
DEFAULT_CHUNK_INTERVAL_S = 1.0
#: custom_data key saying which program wrote the bag and whether it ran on a ROS graph
RECORDED_BY_KEY = "rbt.recorded_by"
_NS_PER_S = 1_000_000_000
#: compression names of WriterConfig -> MCAP chunk compression
_COMPRESSIONS = {"zstd": "zstd", "lz4": "lz4", "none": "", "": ""}
assert set(_COMPRESSIONS.values()) <= set(COMPRESSIONS)
_DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
#: libyaml's safe dumper when PyYAML has it (a large custom_data dumps several times faster)
_YAML_DUMPER: Any = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class RawFile(Protocol):
    """What the writer needs from an opened output file (``open(path, 'xb', buffering=0)``)."""

    def write(self, data: memoryview, /) -> int | None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


Opener = Callable[[Path], RawFile]


def ros_distro() -> str:
    """The ROS distribution of this process as rosbag2 records it: ``$ROS_DISTRO``, '' when unset."""
    return os.environ.get("ROS_DISTRO", "").strip()


def default_recorded_by() -> str:
    """What the writer knows about the program writing: its name, and whether rclpy is initialised in
    this process (``ROS node <prog>``) or not (``offline <prog>``). rclpy is looked up, never imported."""
    argv0 = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path("python")
    prog = argv0.parent.name if argv0.name == "__main__.py" else argv0.name  # python -m pkg: the package
    rclpy = sys.modules.get("rclpy")
    try:
        on_graph = bool(rclpy is not None and rclpy.ok())
    except Exception:  # a half-initialised rclpy: it is not a node writing
        on_graph = False
    return f"{'ROS node' if on_graph else 'offline'} {prog}"


def _default_opener(path: Path) -> RawFile:
    return open(path, "xb", buffering=0)


def _os_error(exc: OSError, what: str, path: Path) -> Exception:
    """Map an OSError to the typed bag error with a message saying what to do."""
    if exc.errno in _DISK_FULL_ERRNOS:
        return DiskFullError(exc.errno, f"disk full while {what} {path}: free space or record elsewhere; "
                                        "the bag so far can be rebuilt with `recover`")
    if isinstance(exc, FileExistsError):
        return BagExistsError(f"{path} already exists: bags are never overwritten, choose another --out")
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOTDIR, errno.ENOENT):
        return BagPathError(exc.errno, f"cannot {what} {path}: {os.strerror(exc.errno or 0)}")
    return BagWriteError(exc.errno, f"error while {what} {path}: {exc}")


class _Sink:
    """Unbuffered, position-tracking stream for mcap.Writer; maps OS errors to typed errors."""

    def __init__(self, raw: RawFile, path: Path) -> None:
        self._raw = raw
        self._path = path
        self._pos = 0

    def write(self, data: bytes | memoryview) -> int:
        view = memoryview(data)
        total = len(view)
        try:
            while view:
                n = self._raw.write(view)
                n = len(view) if n is None else n
                view = view[n:]
        except OSError as exc:
            raise _os_error(exc, "writing", self._path) from exc
        self._pos += total
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        try:
            self._raw.flush()
        except OSError as exc:
            raise _os_error(exc, "writing", self._path) from exc

    def fsync(self) -> None:
        fileno = getattr(self._raw, "fileno", None)
        if fileno is None:
            return
        try:
            os.fsync(fileno())
        except OSError as exc:
            raise _os_error(exc, "syncing", self._path) from exc

    def close(self) -> None:
        try:
            self._raw.close()
        except OSError as exc:
            raise _os_error(exc, "closing", self._path) from exc


@dataclass
class TopicStats:
    """Per-topic counters of one bag (all files)."""

    msgtype: str
    offered_qos_profiles: str
    message_count: int = 0
    byte_count: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None


@dataclass
class _Topic:
    name: str
    msgtype: str
    msgdef: str
    type_hash: str
    qos_text: str
    schema_encoding: str = "ros2msg"
    channel_id: int = 0  # in the current file
    sequence: int = 0


@dataclass
class _FileInfo:
    path: Path
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    closed: bool = False


@dataclass(frozen=True)
class WriterConfig:
    """Validated settings of a :class:`BagWriter`."""

    chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES
    compression: str = "zstd"
    split_size_bytes: int | None = None
    split_duration_s: float | None = None
    chunk_interval_s: float | None = DEFAULT_CHUNK_INTERVAL_S
    custom_metadata: Mapping[str, str] = field(default_factory=dict)
    recorded_by: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.chunk_size_bytes, int) or not 1 <= self.chunk_size_bytes <= 2**30:
            raise ValueError(f"chunk_size_bytes={self.chunk_size_bytes!r}: expected an integer in 1..2**30")
        if self.compression not in _COMPRESSIONS:
            raise ValueError(f"compression={self.compression!r}: expected one of 'zstd', 'lz4', 'none'")
        if self.split_size_bytes is not None and (
            not isinstance(self.split_size_bytes, int) or self.split_size_bytes < 4096
        ):
            raise ValueError(f"split_size_bytes={self.split_size_bytes!r}: expected None or an integer >= 4096")
        if self.split_duration_s is not None and not self.split_duration_s > 0.0:
            raise ValueError(f"split_duration_s={self.split_duration_s!r}: expected None or > 0 s")
        if self.chunk_interval_s is not None and not self.chunk_interval_s > 0.0:
            raise ValueError(f"chunk_interval_s={self.chunk_interval_s!r}: expected None or > 0 s")
        for key, value in self.custom_metadata.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise ValueError(f"custom_metadata[{key!r}]={value!r}: keys and values must be strings")
        if self.recorded_by is not None and not isinstance(self.recorded_by, str):
            raise ValueError(f"recorded_by={self.recorded_by!r}: expected a string or None")


class BagWriter:
    """Write a rosbag2 MCAP bag directory. Not thread-safe: use one writer thread.

    Args:
        path: bag directory to create; it must not exist (:class:`BagExistsError`).
        chunk_size_bytes: uncompressed size at which a chunk is closed and written.
        compression: chunk compression, ``'zstd'`` (default), ``'lz4'`` or ``'none'``.
        split_size_bytes: start a new ``_N.mcap`` file once the current one is this large.
        split_duration_s: start a new file once its messages span this much log time [s].
        custom_metadata: rosbag2 ``custom_data`` (str -> str), also stored in every MCAP file.
        chunk_interval_s: close a chunk once its messages span this much log time [s] (None: size only).
        opener: opens a new file for writing (tests inject failing files); default exclusive, unbuffered.
        recorded_by: stored as ``custom_data['rbt.recorded_by']`` (e.g. ``'offline estimate'``), replacing
            one in ``custom_metadata`` (copied from another bag, it names that bag's writer); None: the
            one in ``custom_metadata``, else :func:`default_recorded_by`; '': only the one in
            ``custom_metadata``, if any.

    ``ros_distro`` (metadata.yaml and the MCAP ``rosbag2`` record) is ``$ROS_DISTRO`` of the writing
    process, '' when it is unset: an offline tool does not claim a ROS distribution it never used.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
        compression: str = "zstd",
        split_size_bytes: int | None = None,
        split_duration_s: float | None = None,
        custom_metadata: Mapping[str, str] | None = None,
        chunk_interval_s: float | None = DEFAULT_CHUNK_INTERVAL_S,
        opener: Opener | None = None,
        recorded_by: str | None = None,
    ) -> None:
        self.config = WriterConfig(
            chunk_size_bytes=chunk_size_bytes, compression=compression, split_size_bytes=split_size_bytes,
            split_duration_s=split_duration_s, chunk_interval_s=chunk_interval_s,
            custom_metadata=dict(custom_metadata or {}), recorded_by=recorded_by,
        )
        self.path = Path(path)
        self._opener: Opener = opener or _default_opener
        self._custom: dict[str, str] = dict(self.config.custom_metadata)
        if recorded_by:
            self._custom[RECORDED_BY_KEY] = recorded_by
        elif recorded_by is None and RECORDED_BY_KEY not in self._custom:
            self._custom[RECORDED_BY_KEY] = default_recorded_by()
        self.ros_distro = ros_distro()
        self._chunk_interval_ns = (None if chunk_interval_s is None else chunk_interval_s * _NS_PER_S)
        self._splits = split_size_bytes is not None or split_duration_s is not None
        self._topics: dict[str, _Topic] = {}
        self._stats: dict[str, TopicStats] = {}
        self._files: list[_FileInfo] = []
        self._mcap: McapFileWriter | None = None
        self._sink: _Sink | None = None
        self._schema_ids: dict[tuple[str, str, str], int] = {}
        self._chunk_first_ns: int | None = None
        self._closed = False
        self._failed: BaseException | None = None
        if self.path.exists() or self.path.is_symlink():
            raise BagExistsError(f"{self.path} already exists: bags are never overwritten, choose another --out")
        try:
            self.path.mkdir(parents=True, exist_ok=False)
        except OSError as exc:
            raise _os_error(exc, "create bag directory", self.path) from exc
        self._open_file()

    # ------------------------------------------------------------------ public API
    @property
    def stats(self) -> dict[str, TopicStats]:
        """Per-topic counters (a copy)."""
        return {k: TopicStats(**vars(v)) for k, v in self._stats.items()}

    @property
    def files(self) -> list[Path]:
        """MCAP files of the bag so far."""
        return [f.path for f in self._files]

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def custom_metadata(self) -> dict[str, str]:
        return dict(self._custom)

    def set_custom_metadata(self, key: str, value: str) -> None:
        """Add or change one ``custom_data`` entry (written at close)."""
        if not isinstance(key, str) or not isinstance(value, str):
            raise ValueError(f"custom_metadata[{key!r}]={value!r}: keys and values must be strings")
        self._custom[key] = value

    def add_topic(
        self,
        name: str,
        msgtype: str,
        qos: str | Sequence[Mapping[str, Any]] | None = None,
        *,
        msgdef: str | None = None,
        type_description_hash: str | None = None,
        schema_encoding: str = "ros2msg",
    ) -> None:
        """Declare a topic. Adding it again with the same type is a no-op.

        Args:
            name: topic name as it should appear in the bag (e.g. ``/rbt/sensors/load_cell``).
            msgtype: ``pkg/msg/Type``.
            qos: offered QoS profiles: v8 YAML string, list of profile dicts, or None (unknown).
            msgdef: ``ros2msg`` schema text; default built by :func:`rbt_bag.types.msg_definition`.
            type_description_hash: ``RIHS01_...``; default computed from the type store.
            schema_encoding: of ``msgdef``: ``'ros2msg'``, ``'ros2idl'`` or ``''`` (no definition, as
                rosbag2 writes for a type it found no definition of); copies of other bags pass theirs.

        Raises:
            TopicError: the topic exists with a different type.
            UnknownTypeError: no definition for ``msgtype`` and none given.
        """
        self._check_open()
        if not name:
            raise TopicError("topic name must not be empty")
        if name in self._topics:
            if self._topics[name].msgtype != msgtype:
                raise TopicError(f"topic {name!r} already recorded as {self._topics[name].msgtype}, "
                                 f"cannot add it as {msgtype}")
            return
        if not isinstance(schema_encoding, str) or (schema_encoding == "" and msgdef):
            raise ValueError(f"schema_encoding={schema_encoding!r} for {name!r}: expected a string, '' only "
                             "with an empty msgdef")
        text = msgdef if msgdef is not None else msg_definition(msgtype)
        if type_description_hash is None:
            try:
                type_description_hash = type_hash(msgtype)
            except KeyError:
                if msgdef is None:
                    raise
                type_description_hash = ""
        topic = _Topic(name=name, msgtype=msgtype, msgdef=text, type_hash=type_description_hash,
                       qos_text=offered_qos_text(qos), schema_encoding=schema_encoding)
        self._topics[name] = topic
        self._stats[name] = TopicStats(msgtype=msgtype, offered_qos_profiles=topic.qos_text)
        self._guard(self._register, topic)

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def write(self, topic: str, data: bytes | memoryview, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized (CDR) message.

        Raises:
            TopicError: topic not added.
            DiskFullError, BagWriteError: the file could not be written (the writer is then failed).
        """
        if self._closed or self._failed is not None:
            self._check_open()
        top = self._topics.get(topic)
        if top is None:
            raise TopicError(f"topic {topic!r} was not added (add_topic first)")
        current = self._files[-1]
        if self._splits and current.message_count and self._split_due(current, log_time_ns):
            self._guard(self._split)
            current = self._files[-1]
        mcap = self._mcap
        assert mcap is not None
        if type(data) is not bytes:
            data = bytes(data)
        top.sequence += 1
        try:
            chunk_written = mcap.add_message(top.channel_id, log_time_ns, data, publish_time_ns,
                                             top.sequence & 0xFFFFFFFF)
        except OSError as exc:
            self._fail(exc)
        # bookkeeping
        if current.message_count:
            if log_time_ns < current.start_ns:  # type: ignore[operator]
                current.start_ns = log_time_ns
            elif log_time_ns > current.end_ns:  # type: ignore[operator]
                current.end_ns = log_time_ns
        else:
            current.start_ns = current.end_ns = log_time_ns
        current.message_count += 1
        st = self._stats[topic]
        if st.message_count:
            if log_time_ns < st.first_log_time_ns:  # type: ignore[operator]
                st.first_log_time_ns = log_time_ns
            elif log_time_ns > st.last_log_time_ns:  # type: ignore[operator]
                st.last_log_time_ns = log_time_ns
        else:
            st.first_log_time_ns = st.last_log_time_ns = log_time_ns
        st.message_count += 1
        st.byte_count += len(data)
        if chunk_written:  # the chunk was closed by size
            self._chunk_first_ns = None
        elif self._chunk_first_ns is None:
            self._chunk_first_ns = log_time_ns
        elif self._chunk_interval_ns is not None and log_time_ns - self._chunk_first_ns >= self._chunk_interval_ns:
            self.flush()

    def write_batch(self, topics: Sequence[str], datas: Sequence[bytes], log_times_ns: Sequence[int] | np.ndarray,
                    publish_times_ns: Sequence[int] | np.ndarray) -> None:
        """Append many serialized messages, in order: the same bag as :meth:`write` for each, with
        the records, the message index and the counters built column-wise (offline tools copying
        or writing whole bags). A writer that splits files or closes chunks by time writes them
        one by one.

        Raises:
            TopicError: a topic not added; ValueError: the columns differ in length.
            DiskFullError, BagWriteError: as :meth:`write`.
        """
        n = len(datas)
        if not (len(topics) == n == len(log_times_ns) == len(publish_times_ns)):
            raise ValueError(f"write_batch: {len(topics)} topics, {n} datas, {len(log_times_ns)} log times, "
                             f"{len(publish_times_ns)} publish times")
        if self._closed or self._failed is not None:
            self._check_open()
        if not n:
            return
        if self._splits or self._chunk_interval_ns is not None:
            for t, d, lt, pt in zip(topics, datas, log_times_ns, publish_times_ns, strict=True):
                self.write(t, d, int(lt), int(pt))
            return
        names = list(dict.fromkeys(topics))
        unknown = [t for t in names if t not in self._topics]
        if unknown:
            raise TopicError(f"topics {unknown} were not added (add_topic first)")
        code_of = {t: k for k, t in enumerate(names)}
        codes = np.fromiter((code_of[t] for t in topics), dtype=np.int64, count=n)
        logs = np.asarray(log_times_ns, dtype=np.int64)
        pubs = np.asarray(publish_times_ns, dtype=np.int64)
        datas = [d if type(d) is bytes else bytes(d) for d in datas]
        sizes = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        cids = np.empty(n, dtype=np.int64)
        seqs = np.empty(n, dtype=np.int64)
        for k, name in enumerate(names):
            top, st = self._topics[name], self._stats[name]
            sel = np.flatnonzero(codes == k)
            cids[sel] = top.channel_id
            seqs[sel] = top.sequence + 1 + np.arange(len(sel))
            top.sequence += len(sel)
            lo, hi = int(logs[sel].min()), int(logs[sel].max())
            if st.message_count:
                st.first_log_time_ns = min(st.first_log_time_ns, lo)  # type: ignore[type-var]
                st.last_log_time_ns = max(st.last_log_time_ns, hi)  # type: ignore[type-var]
            else:
                st.first_log_time_ns, st.last_log_time_ns = lo, hi
            st.message_count += len(sel)
            st.byte_count += int(sizes[sel].sum())
        assert self._mcap is not None
        try:
            self._mcap.add_messages(cids, logs, datas, pubs, seqs)
        except OSError as exc:
            self._fail(exc)
        current = self._files[-1]
        lo, hi = int(logs.min()), int(logs.max())
        if current.message_count:
            current.start_ns = min(current.start_ns, lo)  # type: ignore[type-var]
            current.end_ns = max(current.end_ns, hi)  # type: ignore[type-var]
        else:
            current.start_ns, current.end_ns = lo, hi
        current.message_count += n

    def flush(self, *, fsync: bool = False) -> None:
        """Close the open chunk (if any) and push it to the OS; ``fsync`` also to the disk."""
        self._check_open()
        assert self._mcap is not None and self._sink is not None
        self._guard(self._mcap.close_chunk)
        self._guard(self._sink.flush)
        self._chunk_first_ns = None
        if fsync:
            self._guard(self._sink.fsync)

    def close(self) -> None:
        """Finish the MCAP file (summary, statistics, indexes) and write metadata.yaml. Idempotent.

        Raises:
            BagWriteError: the writer failed earlier or finishing failed; the bag needs ``recover``.
        """
        if self._closed:
            return
        self._closed = True
        if self._failed is not None:
            self._abort_file()
            raise BagWriteError(errno.EIO, f"bag {self.path} is incomplete after an earlier write error "
                                           f"({self._failed}); rebuild it with `recover`")
        try:
            self._finish_file()
            self._write_metadata_yaml()
        except BaseException:
            self._abort_file()
            raise

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            with contextlib.suppress(Exception):
                self.close()

    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping as it stands (what close() writes)."""
        starts = [f.start_ns for f in self._files if f.start_ns is not None]
        ends = [f.end_ns for f in self._files if f.end_ns is not None]
        start = min(starts) if starts else 0
        duration = (max(ends) - start) if ends else 0
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(s.message_count for s in self._stats.values()),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": t.qos_text,
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": self._stats[t.name].message_count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.path.name for f in self._files],
            "files": [
                {
                    "path": f.path.name,
                    "starting_time": {"nanoseconds_since_epoch": f.start_ns or 0},
                    "duration": {"nanoseconds": (f.end_ns - f.start_ns)
                                 if f.start_ns is not None and f.end_ns is not None else 0},
                    "message_count": f.message_count,
                }
                for f in self._files
            ],
            "custom_data": dict(self._custom) or None,
            "ros_distro": self.ros_distro,
        }

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise BagClosedError(f"bag writer for {self.path} is closed")
        if self._failed is not None:
            raise BagClosedError(f"bag writer for {self.path} failed earlier ({self._failed}); "
                                 "close it and run `recover`")

    def _guard(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run a file operation; remember the first failure so the writer refuses further use."""
        try:
            return fn(*args)
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> NoReturn:
        err = exc if isinstance(exc, BagWriteError | BagPathError) else _os_error(exc, "writing", self.path)
        self._failed = err
        if err is exc:
            raise exc
        raise err from exc


    def _split_due(self, current: _FileInfo, log_time_ns: int) -> bool:
        cfg = self.config
        assert self._sink is not None
        if cfg.split_size_bytes is not None and self._sink.tell() >= cfg.split_size_bytes:
            return True
        return (cfg.split_duration_s is not None and current.start_ns is not None
                and log_time_ns - current.start_ns >= cfg.split_duration_s * _NS_PER_S)

    def _open_file(self) -> None:
        index = len(self._files)
        fpath = self.path / f"{self.path.name}_{index}.mcap"
        try:
            raw = self._opener(fpath)
        except OSError as exc:
            raise _os_error(exc, "create", fpath) from exc
        self._sink = _Sink(raw, fpath)
        self._files.append(_FileInfo(path=fpath))
        self._schema_ids = {}
        self._chunk_first_ns = None
        self._mcap = McapFileWriter(self._sink, chunk_size=self.config.chunk_size_bytes,
                                    compression=_COMPRESSIONS[self.config.compression])
        self._guard(self._mcap.start, "ros2", "rbt_bag")
        if self._custom:
            self._guard(self._mcap.add_metadata, CUSTOM_METADATA_RECORD, dict(self._custom))
        for topic in self._topics.values():
            self._register(topic)

    def _register(self, topic: _Topic) -> None:
        assert self._mcap is not None
        key = (topic.msgtype, topic.schema_encoding, topic.msgdef)
        schema_id = self._schema_ids.get(key)
        if schema_id is None:
            schema_id = self._mcap.register_schema(topic.msgtype, topic.schema_encoding, topic.msgdef.encode("utf-8"))
            self._schema_ids[key] = schema_id
        meta = {"offered_qos_profiles": topic.qos_text}
        if topic.type_hash:
            meta["topic_type_hash"] = topic.type_hash
        topic.channel_id = self._mcap.register_channel(topic.name, "cdr", schema_id, meta)

    def _finish_file(self) -> None:
        assert self._mcap is not None and self._sink is not None
        serialized = yaml.dump(self.metadata(), Dumper=_YAML_DUMPER, default_flow_style=False, sort_keys=False)
        self._mcap.add_metadata(ROSBAG2_METADATA_RECORD, {"serialized_metadata": serialized.strip(),
                                                          "ROS_DISTRO": self.ros_distro})
        self._mcap.finish()
        self._sink.fsync()
        self._sink.close()
        self._files[-1].closed = True
        self._mcap = None
        self._sink = None

    def _split(self) -> None:
        self._finish_file()
        self._open_file()

    def _abort_file(self) -> None:
        if self._sink is not None:
            with contextlib.suppress(OSError):
                self._sink.close()
        self._mcap = None
        self._sink = None

    def _write_metadata_yaml(self) -> None:
        text = yaml.dump({"rosbag2_bagfile_information": self.metadata()}, Dumper=_YAML_DUMPER,
                         default_flow_style=False, sort_keys=False)
        final = self.path / METADATA_FILENAME
        tmp = self.path / (METADATA_FILENAME + ".tmp")
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, final)
        except OSError as exc:
            raise _os_error(exc, "writing", final) from exc


__all__ = ["METADATA_VERSION", "RECORDED_BY_KEY", "BagWriter", "Opener", "RawFile", "TopicStats", "WriterConfig",
           "default_recorded_by", "ros_distro"]
