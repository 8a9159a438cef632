"""ROS-free core of the recorder: topic selection, QoS choice, stamp extraction, writer thread.

The recorder node (``rbt_driver.ros.recorder_node``) only moves bytes from rclpy callbacks into
:meth:`Recording.offer`; everything that decides or writes lives here and is tested without ROS.
"""

from __future__ import annotations

import queue
import re
import struct
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import yaml

from .errors import BagError
from .qos import DURABILITY, RELIABILITY, normalize_qos
from .types import typestore
from .writer import BagWriter

#: Topics ``--all`` leaves out unless named explicitly (ROS infrastructure, not test data).
DEFAULT_EXCLUDED = ("/rosout", "/parameter_events")
#: Message types whose latest recorded message is stored in ``custom_data`` at close (type -> key),
#: unless the key was set explicitly (e.g. ``recorder --calibration FILE``).
LATEST_TO_METADATA: Mapping[str, str] = {"rbt_msgs/msg/InertiaCalibration": "calibration"}
_STAMP_TYPES = ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")
_CDR_HEADER = 4
_NODETYPE_NAME = 2  # rosbags Nodetype.NAME: a nested message field


@dataclass(frozen=True)
class TopicSelection:
    """Which topics to record. ``topics`` and ``regex`` add, ``exclude`` removes; nothing given = all."""

    topics: tuple[str, ...] = ()
    regex: str | None = None
    exclude: str | None = None
    all_topics: bool = False

    def __post_init__(self) -> None:
        for name, pattern in (("regex", self.regex), ("exclude", self.exclude)):
            if pattern is not None:
                try:
                    re.compile(pattern)
                except re.error as exc:
                    raise ValueError(f"{name}={pattern!r}: not a valid regular expression ({exc})") from None
        bad = [t for t in self.topics if not t.startswith("/")]
        if bad:
            raise ValueError(f"topics={bad!r}: names must be absolute (resolve them first)")

    @property
    def records_all(self) -> bool:
        return self.all_topics or (not self.topics and self.regex is None)

    def selects(self, topic: str) -> bool:
        if self.exclude is not None and re.search(self.exclude, topic):
            return topic in self.topics  # an explicit name beats the exclude pattern
        if topic in self.topics:
            return True
        if self.regex is not None and re.search(self.regex, topic):
            return True
        return self.records_all and topic not in DEFAULT_EXCLUDED


@dataclass(frozen=True)
class QosChoice:
    """Subscription QoS for a topic, given what its publishers offer."""

    reliability: str        # 'reliable' | 'best_effort'
    durability: str         # 'transient_local' | 'volatile'
    depth: int
    warnings: tuple[str, ...] = ()


#: Smallest subscription depth: joining a running transient-local publisher delivers its whole
#: history (sim_plant: 100 blocks) at once; a queue of only that depth then evicts the oldest unread
#: block as soon as one live block arrives before the executor drains it (a gap seen in graph tests).
MIN_SUBSCRIPTION_DEPTH = 1000


def choose_qos(offered: Sequence[Mapping[str, Any]], *, min_depth: int = MIN_SUBSCRIPTION_DEPTH) -> QosChoice:
    """rosbag2's rule: reliable / transient_local only when *every* publisher offers it.

    A reliable subscription does not match a best-effort publisher, and a transient-local one does
    not match a volatile publisher, so mixing them would silently lose those publishers. Depth is
    the largest offered depth, at least ``min_depth`` (the queue absorbs bursts and the history replay).
    """
    profiles = [normalize_qos(p) for p in offered]
    if not profiles:
        return QosChoice("reliable", "volatile", min_depth, ("no publisher: defaults used",))
    rel = [p["reliability"] for p in profiles]
    dur = [p["durability"] for p in profiles]
    all_reliable = all(r == RELIABILITY["reliable"] for r in rel)
    all_tl = all(d == DURABILITY["transient_local"] for d in dur)
    warnings: list[str] = []
    if not all_reliable and any(r == RELIABILITY["reliable"] for r in rel):
        warnings.append("publishers mix reliable and best_effort: subscribing best_effort (may lose messages)")
    if not all_tl and any(d == DURABILITY["transient_local"] for d in dur):
        warnings.append("publishers mix transient_local and volatile: subscribing volatile "
                        "(late-joining history is not recorded)")
    depth = max([min_depth, *[int(p["depth"]) for p in profiles]])
    return QosChoice("reliable" if all_reliable else "best_effort",
                     "transient_local" if all_tl else "volatile", depth, tuple(warnings))


