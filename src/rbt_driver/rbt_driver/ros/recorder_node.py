"""``recorder``: record topics into a rosbag2-compatible MCAP bag directory.

    ros2 run rbt_driver recorder --out BAG [--all | --topics T ... | --regex RE] [--exclude RE]
        [--split-size-bytes N] [--split-duration-s S] [--chunk-size-bytes N] [--start-paused]
        [--test-id ID] [--metadata KEY=VALUE ...] [--metadata-file YAML] [--licence TEXT]

Raw CDR subscriptions (no deserialise/serialise), log time = receive time, publish time = the
message's header stamp. Callbacks only queue bytes; one writer thread writes (rbt_bag.recording).
Topics are discovered continuously (late publishers are picked up); QoS is reliable /
transient_local only when every publisher offers it, and incompatible publishers are warned about.
Services (std_srvs/Trigger): ``~/pause``, ``~/resume``, ``~/stop``. SIGINT/SIGTERM finish the bag
(summary + metadata.yaml) and exit 0; after SIGKILL use ``recover``. Exit 1 on bag errors
(existing output, unwritable path, full disk).

Calibration: a recorded ``calibration`` topic (rbt_msgs/InertiaCalibration, transient local, so
a recorder started after the estimator still gets the current one) is in the bag like any topic,
and its latest message is also stored in ``custom_data["calibration"]`` at close (YAML: topic,
type, message fields), unless ``--calibration FILE`` was given: an explicit file wins.
Durability: under load the open chunk is closed and fsynced every second (``Recording``).
"""

from __future__ import annotations

import argparse
import getpass
import importlib
import os
import platform
import re
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import rclpy
import rclpy.logging
import rclpy.utilities
import yaml
from rbt_bag.errors import BagError
from rbt_bag.recording import QosChoice, Recording, TopicSelection, choose_qos, incompatible_with
from rbt_bag.writer import DEFAULT_CHUNK_SIZE_BYTES, BagWriter
from rbt_common.stamps import to_sec_nanosec
from rbt_tools.node_runner import run_node
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

#: Default licence of recorded test data (override with --licence).
DEFAULT_LICENCE = "CC-BY-4.0"
DISCOVERY_PERIOD_S = 0.2


