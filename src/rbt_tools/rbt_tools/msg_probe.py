"""``msg_probe``: publish or echo one deterministic sample of every rbt_msgs type.

    ros2 run rbt_tools msg_probe publish [--seed N]
    ros2 run rbt_tools msg_probe echo --out FILE [--timeout-s S]

``publish`` offers each type on ``probe/<Type>`` (reliable, transient local, depth 1) and keeps
running until stopped. ``echo`` subscribes to all of them, writes one JSON line per received
message (``{"type": ..., "data": ...}``, data decoded to plain values) to FILE, and exits 0 once it
has one message of every type (1 on timeout). Used by the round-trip graph test and useful on a
real installation to check that two machines agree on the interface definitions.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
import rclpy.utilities
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rbt_tools.node_runner import run_node
from rbt_tools.samples import RBT_MESSAGE_TYPES, import_type, make_sample, to_plain, topic_for

QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def seed_for(type_name: str, base_seed: int) -> int:
    """The sample seed of one type (stable across processes: no hash randomisation)."""
    return base_seed * 1000 + RBT_MESSAGE_TYPES.index(type_name)


class Publisher(Node):
    def __init__(self, seed: int) -> None:
        super().__init__("msg_probe_publisher")
        self._pubs = []
        for type_name in RBT_MESSAGE_TYPES:
            cls = import_type(type_name)
            pub = self.create_publisher(cls, topic_for(type_name), QOS)
            pub.publish(make_sample(cls, seed_for(type_name, seed)))
            self._pubs.append(pub)


class Echo(Node):
    def __init__(self, out: Path) -> None:
        super().__init__("msg_probe_echo")
        self._out = out.open("w")
        self.seen: set[str] = set()
        self.timed_out = False
        for type_name in RBT_MESSAGE_TYPES:
            cls = import_type(type_name)
            self.create_subscription(cls, topic_for(type_name), self._make_cb(type_name), QOS)

    def _make_cb(self, type_name: str) -> Any:
        def cb(msg: Any) -> None:
            self._out.write(json.dumps({"type": type_name, "data": to_plain(msg)}) + "\n")
            self._out.flush()
            self.seen.add(type_name)

        return cb

    def close(self) -> None:
        self._out.close()


def main(argv: list[str] | None = None) -> int:
    args_in = rclpy.utilities.remove_ros_args(sys.argv if argv is None else argv)[1:]
    parser = argparse.ArgumentParser(prog="msg_probe", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    p_pub = sub.add_parser("publish", help="publish one sample of every type, then keep running")
    p_pub.add_argument("--seed", type=int, default=1)
    p_echo = sub.add_parser("echo", help="receive one message of every type, write them as JSON lines")
    p_echo.add_argument("--out", type=Path, required=True)
    p_echo.add_argument("--timeout-s", type=float, default=60.0, help="give up after this many seconds")
    args = parser.parse_args(args_in)

    ros_args = sys.argv if argv is None else argv
    if args.mode == "publish":
        return run_node("msg_probe", lambda: Publisher(args.seed), args=ros_args)

    def receive(echo: Echo) -> None:
        deadline = time.monotonic() + args.timeout_s
        while len(echo.seen) < len(RBT_MESSAGE_TYPES):
            if time.monotonic() > deadline:
                missing = sorted(set(RBT_MESSAGE_TYPES) - echo.seen)
                echo.get_logger().error(f"timed out; never received: {missing}")
                echo.timed_out = True
                return
            rclpy.spin_once(echo, timeout_sec=0.1)

    def close(echo: Echo) -> int:
        echo.close()
        return 1 if echo.timed_out else 0

    return run_node("msg_probe", lambda: Echo(args.out), args=ros_args, spin=receive, on_exit=close)


if __name__ == "__main__":
    sys.exit(main())
