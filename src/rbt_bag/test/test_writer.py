"""BagWriter output checked with three independent readers, plus error paths."""

from __future__ import annotations

import errno
import os
import random
import re
import sys
import types
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rbt_bag.errors import BagClosedError, BagExistsError, BagPathError, DiskFullError, TopicError
from rbt_bag.qos import parse_offered_qos, qos_profile
from rbt_bag.reader import open_bag
from rbt_bag.testing import FORCE, SPEED, assert_msg_equal, make_force, make_speed, serialize
from rbt_bag.types import SCHEMA_SEPARATOR, typestore
from rbt_bag.writer import BagWriter
from rosbags.highlevel import AnyReader

SENSOR_QOS = [qos_profile("reliable", "volatile", "keep_last", 100)]


def _write_sample_bag(path: Path, rng: random.Random, n: int = 300, **kw: Any) -> list[tuple[str, Any, int]]:
    sent: list[tuple[str, Any, int]] = []
    with BagWriter(path, custom_metadata={"test_id": "T-1", "licence": "CC-BY-4.0"}, **kw) as w:
        w.add_topic("/rbt/sensors/roller_speed", SPEED, SENSOR_QOS)
        w.add_topic("/rbt/sensors/load_cell", FORCE, SENSOR_QOS)
        for i in range(n):
            t = 1_000_000_000 + i * 10_000_000
            s, f = make_speed(i, rng), make_force(i, rng)
            w.write("/rbt/sensors/roller_speed", serialize(s, SPEED), t, t - 1)
            w.write("/rbt/sensors/load_cell", serialize(f, FORCE), t + 1, t)
            sent += [("/rbt/sensors/roller_speed", s, t), ("/rbt/sensors/load_cell", f, t + 1)]
    return sent


def test_layout_and_metadata_yaml(tmp_path: Path, rng: random.Random) -> None:
    bag = tmp_path / "run1"
    _write_sample_bag(bag, rng)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 8
    assert info["storage_identifier"] == "mcap"
    assert info["message_count"] == 600
    assert info["relative_file_paths"] == ["run1_0.mcap"]
    assert info["starting_time"]["nanoseconds_since_epoch"] == 1_000_000_000
    assert info["duration"]["nanoseconds"] == 299 * 10_000_000 + 1
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts == {"/rbt/sensors/roller_speed": 300, "/rbt/sensors/load_cell": 300}
    qos = info["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"]
    assert isinstance(qos, str)  # version 8: a YAML string, not a list
    assert parse_offered_qos(qos)[0]["depth"] == 100
    custom = dict(info["custom_data"])
    # provenance: the writing program, offline or on a ROS graph (test_provenance_* checks which)
    assert re.fullmatch(r"(offline|ROS node) \S+", custom.pop("rbt.recorded_by"))
    assert custom == {"test_id": "T-1", "licence": "CC-BY-4.0"}
    assert info["ros_distro"] == os.environ.get("ROS_DISTRO", "")