def incompatible_with(choice: QosChoice, profile: Mapping[str, Any]) -> str | None:
    """Why a (new) publisher offering ``profile`` cannot match an existing subscription, or None."""
    p = normalize_qos(profile)
    if choice.reliability == "reliable" and p["reliability"] == RELIABILITY["best_effort"]:
        return "publisher is best_effort, recorder subscribed reliable"
    if choice.durability == "transient_local" and p["durability"] == DURABILITY["volatile"]:
        return "publisher is volatile, recorder subscribed transient_local"
    return None


def stamp_reader(msgtype: str) -> Callable[[bytes], int | None] | None:
    """A function reading the header stamp [ns] straight from CDR bytes, if the type starts with one.

    Types whose first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time`` carry the
    stamp right after the 4-byte CDR encapsulation header (int32 sec, uint32 nanosec, aligned).
    """
    try:
        fields = typestore().fielddefs[msgtype][1]
    except KeyError:
        return None
    if not fields or int(fields[0][1][0]) != _NODETYPE_NAME or fields[0][1][1] not in _STAMP_TYPES:
        return None

    def read(data: bytes) -> int | None:
        if len(data) < _CDR_HEADER + 8:
            return None
        little = data[1] & 1  # encapsulation id 0x0001 = CDR_LE, 0x0000 = CDR_BE
        sec, nsec = struct.unpack_from("<iI" if little else ">iI", data, _CDR_HEADER)
        return int(sec) * 1_000_000_000 + int(nsec)

    return read


def message_to_plain(msg: Any) -> Any:
    """A decoded (rosbags) message as plain YAML-able data: dicts, lists, numbers, strings."""
    if hasattr(msg, "__dataclass_fields__"):
        return {name: message_to_plain(getattr(msg, name)) for name in msg.__dataclass_fields__
                if name != "__msgtype__"}
    if hasattr(msg, "tolist"):  # numpy arrays and scalars
        return msg.tolist()
    if isinstance(msg, list | tuple):
        return [message_to_plain(v) for v in msg]
    return msg


def latest_message_yaml(topic: str, msgtype: str, data: bytes) -> str:
    """The ``custom_data`` text for the latest message of a topic: topic, type and its fields."""
    decoded = typestore().deserialize_cdr(data, msgtype)
    text: str = yaml.safe_dump({"topic": topic, "type": msgtype, "message": message_to_plain(decoded)},
                               sort_keys=False)
    return text.strip()


@dataclass
class TopicCounts:
    """Per-topic recorder counters."""

    received: int = 0
    written: int = 0
    dropped: int = 0      # queue full
    paused: int = 0       # arrived while paused (not recorded on purpose)


@dataclass
class _Item:
    topic: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass
