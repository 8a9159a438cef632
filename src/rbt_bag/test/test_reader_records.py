"""Bag.records(): the stored records with publish times, in log-time order over all files (ties in
file order) or as stored; the same order and bytes as rosbags' message stream (Bag.messages)."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from rbt_bag.reader import open_bag
from rbt_bag.testing import FORCE, SPEED, make_force, make_speed, serialize
from rbt_bag.writer import BagWriter


def _write(path: Path, order: list[tuple[str, int]], **kw: object) -> list[tuple[str, int, int, bytes]]:
    """Write messages in the given (topic, log time) order; publish time = 7 * log time (distinct)."""
    rng = random.Random(9)
    written = []
    with BagWriter(path, **kw) as w:  # type: ignore[arg-type]
        w.add_topic("/s", SPEED)
        w.add_topic("/f", FORCE)
        for i, (topic, t) in enumerate(order):
            data = serialize(make_speed(i, rng), SPEED) if topic == "/s" else serialize(make_force(i, rng), FORCE)
            w.write(topic, data, t, 7 * t)
            written.append((topic, t, 7 * t, data))
    return written


@pytest.mark.parametrize("kw", [{"chunk_size_bytes": 600}, {"chunk_size_bytes": 600, "split_size_bytes": 4096},
                                {"chunk_size_bytes": 1 << 20}], ids=["overlapping-chunks", "split-files", "one-chunk"])
def test_records_in_log_time_order_and_as_stored(tmp_path: Path, kw: dict[str, int]) -> None:
    rng = random.Random(4)
    # mostly increasing with late and early writes (a recorder's arrival order), equal times included
    times = [1_000 + 10 * i for i in range(120)]
    order = [("/s" if i % 3 else "/f", t) for i, t in enumerate(times)]
    for _ in range(15):
        a, b = rng.randrange(len(order)), rng.randrange(len(order))
        order[a], order[b] = order[b], order[a]
    order.insert(40, ("/f", order[10][1]))  # a tie with an earlier record
    written = _write(tmp_path / "b", order, **kw)
    with open_bag(tmp_path / "b") as bag:
        stored = [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in bag.records(log_time_order=False)]
        by_time = [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in bag.records()]
        rosbags = [(m.topic, m.log_time_ns, m.data) for m in bag.messages()]
        only_f = [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in bag.records(["/f"])]
        batched = [row for b in bag.record_batches()
                   for row in zip(b.topics, b.log_time_ns.tolist(), b.publish_time_ns.tolist(), b.data, strict=True)]
        if "split_size_bytes" in kw:
            assert len(bag.files) > 1
    assert stored == written
    expected = sorted(written, key=lambda w: w[1])  # stable: ties keep the order they were written in
    assert by_time == expected
    assert batched == expected
    assert only_f == [w for w in expected if w[0] == "/f"]
    if "split_size_bytes" not in kw:
        assert rosbags == [(w[0], w[1], w[3]) for w in expected]
    else:  # rosbags reads a split bag file after file, each in log-time order
        per_file = []
        for f in sorted((tmp_path / "b").glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1])):
            with open_bag(f) as one:
                per_file += sorted(((m.topic, m.log_time_ns, m.data) for m in one.records(log_time_order=False)),
                                   key=lambda w: w[1])
        assert rosbags == per_file


def test_write_batch_writes_the_same_file_as_write(tmp_path: Path) -> None:
    """Column-wise writing is an implementation of write(): the same bytes, chunk for chunk."""
    rng = random.Random(8)
    msgs = [("/s" if i % 4 else "/f", 5_000 + 3 * i + (7 if i % 11 == 0 else 0),
             serialize(make_speed(i, rng), SPEED) if i % 4 else serialize(make_force(i, rng), FORCE))
            for i in range(700)]
    kw = {"chunk_size_bytes": 5000, "chunk_interval_s": None, "recorded_by": "test"}
    with BagWriter(tmp_path / "one" / "bag", **kw) as w:  # type: ignore[arg-type]
        w.add_topic("/s", SPEED)
        w.add_topic("/f", FORCE)
        for topic, t, data in msgs:
            w.write(topic, data, t, t + 1)
    with BagWriter(tmp_path / "batch" / "bag", **kw) as w:  # type: ignore[arg-type]
        w.add_topic("/s", SPEED)
        w.add_topic("/f", FORCE)
        for a in range(0, len(msgs), 250):  # batches across chunk boundaries
            part = msgs[a:a + 250]
            w.write_batch([m[0] for m in part], [m[2] for m in part], [m[1] for m in part], [m[1] + 1 for m in part])
    for name in ("bag_0.mcap", "metadata.yaml"):  # same bag name in two directories: same bytes
        assert (tmp_path / "one" / "bag" / name).read_bytes() == (tmp_path / "batch" / "bag" / name).read_bytes()
