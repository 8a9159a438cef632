"""``replay``: publish a bag's messages back onto the graph.

    ros2 run rbt_estimator replay BAG [--rate FACTOR] [--loop] [--start-offset-s S] [--clock [HZ]]
        [--topics T ...] [--wait-for-subscribers-s S]

BAG is a bag directory or a bare ``.mcap``. Messages go out as raw CDR (no deserialisation) in
log-time order, each topic with the QoS recorded in the bag (reliable/volatile depth 100 when
the bag has none), paced by log time divided by ``--rate``. ``--clock`` publishes ``/clock``
(rosgraph_msgs/Clock) with the bag time so that nodes with ``use_sim_time`` follow the replay.
SIGINT/SIGTERM stop it (exit 0).

Each topic is published with the installed class of its type (``pkg/msg/T``; a service's event
topic ``pkg/srv/T_Event`` with the service's event class). A topic whose type is not installed
here (package missing, or no such type in it) is skipped with a warning naming topic and type;
asked for with ``--topics`` it is an error (exit 1), as it is when no topic is left.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import rclpy
import rclpy.logging
import rclpy.utilities
from rbt_bag.errors import BagError, UnknownTypeError
from rbt_bag.qos import DURABILITY, RELIABILITY
from rbt_bag.reader import Bag, open_bag
from rbt_tools.node_runner import run_node
from rbt_tools.stamps import set_stamp
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

DEFAULT_DEPTH = 100
DEFAULT_CLOCK_HZ = 100.0
#: Longest single sleep, so that a stop request is noticed promptly [s].
MAX_SLEEP_S = 0.05


def replay_qos(offered: Sequence[Mapping[str, Any]]) -> QoSProfile:
    """Publisher QoS from the recorded offered profiles: the most compatible that keeps guarantees.

    A reliable publisher also serves best-effort subscribers, and a transient-local one serves
    volatile subscribers, so either is chosen if any recorded publisher offered it.
    """
    if not offered:
        return QoSProfile(depth=DEFAULT_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    reliable = any(p["reliability"] == RELIABILITY["reliable"] for p in offered)
    tl = any(p["durability"] == DURABILITY["transient_local"] for p in offered)
    depth = max([1, *[int(p["depth"]) for p in offered]])
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if tl else DurabilityPolicy.VOLATILE)


_INTERFACE_KINDS = ("msg", "srv", "action")


def msg_class(msgtype: str) -> Any:
    """The installed Python class of ``pkg/msg/Type``, ``pkg/srv/Type_Event`` (a service's event
    topic; also ``_Request``/``_Response``) or ``pkg/action/Type_...``.

    Raises:
        UnknownTypeError: not an interface type name, its package is not installed here, or the
            package has no such type (the message says which).
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] not in _INTERFACE_KINDS or not all(parts):
        raise UnknownTypeError(f"{msgtype!r} is not a ROS 2 interface type (pkg/msg|srv|action/Name)")
    pkg, kind, name = parts
    try:
        module = importlib.import_module(f"{pkg}.{kind}")
    except ImportError as exc:
        raise UnknownTypeError(f"package {pkg} is not installed here ({type(exc).__name__}: {exc})") from None
    cls = getattr(module, name, None)
    if cls is None and kind != "msg" and "_" in name:
        # the parts of a service or action (X_Event, X_Request, X_FeedbackMessage, X_SendGoal_Event)
        # are classes of the interface's own module, e.g. example_interfaces.srv._add_two_ints
        base = name.split("_", 1)[0]
        snake = re.sub(r"([a-z0-9])([A-Z])", r"\1_\2", re.sub(r"(.)([A-Z][a-z]+)", r"\1_\2", base)).lower()
        try:
            cls = getattr(importlib.import_module(f"{pkg}.{kind}._{snake}"), name, None)
        except ImportError:
            cls = None
    if cls is None:
        raise UnknownTypeError(f"{pkg}.{kind} has no {name} (another version of the package?)")
    return cls


def publishable(topics: Mapping[str, str], selected: Sequence[str], explicit: bool,
                resolve: Callable[[str], Any] = msg_class) -> tuple[dict[str, Any], dict[str, str]]:
    """Classes of the topics to replay (topic -> msgtype in ``topics``) and the skipped ones with
    the reason. A topic the user asked for (``explicit``) that cannot be published is an error;
    of all the bag's topics, those are skipped (and it is an error only when none is left).

    Raises:
        BagError: names every such topic with its type and why.
    """
    classes: dict[str, Any] = {}
    skipped: dict[str, str] = {}
    for name in selected:
        try:
            classes[name] = resolve(topics[name])
        except UnknownTypeError as exc:
            skipped[name] = f"{topics[name]}: {exc}"
    if skipped and (explicit or not classes):
        detail = "; ".join(f"{t} ({why})" for t, why in skipped.items())
        raise BagError(f"cannot replay {detail}" if explicit else f"no topic of the bag can be replayed: {detail}")
    return classes, skipped


