"""Test helper process: publishes the cell's sensor and truth blocks with known contents.

    python fake_sensors.py --ns /rbt --rate-hz 100 --duration-s 5 --out sent.json [--best-effort]

Block ``first_index`` runs 0, B, 2B, ... on every topic and every value is a function of the
sample index (``expected_*`` below), so a test can rebuild exactly what was sent from the
indexes alone. Waits for a subscriber on every topic before the first block (``--wait-subscribers``);
writes ``{"sent": {topic: blocks}}`` to ``--out`` when done or stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rbt_msgs.msg import ForceSamples, PlantTruth, SpeedSamples

TOPICS = {"sensors/roller_speed": SpeedSamples, "sensors/idler_speed": SpeedSamples,
          "sensors/load_cell": ForceSamples, "sim/truth": PlantTruth}


def expected_value(topic: str, index: int) -> float:
    """The value of sample ``index`` on ``topic`` (exact in binary: a multiple of 1/1024)."""
    return (index % 100_000) / 1024.0 + 1000.0 * sorted(TOPICS).index(topic.rsplit("/rbt/", maxsplit=1)[-1])


def fill(msg: object, topic: str, first: int, block: int) -> None:
    values = [expected_value(topic, first + k) for k in range(block)]
    msg.first_index = first  # type: ignore[attr-defined]
    msg.sample_period = 0.001  # type: ignore[attr-defined]
    if isinstance(msg, SpeedSamples):
        msg.angular_velocity = values
        msg.count = [first + k for k in range(block)]
        msg.counts_per_revolution = 4096
        msg.header.frame_id = "roller" if "roller" in topic else "idler"
    elif isinstance(msg, ForceSamples):
        msg.force = values
        msg.range_min, msg.range_max = -5000.0, 5000.0
        msg.header.frame_id = "load_cell"
    else:
        msg.roller_angular_velocity = values
        msg.slip = values
        msg.wheel_load = 4000.0
        msg.wheel_present = [True] * block


def main() -> int:
    rclpy.init(args=sys.argv)
    p = argparse.ArgumentParser()
    p.add_argument("--ns", default="/rbt")
    p.add_argument("--rate-hz", type=float, default=100.0, help="blocks per second per topic")
    p.add_argument("--block", type=int, default=10)
    p.add_argument("--duration-s", type=float, default=5.0)
    p.add_argument("--topics", nargs="+", default=list(TOPICS))
    p.add_argument("--best-effort", action="store_true")
    p.add_argument("--transient-local", action="store_true")
    p.add_argument("--wait-subscribers", action="store_true")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--node-name", default="fake_sensors")
    args = p.parse_args(rclpy.utilities.remove_ros_args(sys.argv)[1:])
    node = Node(args.node_name)
    qos = QoSProfile(depth=100,
                     reliability=ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE,
                     durability=(DurabilityPolicy.TRANSIENT_LOCAL if args.transient_local
                                 else DurabilityPolicy.VOLATILE))
    pubs = {f"{args.ns}/{t}": node.create_publisher(TOPICS[t], f"{args.ns}/{t}", qos) for t in args.topics}
    sent = dict.fromkeys(pubs, 0)
    try:
        while args.wait_subscribers and not all(pb.get_subscription_count() for pb in pubs.values()):
            rclpy.spin_once(node, timeout_sec=0.05)
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < args.duration_s and rclpy.ok():
            target = t0 + k / args.rate_hz
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing of the publisher, not test synchronisation
            now = time.time_ns()
            for topic, pub in pubs.items():
                msg = pub.msg_type()
                fill(msg, topic, k * args.block, args.block)
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
                pub.publish(msg)
                sent[topic] += 1
            k += 1
        for pub in pubs.values():
            pub.wait_for_all_acked(Duration(seconds=5))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # SIGINT shuts the context down from the signal handler, before KeyboardInterrupt reaches
        # this thread: a publish in between fails ("context is invalid"). That is a normal stop.
        if rclpy.ok():
            raise
    finally:
        args.out.write_text(json.dumps({"sent": sent, "block": args.block}))
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