class Recording:
    """A bounded queue between subscription callbacks and one writer thread.

    ``offer`` never blocks: when the queue is full the message is dropped and counted. The thread
    writes and closes the open chunk when idle for ``idle_flush_s``; under continuous load it closes
    the chunk and fsyncs every ``fsync_period_s`` (so a crash or power loss loses at most about that
    much); when idle it fsyncs at most every ``fsync_period_s`` too. ``clock`` (monotonic seconds)
    is injectable for tests.

    The latest message of each type in ``latest_to_metadata`` that was queued for writing is stored
    in ``custom_data`` under its key at :meth:`stop` (decoded, as YAML), unless that key is set already.
    """

    writer: BagWriter
    queue_size: int = 10_000
    idle_flush_s: float = 0.25
    fsync_period_s: float = 1.0
    paused: bool = False
    on_error: Callable[[BaseException], None] | None = None
    counts: dict[str, TopicCounts] = field(default_factory=dict)
    stamp_readers: dict[str, Callable[[bytes], int | None] | None] = field(default_factory=dict)
    error: BaseException | None = None
    clock: Callable[[], float] = time.monotonic
    latest_to_metadata: Mapping[str, str] = field(default_factory=lambda: dict(LATEST_TO_METADATA))

    def __post_init__(self) -> None:
        if self.queue_size < 1:
            raise ValueError(f"queue_size={self.queue_size}: expected >= 1")
        self._queue: queue.Queue[_Item | None] = queue.Queue(maxsize=self.queue_size)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="rbt_bag-writer", daemon=True)
        self._started = False
        self._stopped = False
        self._msgtypes: dict[str, str] = {}
        self._latest: dict[str, tuple[str, str, bytes]] = {}  # key -> (topic, msgtype, data)

    # called from the ROS side
    def add_topic(self, name: str, msgtype: str, qos: Sequence[Mapping[str, Any]] | str | None) -> None:
        """Register a topic (call before offering its messages; thread-safe)."""
        with self._lock:
            self.counts.setdefault(name, TopicCounts())
            self.stamp_readers[name] = stamp_reader(msgtype)
            self.writer.add_topic(name, msgtype, qos)
            self._msgtypes[name] = msgtype

    def writer_msgtype(self, name: str) -> str:
        """Type a topic was added with."""
        return self.writer.stats[name].msgtype

    def start(self) -> None:
        if not self._started:
            self._started = True
            self._thread.start()

    def offer(self, topic: str, data: bytes, receive_time_ns: int) -> bool:
        """Queue one message (log time = receive time, publish time = its header stamp if any)."""
        c = self.counts[topic]
        c.received += 1
        if self.paused:
            c.paused += 1
            return False
        reader = self.stamp_readers.get(topic)
        stamp = reader(data) if reader is not None else None
        try:
            self._queue.put_nowait(_Item(topic, data, receive_time_ns,
                                         stamp if stamp is not None else receive_time_ns))
        except queue.Full:
            c.dropped += 1
            return False
        key = self.latest_to_metadata.get(self._msgtypes.get(topic, ""))
        if key is not None:
            self._latest[key] = (topic, self._msgtypes[topic], data)
        return True

    def stop(self, timeout_s: float = 4.0) -> None:
        """Drain the queue, finish the bag (summary + metadata.yaml). Idempotent.

        Raises:
            BagError: the writer failed (the bag needs ``recover``).
        """
        if self._stopped:
            return
        self._stopped = True
        if self._started:
            deadline = time.monotonic() + timeout_s
            while True:
                try:
                    self._queue.put(None, timeout=0.05)
                    break
                except queue.Full:
                    if not self._thread.is_alive() or time.monotonic() > deadline:
                        break
            self._thread.join(max(0.0, deadline - time.monotonic()))
        with self._lock:
            self.writer.set_custom_metadata("rbt_recorder_counts", self.counts_yaml())
            for key, (topic, msgtype, data) in sorted(self._latest.items()):
                if key in self.writer.custom_metadata:
                    continue  # set explicitly (e.g. --calibration FILE): that wins
                try:
                    self.writer.set_custom_metadata(key, latest_message_yaml(topic, msgtype, data))
                except Exception as exc:  # undecodable bytes must not cost the bag; say why instead
                    self.writer.set_custom_metadata(key + "_error", f"latest {topic} not decodable: {exc}")
            self.writer.close()

    def counts_yaml(self) -> str:
        text: str = yaml.safe_dump({t: vars(c) for t, c in sorted(self.counts.items())}, sort_keys=False)
        return text

    # writer thread
    def _run(self) -> None:
        last_sync = self.clock()
        dirty = False
        while True:
            try:
                item: _Item | None = self._queue.get(timeout=self.idle_flush_s)
                idle = False
            except queue.Empty:
                item, idle = None, True
            try:
                if idle:  # close the chunk so that a crash loses nothing that arrived before
                    if dirty:
                        with self._lock:
                            now = self.clock()
                            sync = now - last_sync >= self.fsync_period_s
                            self.writer.flush(fsync=sync)
                            if sync:
                                last_sync = now
                        dirty = False
                    continue
                if item is None:
                    return
                with self._lock:
                    self.writer.write(item.topic, item.data, item.log_time_ns, item.publish_time_ns)
                    now = self.clock()
                    if now - last_sync >= self.fsync_period_s:
                        # continuous load never goes idle: close the chunk and sync it anyway
                        self.writer.flush(fsync=True)
                        last_sync = now
                        dirty = False
                    else:
                        dirty = True
                self.counts[item.topic].written += 1
            except BagError as exc:
                self.error = exc
                if self.on_error is not None:
                    self.on_error(exc)
                # keep draining so that offer() never blocks; count what is lost
                self._drain_after_error()
                return

    def _drain_after_error(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=0.5)
            except queue.Empty:
                if self._stopped:
                    return
                continue
            if item is None:
                return
            self.counts[item.topic].dropped += 1