def qos_to_dict(profile: QoSProfile) -> dict[str, Any]:
    """rclpy QoSProfile -> rbt_bag profile dict (rosbag2 v8 integers)."""

    def dur(d: Duration) -> dict[str, int]:
        sec, nsec = to_sec_nanosec(int(d.nanoseconds))
        return {"sec": sec, "nsec": nsec}

    return {
        "history": int(profile.history.value), "depth": int(profile.depth),
        "reliability": int(profile.reliability.value), "durability": int(profile.durability.value),
        "deadline": dur(profile.deadline), "lifespan": dur(profile.lifespan),
        "liveliness": int(profile.liveliness.value),
        "liveliness_lease_duration": dur(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def msg_class(msgtype: str) -> Any:
    """Import the Python class of ``pkg/msg/Type`` by name (no rosidl_runtime_py needed)."""
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def software_version() -> str:
    try:
        from importlib.metadata import version

        return f"rbt_driver {version('rbt_driver')}"
    except Exception:
        return "rbt_driver (version unknown)"


class RecorderNode(Node):
    def __init__(self, args: argparse.Namespace, writer: BagWriter) -> None:
        super().__init__("recorder")
        topics = tuple(self.resolve_topic_name(t) for t in args.topics)
        self.selection = TopicSelection(topics=topics, regex=args.regex, exclude=args.exclude,
                                        all_topics=args.all)
        self.recording = Recording(writer, queue_size=args.queue_size, paused=args.start_paused,
                                   on_error=self._writer_failed)
        self._choices: dict[str, QosChoice] = {}
        self._subs: dict[str, Any] = {}
        self._warned: set[tuple[str, str]] = set()
        self._waiting_logged = False
        self.stop_requested = threading.Event()
        self.failed: BaseException | None = None
        self.create_service(Trigger, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/resume", self._on_resume)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self.recording.start()
        what = ("all topics" if self.selection.records_all else
                f"topics {list(topics)}" + (f" + regex {args.regex!r}" if args.regex else ""))
        self.get_logger().info(f"recording {what} into {writer.path}"
                               f"{' (paused)' if args.start_paused else ''}")
        self._discover()

    # ---------------------------------------------------------------- discovery
    def _discover(self) -> None:
        if not self.context.ok():  # a signal shut the context down; main() finishes the bag
            return
        for topic, types in self.get_topic_names_and_types():
            if not self.selection.selects(topic):
                continue
            pubs = [p for p in self.get_publishers_info_by_topic(topic) if p.node_name != self.get_name()
                    or p.node_namespace != self.get_namespace()]
            if topic in self._subs:
                self._check_late_publishers(topic, pubs)
                continue
            if not pubs:
                continue  # only subscribers so far: wait for a publisher
            if len(types) > 1:
                self._warn_once(topic, f"several types on {topic} ({types}); recording {types[0]}")
            self._subscribe(topic, types[0], pubs)
        missing = [t for t in self.selection.topics if t not in self._subs]
        if missing and not self._waiting_logged:
            self._waiting_logged = True
            self.get_logger().info(f"waiting for publishers on {missing}")

    def _subscribe(self, topic: str, msgtype: str, pubs: Sequence[Any]) -> None:
        offered = [qos_to_dict(p.qos_profile) for p in pubs]
        choice = choose_qos(offered)
        for w in choice.warnings:
            self._warn_once(topic, f"{topic}: {w}")
        try:
            cls = msg_class(msgtype)
            self.recording.add_topic(topic, msgtype, offered)
        except (ImportError, AttributeError, ValueError, KeyError, BagError) as exc:
            self._warn_once(topic, f"cannot record {topic} ({msgtype}): {exc}")
            return
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=choice.depth,
            reliability=(ReliabilityPolicy.RELIABLE if choice.reliability == "reliable"
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if choice.durability == "transient_local"
                        else DurabilityPolicy.VOLATILE))
        recording = self.recording
        clock = self.get_clock()

        def callback(data: bytes, _topic: str = topic) -> None:
            recording.offer(_topic, data, clock.now().nanoseconds)

        def incompatible(info: Any, _t: str = topic) -> None:
            self._warn_once(_t, f"{_t}: a publisher has incompatible QoS (policy {info.last_policy_kind}); "
                                "its messages are not recorded")

        events = SubscriptionEventCallbacks(incompatible_qos=incompatible)
        self._subs[topic] = self.create_subscription(cls, topic, callback, qos, raw=True,
                                                     event_callbacks=events)
        self._choices[topic] = choice
        self.get_logger().info(f"subscribed {topic} [{msgtype}] {choice.reliability}/{choice.durability} "
                               f"depth {choice.depth} ({len(pubs)} publisher(s))")

    def _check_late_publishers(self, topic: str, pubs: Sequence[Any]) -> None:
        """A publisher that appeared later and cannot match: re-subscribe with the weaker QoS."""
        choice = self._choices[topic]
        for p in pubs:
            why = incompatible_with(choice, qos_to_dict(p.qos_profile))
            if why:
                self.get_logger().warning(f"{topic}: publisher {p.node_namespace}/{p.node_name}: {why}; "
                                          "re-subscribing with QoS every publisher offers")
                self.destroy_subscription(self._subs.pop(topic))
                self._subscribe(topic, self.recording.writer_msgtype(topic), pubs)
                return

    def _warn_once(self, key: str, text: str) -> None:
        if (key, text) not in self._warned:
            self._warned.add((key, text))
            self.get_logger().warning(text)

    # ---------------------------------------------------------------- services
    def _on_pause(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.recording.paused = True
        res.success, res.message = True, "paused"
        self.get_logger().info("paused")
        return res

    def _on_resume(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.recording.paused = False
        res.success, res.message = True, "recording"
        self.get_logger().info("resumed")
        return res

    def _on_stop(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.stop_requested.set()
        res.success, res.message = True, "stopping"
        return res

    def _writer_failed(self, exc: BaseException) -> None:
        self.failed = exc
        self.get_logger().error(f"writing the bag failed: {exc}")
        self.stop_requested.set()

    def finish(self) -> None:
        """Close the bag and log per-topic counts."""
        try:
            self.recording.stop()
        except BagError as exc:
            self.failed = self.failed or exc
            rclpy.logging.get_logger(self.get_name()).error(str(exc))
        # the context may be shut down already (signal): log without rosout
        logger = rclpy.logging.get_logger(self.get_name())
        for topic, c in sorted(self.recording.counts.items()):
            logger.info(f"{topic}: received {c.received}, written {c.written}, "
                                   f"dropped {c.dropped}, while paused {c.paused}")


def _custom_metadata(args: argparse.Namespace) -> dict[str, str]:
    meta: dict[str, str] = {
        "software_version": software_version(),
        "licence": args.licence,
        "provenance": yaml.safe_dump({
            "recorded_by": "rbt_driver recorder", "host": platform.node(), "user": getpass.getuser(),
            "start_time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "command": " ".join(sys.argv), "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", ""),
        }, sort_keys=False).strip(),
    }
    if args.test_id:
        meta["test_id"] = args.test_id
    if args.tester_config:
        meta["tester_configuration"] = Path(args.tester_config).read_text(encoding="utf-8")
    if args.calibration:
        meta["calibration"] = Path(args.calibration).read_text(encoding="utf-8")
    if args.metadata_file:
        loaded = yaml.safe_load(Path(args.metadata_file).read_text(encoding="utf-8")) or {}
        if not isinstance(loaded, Mapping):
            raise ValueError(f"--metadata-file {args.metadata_file}: expected a mapping")
        meta.update({str(k): v if isinstance(v, str) else yaml.safe_dump(v).strip() for k, v in loaded.items()})
    for item in args.metadata:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--metadata {item!r}: expected KEY=VALUE")
        meta[key] = value
    return meta


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="recorder", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", "-o", required=True, type=Path, help="bag directory to create (must not exist)")
    sel = p.add_argument_group("topic selection (default: all)")
    sel.add_argument("--all", "-a", action="store_true", help="record all topics (except /rosout, /parameter_events)")
    sel.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                     help="topics to record (relative names resolve in the node's namespace)")
    sel.add_argument("--regex", "-e", default=None, help="also record topics matching this regular expression")
    sel.add_argument("--exclude", "-x", default=None, help="do not record topics matching this expression")
    p.add_argument("--split-size-bytes", type=int, default=None, help="start a new file at this size [bytes]")
    p.add_argument("--split-duration-s", type=float, default=None, help="start a new file after this span [s]")
    p.add_argument("--chunk-size-bytes", type=int, default=DEFAULT_CHUNK_SIZE_BYTES,
                   help="MCAP chunk size [bytes]; smaller loses less on a crash")
    p.add_argument("--queue-size", type=int, default=20_000, help="messages buffered for the writer thread")
    p.add_argument("--start-paused", action="store_true", help="start paused (call ~/resume to record)")
    p.add_argument("--test-id", default="", help="test identifier stored in custom_data")
    p.add_argument("--tester-config", default=None, help="file (e.g. parameter YAML) stored as tester_configuration")
    p.add_argument("--calibration", default=None, help="calibration record file stored as custom_data calibration "
                        "(default: the latest message of a recorded calibration topic)")
    p.add_argument("--licence", default=DEFAULT_LICENCE, help="licence of the recorded data")
    p.add_argument("--metadata", action="append", default=[], metavar="KEY=VALUE", help="extra custom_data entry")
    p.add_argument("--metadata-file", default=None, help="YAML mapping merged into custom_data")
    return p


def _record(node: RecorderNode) -> None:
    """Spin until a signal or ``~/stop`` (its own executor: the stop request ends the loop)."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not node.stop_requested.is_set():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()


def _finish(node: RecorderNode) -> int:
    """Close the bag (also after a signal); exit 1 when writing it failed."""
    node.finish()
    if node.failed is not None:
        print(f"recorder: {node.failed}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    raw = sys.argv if argv is None else argv
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(raw)[1:])

    def build() -> RecorderNode:
        if args.regex:
            re.compile(args.regex)
        # after rclpy.init: the writer records that a ROS node wrote the bag
        writer = BagWriter(args.out, chunk_size_bytes=args.chunk_size_bytes, split_size_bytes=args.split_size_bytes,
                           split_duration_s=args.split_duration_s, custom_metadata=_custom_metadata(args))
        return RecorderNode(args, writer)

    # exit 1 on bag errors at start (existing output, unwritable path) and when writing failed
    return run_node("recorder", build, args=raw, spin=_record, on_exit=_finish,
                    startup_errors=(BagError, ValueError, OSError, re.error))


if __name__ == "__main__":
    sys.exit(main())