class Replayer(Node):
    def __init__(self, bag: Bag, args: argparse.Namespace) -> None:
        super().__init__("replay")
        self.bag = bag
        self.args = args
        topics = bag.topics()
        selected = args.topics or list(topics)
        unknown = [t for t in selected if t not in topics]
        if unknown:
            raise BagError(f"topics {unknown} are not in the bag; it has {sorted(topics)}")
        self.failed: BagError | None = None  # a bag that could not be read to its end
        classes, skipped = publishable({t: i.msgtype for t, i in topics.items()}, selected, bool(args.topics))
        for name, why in skipped.items():
            self.get_logger().warning(f"skipped topic {name} ({why})")
        self.pubs: dict[str, Any] = {}
        for name, cls in classes.items():
            self.pubs[name] = self.create_publisher(cls, name, replay_qos(topics[name].qos))
        self.clock_pub = (self.create_publisher(Clock, "/clock", QoSProfile(depth=10))
                          if args.clock is not None else None)
        self.published = 0

    def wait_for_subscribers(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while rclpy.ok() and time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                return
            rclpy.spin_once(self, timeout_sec=MAX_SLEEP_S)
        missing = [t for t, p in self.pubs.items() if p.get_subscription_count() == 0]
        if missing:
            self.get_logger().warning(f"no subscriber on {missing} after {timeout_s} s; replaying anyway")

    def _publish_clock(self, bag_time_ns: int) -> None:
        if self.clock_pub is not None:
            msg = Clock()
            set_stamp(msg.clock, bag_time_ns)
            self.clock_pub.publish(msg)

    def play_once(self) -> bool:
        """One pass over the bag; False when stopped early."""
        span = self.bag.time_range_ns()
        if span is None:
            return True
        t0 = span[0] + int(self.args.start_offset_s * 1e9)
        rate = self.args.rate
        clock_period_s = 1.0 / self.args.clock if self.args.clock else None
        wall0 = time.monotonic()
        next_clock = wall0
        for msg in self.bag.messages(list(self.pubs), start_ns=t0):
            target = wall0 + (msg.log_time_ns - t0) / 1e9 / rate
            while True:
                if not rclpy.ok():
                    return False
                now = time.monotonic()
                if clock_period_s is not None and next_clock <= now:
                    self._publish_clock(t0 + int((now - wall0) * rate * 1e9))
                    next_clock += clock_period_s
                if now >= target:
                    break
                wake = target if clock_period_s is None else min(target, next_clock)
                time.sleep(min(MAX_SLEEP_S, max(0.0, wake - now)))
            self.pubs[msg.topic].publish(msg.data)
            self.published += 1
        return True

    def wait_acked(self, timeout_s: float) -> None:
        for pub in self.pubs.values():
            if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                pub.wait_for_all_acked(Duration(seconds=timeout_s))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="replay", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, metavar="BAG", help="bag directory or .mcap file")
    p.add_argument("--rate", "-r", type=float, default=1.0, help="playback speed factor (> 0); 2 = twice as fast")
    p.add_argument("--loop", "-l", action="store_true", help="play again from the start when done")
    p.add_argument("--start-offset-s", type=float, default=0.0, help="skip this much bag time at the start [s]")
    p.add_argument("--clock", type=float, nargs="?", const=DEFAULT_CLOCK_HZ, default=None, metavar="HZ",
                   help=f"publish /clock at HZ (default {DEFAULT_CLOCK_HZ:g} Hz when given)")
    p.add_argument("--topics", nargs="+", default=[], help="replay only these topics")
    p.add_argument("--wait-for-subscribers-s", type=float, default=0.0,
                   help="before playing, wait up to this long for a subscriber on every topic [s]")
    p.add_argument("--ack-timeout-s", type=float, default=5.0,
                   help="at the end, wait up to this long for reliable subscribers to acknowledge [s]")
    return p


def _play(node: Replayer) -> None:
    args = node.args
    if args.wait_for_subscribers_s > 0:
        node.wait_for_subscribers(args.wait_for_subscribers_s)
    node.get_logger().info(f"replaying {node.bag.message_count} messages of {len(node.pubs)} topics "
                           f"from {args.bag} at rate {args.rate:g}{' (loop)' if args.loop else ''}")
    try:
        while node.play_once() and args.loop:
            pass
    except BagError as exc:
        node.failed = exc
        return
    if rclpy.ok():
        node.wait_acked(args.ack_timeout_s)
        node.get_logger().info(f"done: {node.published} messages published")


def _report(node: Replayer) -> int:
    if node.failed is not None:
        print(f"replay: {node.failed}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    raw = sys.argv if argv is None else argv
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(raw)[1:])
    if not args.rate > 0 or args.start_offset_s < 0 or (args.clock is not None and not args.clock > 0):
        print("replay: --rate and --clock must be > 0, --start-offset-s >= 0", file=sys.stderr)
        return 2
    try:
        bag = open_bag(args.bag)
    except BagError as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 1
    try:  # exit 1 on bag errors (topics not in the bag, a bag that cannot be read)
        return run_node("replay", lambda: Replayer(bag, args), args=raw, spin=_play, on_exit=_report,
                        startup_errors=(BagError,))
    finally:
        bag.close()


if __name__ == "__main__":
    sys.exit(main())
