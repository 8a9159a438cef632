"""``per_sample``: copy a bag and add the per-sample topics the Foxglove bridge serves live.

    per_sample IN_BAG --out OUT_BAG [--max-test-points N] [--test-points-period-s S] [--no-test-points]

For every block topic of every station in IN_BAG (``<ns>/sensors/roller_speed``,
``<ns>/sensors/idler_speed``, ``<ns>/sensors/load_cell``, ``<ns>/estimate``) the output bag gets
``<ns>/samples/...``: one message per sample, stamped (header, log and publish time) with the
sample's own time, the same bytes the live ``foxglove_bridge`` sends (``rbt_tools.core.per_sample``).
A bag with ``<ns>/estimate`` also gets ``<ns>/test/points``: the μ–slip points of the current test
(TESTING intervals of ``<ns>/cell/state``; a bag without it: all samples as one test), written
at most every ``--test-points-period-s`` of log time. Foxglove and PlotJuggler then plot the
1 kHz series; the layout ``share/rbt_tools/config/foxglove_test_layout.json`` works on the bag
as it does live.

Every record of IN_BAG is copied as stored (publish times and custom metadata too). ROS-free
(``rbt_bag``): no sourced ROS environment is needed. Exit 0 done, 1 bad input (unreadable bag,
already holds per-sample topics, malformed blocks), 2 usage.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rbt_common.errors import BlockError

from rbt_tools.core.per_sample import (
    SAMPLE_TOPICS,
    TEST_POINTS_TOPIC,
    TEST_POINTS_TYPE,
    PointSet,
    TestPointsTracker,
    encode_test_points,
)
from rbt_tools.per_sample_msgs import BLOCK_TYPES, estimate_block, expand
from rbt_tools.stamps import stamp_ns

__all__ = ["InputError", "add_per_sample_topics", "main"]

_STATE_TYPE = "rbt_msgs/msg/CellState"


class InputError(ValueError):
    """The input bag cannot be processed (the message says why)."""


@dataclass
class _Station:
    """What is written for one namespace."""

    ns: str
    points: TestPointsTracker | None
    counts: dict[str, int] = field(default_factory=dict)


def _qos(reliable: bool = True, latched: bool = False, depth: int = 100) -> list[dict[str, Any]]:
    from rbt_bag.qos import qos_profile

    return [qos_profile("reliable" if reliable else "best_effort", "transient_local" if latched else "volatile",
                        "keep_last", depth)]


def _plan(topics: dict[str, Any], with_points: bool, max_points: int, period_ns: int
          ) -> tuple[dict[str, tuple[_Station, str]], dict[str, _Station]]:
    """(block topic -> (station, relative name), cell/state topic -> station) of the bag's topics."""
    stations: dict[str, _Station] = {}
    blocks: dict[str, tuple[_Station, str]] = {}
    for name, info in topics.items():
        for rel, msgtype in BLOCK_TYPES.items():
            if name.endswith("/" + rel) and info.msgtype == msgtype:
                ns = name[: -len(rel) - 1]
                st = stations.setdefault(ns, _Station(ns, None))
                blocks[name] = (st, rel)
                if rel == "estimate" and with_points:
                    st.points = TestPointsTracker(max_points, period_ns)
    states = {f"{ns}/cell/state": st for ns, st in stations.items()
              if st.points is not None and topics.get(f"{ns}/cell/state") is not None
              and topics[f"{ns}/cell/state"].msgtype == _STATE_TYPE}
    return blocks, states