def test_mcap_reader_validates_crcs_and_sees_ros2_layout(tmp_path: Path, rng: random.Random) -> None:
    bag = tmp_path / "b"
    _write_sample_bag(bag, rng)
    with open(bag / "b_0.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 600
        assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
        assert len(summary.chunk_indexes) > 1  # 32 KiB chunks: several for ~100 KiB of data
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert f"{SCHEMA_SEPARATOR}\nMSG: std_msgs/Header\n" in schema.data.decode()
        for chan in summary.channels.values():
            assert chan.message_encoding == "cdr"
            assert "offered_qos_profiles" in chan.metadata
        assert sum(1 for _ in reader.iter_messages()) == 600
        names = [m.name for m in reader.iter_metadata()]
        assert "rosbag2" in names
        rosbag2 = next(m for m in reader.iter_metadata() if m.name == "rosbag2")
        assert yaml.safe_load(rosbag2.metadata["serialized_metadata"])["version"] == 8


def test_three_readers_decode_what_was_written(tmp_path: Path, rng: random.Random) -> None:
    bag = tmp_path / "b"
    sent = _write_sample_bag(bag, rng, n=120)
    # 1. rosbags AnyReader (uses metadata.yaml and the embedded schemas)
    with AnyReader([bag]) as reader:
        got = [(c.topic, reader.deserialize(raw, c.msgtype), t) for c, t, raw in reader.messages()]
    assert [(g[0], g[2]) for g in got] == [(s[0], s[2]) for s in sent]
    for (_, a, _), (_, b, _) in zip(got, sent, strict=True):
        assert_msg_equal(a, b)
    # 2. mcap_ros2 (its own CDR decoder, built from the schema text)
    dec = list(read_ros2_messages(str(bag / "b_0.mcap")))
    assert len(dec) == len(sent)
    for d, (topic, msg, t) in zip(dec, sent, strict=True):
        assert d.channel.topic == topic and d.log_time_ns == t
        assert d.ros_msg.first_index == msg.first_index
        assert d.ros_msg.header.frame_id == msg.header.frame_id
        values = d.ros_msg.angular_velocity if topic.endswith("speed") else d.ros_msg.force
        expected = msg.angular_velocity if topic.endswith("speed") else msg.force
        assert list(values) == list(expected)
    # 3. our reader: rosbags' message stream, and the stored records with their publish times
    with open_bag(bag) as b:
        msgs = list(b.messages())
        assert [m.log_time_ns for m in msgs] == [s[2] for s in sent]
        records = list(b.records())
        assert [(r.topic, r.log_time_ns, r.data) for r in records] == [(m.topic, m.log_time_ns, m.data) for m in msgs]
        assert all(r.publish_time_ns == r.log_time_ns - 1 for r in records)
        for m, (_, msg, _) in zip(msgs, sent, strict=True):
            assert_msg_equal(b.deserialize(m.data, m.msgtype), msg)
        assert b.custom_data["test_id"] == "T-1"


def test_bare_mcap_opens_with_reader(tmp_path: Path, rng: random.Random) -> None:
    bag = tmp_path / "b"
    _write_sample_bag(bag, rng, n=10)
    with open_bag(bag / "b_0.mcap") as b:
        assert b.message_count == 20
        assert b.topics()["/rbt/sensors/load_cell"].msgtype == FORCE


def test_split_by_size_and_duration(tmp_path: Path, rng: random.Random) -> None:
    bag = tmp_path / "s"
    sent = _write_sample_bag(bag, rng, n=400, split_size_bytes=40_000, chunk_size_bytes=8_000)
    files = sorted(p.name for p in bag.glob("*.mcap"))
    assert len(files) >= 3 and files[0] == "s_0.mcap"
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [f"s_{i}.mcap" for i in range(len(files))]
    assert sum(f["message_count"] for f in info["files"]) == 800
    for name in files:  # every split file is a complete, valid MCAP on its own
        with open(bag / name, "rb") as f:
            assert make_reader(f, validate_crcs=True).get_summary() is not None
    with AnyReader([bag]) as reader:
        assert [t for _, t, _ in reader.messages()] == [s[2] for s in sent]

    bag2 = tmp_path / "d"
    _write_sample_bag(bag2, rng, n=300, split_duration_s=1.0)  # 3 s of log time -> 3 files
    info2 = yaml.safe_load((bag2 / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(info2["files"]) == 3
    assert all(f["duration"]["nanoseconds"] < 1_000_000_000 for f in info2["files"])


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagExistsError, match="never overwritten"):
        BagWriter(tmp_path / "exists")
    (tmp_path / "file").write_text("x")
    with pytest.raises(BagExistsError):
        BagWriter(tmp_path / "file")


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores directory permissions")
def test_unwritable_path(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(BagPathError, match="cannot create bag directory"):
            BagWriter(ro / "bag")
    finally:
        ro.chmod(0o700)


class _FullDisk:
    """A raw file that accepts ``capacity`` bytes and then fails like a full disk."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.written = 0

    def write(self, data: memoryview) -> int:
        if self.written + len(data) > self.capacity:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.written += len(data)
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_full_disk_is_a_typed_error_and_the_writer_refuses_more(tmp_path: Path, rng: random.Random) -> None:
    w = BagWriter(tmp_path / "full", chunk_size_bytes=4096, opener=lambda _p: _FullDisk(20_000))
    w.add_topic("/s", SPEED)
    with pytest.raises(DiskFullError, match="disk full"):
        for i in range(10_000):
            w.write("/s", serialize(make_speed(i, rng), SPEED), i, i)
    with pytest.raises(BagClosedError):
        w.write("/s", b"", 0, 0)
    with pytest.raises(OSError, match="recover"):
        w.close()


def test_topic_errors(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "t") as w:
        w.add_topic("/a", SPEED)
        w.add_topic("/a", SPEED)  # idempotent
        with pytest.raises(TopicError):
            w.add_topic("/a", FORCE)
        with pytest.raises(TopicError):
            w.write("/nope", b"", 0, 0)
    with pytest.raises(BagClosedError):
        w.write("/a", b"", 0, 0)


def test_empty_bag_is_valid(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "e") as w:
        w.add_topic("/a", SPEED)
    with AnyReader([tmp_path / "e"]) as reader:
        assert list(reader.messages()) == []
        assert [c.topic for c in reader.connections] == ["/a"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    items=st.lists(
        st.tuples(st.sampled_from(["/a", "/b", "/c"]), st.integers(0, 2**62), st.text(max_size=40)),
        max_size=60),
    chunk=st.integers(64, 4096),
)
def test_round_trip_property(tmp_path_factory: pytest.TempPathFactory, items: list[tuple[str, int, str]],
                             chunk: int) -> None:
    """Any sequence of messages comes back, sorted by log time (stable for equal times)."""
    store = typestore()
    String = store.types["std_msgs/msg/String"]
    bag = tmp_path_factory.mktemp("h") / "bag"
    with BagWriter(bag, chunk_size_bytes=chunk) as w:
        for topic in ("/a", "/b", "/c"):
            w.add_topic(topic, "std_msgs/msg/String")
        for topic, t, text in items:
            w.write(topic, bytes(store.serialize_cdr(String(data=text), "std_msgs/msg/String")), t, t)
    with open_bag(bag) as b:
        got = [(m.topic, m.log_time_ns, b.deserialize(m.data, m.msgtype).data) for m in b.messages()]
    assert sorted(got, key=lambda x: x[1]) == got
    assert sorted(got) == sorted(items)


def test_path_below_a_regular_file_is_a_path_error(tmp_path: Path) -> None:
    """Works as root too (unlike permissions): a parent that is a file cannot hold a bag."""
    (tmp_path / "plain").write_text("x")
    with pytest.raises(BagPathError, match="cannot create bag directory"):
        BagWriter(tmp_path / "plain" / "bag")


@pytest.mark.parametrize("distro", ["jazzy", "", None], ids=["jazzy", "empty", "unset"])
def test_ros_distro_comes_from_the_environment(tmp_path: Path, rng: random.Random, monkeypatch: pytest.MonkeyPatch,
                                               distro: str | None) -> None:
    """ros_distro is $ROS_DISTRO of the writing process, '' when empty or unset (never a made-up
    'jazzy'), in metadata.yaml and in the MCAP rosbag2 record; rosbags and the mcap library read it."""
    from rosbags.rosbag2 import Reader

    if distro is None:
        monkeypatch.delenv("ROS_DISTRO", raising=False)
    else:
        monkeypatch.setenv("ROS_DISTRO", distro)
    bag = tmp_path / "d"
    _write_sample_bag(bag, rng, n=5)
    expected = distro or ""
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["ros_distro"] == expected
    with open(bag / "d_0.mcap", "rb") as f:
        record = next(m for m in make_reader(f, validate_crcs=True).iter_metadata() if m.name == "rosbag2")
    assert record.metadata["ROS_DISTRO"] == expected
    assert yaml.safe_load(record.metadata["serialized_metadata"])["ros_distro"] == expected
    with Reader(bag) as reader:
        assert reader.ros_distro == expected
    with AnyReader([bag]) as anyreader:
        assert sum(1 for _ in anyreader.messages()) == 10
    with open_bag(bag) as b, open_bag(bag / "d_0.mcap") as bare:
        assert b.ros_distro == expected and bare.ros_distro == expected


@pytest.mark.parametrize("ok", [False, True])
def test_provenance_says_offline_or_ros_node(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, ok: bool) -> None:
    """rbt.recorded_by: 'offline <prog>' unless rclpy is initialised in the process ('ROS node <prog>');
    an explicit recorded_by replaces one copied from another bag's custom data; '' keeps the copied one."""
    from rbt_bag.writer import RECORDED_BY_KEY

    fake = types.SimpleNamespace(ok=lambda: ok)  # what the writer looks at: rclpy.ok(), never importing rclpy
    monkeypatch.setitem(sys.modules, "rclpy", fake)
    monkeypatch.setattr(sys, "argv", ["/opt/tools/simulate", "--out", "x"])
    with BagWriter(tmp_path / "a") as w:
        assert w.custom_metadata[RECORDED_BY_KEY] == ("ROS node simulate" if ok else "offline simulate")
    copied = {RECORDED_BY_KEY: "ROS node recorder", "test_id": "T-2"}
    with BagWriter(tmp_path / "b", custom_metadata=copied, recorded_by="offline estimate") as w:
        assert w.custom_metadata == {RECORDED_BY_KEY: "offline estimate", "test_id": "T-2"}
    with BagWriter(tmp_path / "c", custom_metadata=copied, recorded_by="") as w:
        assert w.custom_metadata == copied
    with BagWriter(tmp_path / "d", recorded_by="") as w:
        assert RECORDED_BY_KEY not in w.custom_metadata
