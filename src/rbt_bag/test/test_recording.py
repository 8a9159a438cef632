"""ROS-free recorder core: selection, QoS rule, stamp extraction, queue and writer thread."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
import yaml
from rbt_bag.qos import qos_profile
from rbt_bag.reader import open_bag
from rbt_bag.recording import Recording, TopicSelection, choose_qos, incompatible_with, stamp_reader
from rbt_bag.testing import SPEED, make_speed, serialize
from rbt_bag.writer import BagWriter


def test_selection_rules() -> None:
    everything = TopicSelection()
    assert everything.selects("/rbt/estimate") and not everything.selects("/rosout")
    sel = TopicSelection(topics=("/rosout",), regex="^/rbt/sensors/", exclude="idler")
    assert sel.selects("/rosout")  # explicit beats the default exclusion
    assert sel.selects("/rbt/sensors/load_cell")
    assert not sel.selects("/rbt/sensors/idler_speed") and not sel.selects("/rbt/estimate")
    assert TopicSelection(topics=("/a",), exclude="a").selects("/a")  # explicit beats exclude
    with pytest.raises(ValueError, match="regex"):
        TopicSelection(regex="(")
    with pytest.raises(ValueError, match="absolute"):
        TopicSelection(topics=("rel",))


def test_qos_rule_every_publisher_must_offer_it() -> None:
    rel_tl = qos_profile("reliable", "transient_local", depth=1)
    rel_vol = qos_profile("reliable", "volatile", depth=500)
    be = qos_profile("best_effort", "volatile")
    c = choose_qos([rel_tl])
    assert (c.reliability, c.durability, c.depth, c.warnings) == ("reliable", "transient_local", 100, ())
    c = choose_qos([rel_tl, rel_vol])
    assert (c.reliability, c.durability, c.depth) == ("reliable", "volatile", 500)
    assert c.warnings and "transient_local" in c.warnings[0]
    c = choose_qos([rel_vol, be])
    assert c.reliability == "best_effort" and "best_effort" in c.warnings[0]
    assert incompatible_with(choose_qos([rel_vol]), be) is not None
    assert incompatible_with(choose_qos([rel_tl]), rel_vol) is not None
    assert incompatible_with(choose_qos([be]), rel_tl) is None


def test_stamp_read_from_cdr(rng: random.Random) -> None:
    msg = make_speed(3, rng)
    read = stamp_reader(SPEED)
    assert read is not None
    expected = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    assert read(serialize(msg, SPEED)) == expected
    assert stamp_reader("std_msgs/msg/String") is None
    assert stamp_reader("rbt_msgs/msg/InertiaCalibration") is not None  # starts with a Time


def test_queue_overflow_is_counted_and_paused_messages_skipped(tmp_path: Path, rng: random.Random) -> None:
    w = BagWriter(tmp_path / "q")
    rec = Recording(w, queue_size=5)
    rec.add_topic("/s", SPEED, None)
    data = [serialize(make_speed(i, rng), SPEED) for i in range(10)]
    for i, d in enumerate(data):  # thread not started: the queue fills up
        rec.offer("/s", d, 1000 + i)
    rec.paused = True
    rec.offer("/s", data[0], 5000)
    rec.start()
    rec.stop()
    c = rec.counts["/s"]
    assert (c.received, c.written, c.dropped, c.paused) == (11, 5, 5, 1)
    with open_bag(tmp_path / "q") as b:
        msgs = list(b.messages())
        assert [m.log_time_ns for m in msgs] == [1000, 1001, 1002, 1003, 1004]
        stored = yaml.safe_load(b.custom_data["rbt_recorder_counts"])
        assert stored["/s"]["dropped"] == 5
        assert msgs[0].publish_time_ns == 1_700_000_000_000_000_000  # header stamp of block 0