def add_per_sample_topics(in_path: Path, out_path: Path, *, test_points: bool = True, max_points: int = 4000,
                          period_s: float = 0.2) -> dict[str, int]:
    """Write OUT_BAG = IN_BAG + the per-sample topics; returns the messages added per topic."""
    from rbt_bag.errors import BagError
    from rbt_bag.reader import open_bag
    from rbt_bag.writer import BagWriter

    try:
        bag = open_bag(in_path)
    except (BagError, OSError) as exc:
        raise InputError(f"cannot read {in_path}: {exc}") from exc
    try:
        topics = bag.topics()
        blocks, states = _plan(topics, test_points, max_points, round(period_s * 1e9))
        if not blocks:
            raise InputError(f"{in_path} holds no block topic (*/{', */'.join(BLOCK_TYPES)} of the rbt_msgs types)")
        added: dict[str, str] = {}
        for st, rel in blocks.values():
            out, msgtype = SAMPLE_TOPICS[rel]
            added[f"{st.ns}/{out}"] = msgtype
            if st.points is not None:
                added[f"{st.ns}/{TEST_POINTS_TOPIC}"] = TEST_POINTS_TYPE
        clash = sorted(set(added) & set(topics))
        if clash:
            raise InputError(f"{in_path} already holds {clash}: give a bag without the per-sample topics")
        writer = BagWriter(out_path, custom_metadata=dict(bag.custom_data), recorded_by="offline per_sample",
                           chunk_size_bytes=1 << 20, chunk_interval_s=None)
        counts = dict.fromkeys(added, 0)
        try:
            for name, info in topics.items():
                writer.add_topic(name, info.msgtype, qos=info.offered_qos_profiles or None, msgdef=info.msgdef,
                                 schema_encoding=info.schema_encoding, type_description_hash=info.type_description_hash)
            for name, msgtype in added.items():
                writer.add_topic(name, msgtype, qos=_qos(latched=name.endswith(TEST_POINTS_TOPIC), depth=1
                                                         if name.endswith(TEST_POINTS_TOPIC) else 100))
            write = writer.write

            def put_points(st: _Station, points: PointSet | None, log_ns: int) -> None:
                if points is not None:
                    topic = f"{st.ns}/{TEST_POINTS_TOPIC}"
                    write(topic, encode_test_points(points), log_ns, points.stamp_ns)
                    counts[topic] += 1

            for m in bag.records():
                write(m.topic, m.data, m.log_time_ns, m.log_time_ns if m.publish_time_ns is None else m.publish_time_ns)
                if m.topic in blocks:
                    st, rel = blocks[m.topic]
                    msg = bag.deserialize(m.data, m.msgtype, m.topic)
                    try:
                        stamps, datas = expand(rel, msg)
                        if rel == "estimate" and st.points is not None:
                            st.points.on_estimate(estimate_block(msg))
                    except BlockError as exc:
                        raise InputError(f"{in_path}: {m.topic} at log time {m.log_time_ns} ns: {exc}") from exc
                    topic = f"{st.ns}/{SAMPLE_TOPICS[rel][0]}"
                    for stamp, data in zip(stamps.tolist(), datas, strict=True):
                        write(topic, data, stamp, stamp)
                    counts[topic] += len(datas)
                    if st.points is not None:
                        put_points(st, st.points.take(m.log_time_ns), m.log_time_ns)
                elif m.topic in states:
                    st = states[m.topic]
                    assert st.points is not None
                    msg = bag.deserialize(m.data, m.msgtype, m.topic)
                    st.points.on_state(stamp_ns(msg.header.stamp), int(msg.state), str(msg.test_id))
                    put_points(st, st.points.take(m.log_time_ns), m.log_time_ns)
            span = bag.time_range_ns()
            end_ns = span[1] if span else 0
            for st, _rel in blocks.values():
                if st.points is not None:
                    put_points(st, st.points.flush(), end_ns)
                    st.points = None  # flushed once per station
        finally:
            writer.close()
    finally:
        bag.close()
    return counts


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="per_sample", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("in_bag", metavar="IN_BAG", type=Path, help="input bag directory")
    p.add_argument("--out", required=True, metavar="OUT_BAG", type=Path,
                   help="bag directory to create (must not exist)")
    p.add_argument("--no-test-points", action="store_true", help="do not add <ns>/test/points")
    p.add_argument("--max-test-points", type=int, default=4000, metavar="N",
                   help="most points a test/points message holds (beyond: thinned by 2; default 4000)")
    p.add_argument("--test-points-period-s", type=float, default=0.2, metavar="S",
                   help="shortest log-time interval between two test/points messages (default 0.2)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.max_test_points < 2 or not 0.0 <= args.test_points_period_s <= 60.0:
        print("per_sample: --max-test-points must be >= 2 and --test-points-period-s in [0, 60]", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        counts = add_per_sample_topics(args.in_bag, args.out, test_points=not args.no_test_points,
                                       max_points=args.max_test_points, period_s=args.test_points_period_s)
    except InputError as exc:
        print(f"per_sample: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        from rbt_bag.errors import BagError

        if not isinstance(exc, (BagError, OSError)):
            raise
        print(f"per_sample: {exc}", file=sys.stderr)
        return 1
    added = ", ".join(f"{t}: {n}" for t, n in sorted(counts.items()))
    print(f"per_sample: {args.in_bag} -> {args.out} in {time.perf_counter() - t0:.2f} s; added {added}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
