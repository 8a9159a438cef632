"""``throughput``: cross-process throughput of ``SpeedSamples`` blocks.

    ros2 run rbt_tools throughput pub --block-size N --duration-s S [--rate-hz R]
    ros2 run rbt_tools throughput sub --out FILE [--idle-s S]

``pub`` waits for a subscriber, then publishes blocks of N samples on ``bench/speed`` (the
sensor QoS: reliable, transient local, keep_last 100) for S seconds, as fast as it can or at R
blocks/s, and prints a JSON summary. ``sub`` counts what arrives (gaps from ``first_index``) and
writes a JSON summary to FILE once nothing arrived for ``--idle-s`` seconds after the first
block, or on SIGINT/SIGTERM. The benchmark runner (benchmarks/bench_graph.py) starts both.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import rclpy
import rclpy.utilities
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rbt_msgs.msg import SpeedSamples
from rbt_tools.node_runner import run_node
from rbt_tools.stamps import set_stamp, stamp_ns

TOPIC = "bench/speed"
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SAMPLE_PERIOD_S = 1e-3


def run_pub(node: Node, block_size: int, duration_s: float, rate_hz: float) -> dict[str, float]:
    """Publish on node's publisher for duration_s once a subscriber is there; the summary."""
    pub = node.create_publisher(SpeedSamples, TOPIC, QOS)
    while pub.get_subscription_count() < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
    msg = SpeedSamples()
    msg.header.frame_id = "roller"
    msg.sample_period = SAMPLE_PERIOD_S
    msg.counts_per_revolution = 4096
    msg.angular_velocity = [12.7] * block_size
    msg.count = list(range(block_size))
    sent = 0
    t0 = time.monotonic()
    period = 1.0 / rate_hz if rate_hz > 0 else 0.0
    next_t = t0
    while True:
        now = time.monotonic()
        if now - t0 >= duration_s:
            break
        if period and now < next_t:
            time.sleep(next_t - now)  # pacing of a fixed-rate run (not synchronisation)
            continue
        msg.first_index = sent * block_size
        set_stamp(msg.header.stamp, time.time_ns())
        pub.publish(msg)
        sent += 1
        next_t += period
    elapsed = time.monotonic() - t0
    return {"sent_blocks": sent, "elapsed_s": elapsed, "sent_blocks_per_s": sent / elapsed}


class Counter(Node):
    def __init__(self) -> None:
        super().__init__("throughput_sub")
        self.received = 0
        self.samples = 0
        self.gaps = 0
        self.max_index = -1
        self.first_t: float | None = None
        self.last_t = 0.0
        self.latency_s: list[float] = []
        self.create_subscription(SpeedSamples, TOPIC, self._cb, QOS)

    def _cb(self, msg: SpeedSamples) -> None:
        now = time.monotonic()
        if self.first_t is None:
            self.first_t = now
        self.last_t = now
        n = len(msg.angular_velocity)
        if msg.first_index != self.max_index + 1:
            self.gaps += 1
        self.max_index = max(self.max_index, msg.first_index + n - 1)
        self.received += 1
        self.samples += n
        if self.received % 10 == 0:
            self.latency_s.append((time.time_ns() - stamp_ns(msg.header.stamp)) * 1e-9)

    def summary(self) -> dict[str, float]:
        span = (self.last_t - self.first_t) if self.first_t is not None else 0.0
        lat = sorted(self.latency_s)
        return {
            "received_blocks": self.received,
            "received_samples": self.samples,
            "gaps": self.gaps,
            "span_s": span,
            "latency_p50_s": lat[len(lat) // 2] if lat else float("nan"),
            "latency_p99_s": lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else float("nan"),
        }


def main(argv: list[str] | None = None) -> int:
    full = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog="throughput", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    p_pub = sub.add_parser("pub")
    p_pub.add_argument("--block-size", type=int, required=True, help="samples per block")
    p_pub.add_argument("--duration-s", type=float, default=3.0, help="publishing time in seconds")
    p_pub.add_argument("--rate-hz", type=float, default=0.0, help="blocks per second; 0 = as fast as possible")
    p_sub = sub.add_parser("sub")
    p_sub.add_argument("--out", type=Path, required=True)
    p_sub.add_argument("--idle-s", type=float, default=2.0, help="stop after this many seconds without data")
    args = parser.parse_args(rclpy.utilities.remove_ros_args(full)[1:])
    if args.mode == "pub":
        def publish(node: Node) -> None:
            print(json.dumps(run_pub(node, args.block_size, args.duration_s, args.rate_hz)), flush=True)

        return run_node("throughput", lambda: Node("throughput_pub"), args=full, spin=publish)

    def count(counter: Counter) -> None:
        while True:
            rclpy.spin_once(counter, timeout_sec=0.1)
            if counter.first_t is not None and time.monotonic() - counter.last_t > args.idle_s:
                return

    def write_summary(counter: Counter) -> None:  # also after SIGINT/SIGTERM
        args.out.write_text(json.dumps(counter.summary()))

    return run_node("throughput", Counter, args=full, spin=count, on_exit=write_summary)


if __name__ == "__main__":
    sys.exit(main())
