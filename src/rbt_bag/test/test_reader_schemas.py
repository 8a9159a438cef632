"""Schemas are handled per topic: bags written by the mcap library (as rosbag2 and other tools write
them) with channels whose stored schema is an IDL, empty, or a service's ``.srv`` text beside normal
rbt_msgs channels. The normal topics decode; each odd one is skipped with a warning naming it, and
its raw messages are still there. metadata.yaml versions 8 (QoS as a YAML string) and 9 (QoS as a
list, policies by name) and the bare .mcap (QoS from the channel) read alike."""

from __future__ import annotations

import random
import struct
from pathlib import Path
from typing import Any

import pytest
from rbt_bag.errors import BagFormatError, SchemaError, SchemaWarning
from rbt_bag.qos import qos_profile
from rbt_bag.reader import open_bag, read_decoded
from rbt_bag.testing import FORCE, SPEED, RawTopic, assert_msg_equal, make_force, make_speed, serialize, write_rosbag2

N = 40
T0 = 1_700_000_000_000_000_000
SENSOR_QOS = [qos_profile("reliable", "transient_local", "keep_last", 100)]
SEP = "=" * 80 + "\n"
IDL_OK = (f"{SEP}IDL: vendor_idl/msg/Reading\n"
          "module vendor_idl { module msg { struct Reading { double value; int32 count; }; }; };\n")
IDL_BROKEN = f"{SEP}IDL: vendor_idl/msg/Broken\nmodule vendor_idl {{ module msg {{ struct Broken {{ wibble x;\n"
SRV_TEXT = "int64 a\nint64 b\n---\nint64 sum\n"  # what a recorder stores for the event type of a service
ODD = {  # topic -> (type, schema encoding, schema text, word the problem must contain)
    "/vendor/broken": ("vendor_idl/msg/Broken", "ros2idl", IDL_BROKEN, "cannot parse"),
    "/vendor/blob": ("vendor_msgs/msg/Blob", "", "", "empty schema"),  # rosbag2: no definition found
    "/add_two_ints/_service_event": ("example_interfaces/srv/AddTwoInts_Event", "ros2msg", SRV_TEXT, "service"),
}


def _reading(value: float, count: int) -> bytes:
    # CDR little endian: 4-byte encapsulation header, float64 at body offset 0, int32 at 8
    return b"\x00\x01\x00\x00" + struct.pack("<di", value, count)


@pytest.fixture(scope="module")
def sent() -> dict[str, list[tuple[int, bytes]]]:
    rng = random.Random(3)
    out: dict[str, list[tuple[int, bytes]]] = {"/rbt/sensors/roller_speed": [], "/rbt/sensors/load_cell": [],
                                               "/vendor/reading": []}
    for i in range(N):
        t = T0 + i * 10_000_000
        out["/rbt/sensors/roller_speed"].append((t, serialize(make_speed(i, rng), SPEED)))
        out["/rbt/sensors/load_cell"].append((t + 1, serialize(make_force(i, rng), FORCE)))
        out["/vendor/reading"].append((t + 2, _reading(0.5 * i, i)))
    for k, topic in enumerate(ODD):
        out[topic] = [(T0 + i * 10_000_000 + 3 + k, bytes([k, i % 256]) * 9) for i in range(N // 4)]
    return out


def _write(path: Path, sent: dict[str, list[tuple[int, bytes]]], version: int | None) -> Path:
    topics = [RawTopic.of("/rbt/sensors/roller_speed", SPEED, sent["/rbt/sensors/roller_speed"], SENSOR_QOS),
              RawTopic.of("/rbt/sensors/load_cell", FORCE, sent["/rbt/sensors/load_cell"], SENSOR_QOS),
              RawTopic("/vendor/reading", "vendor_idl/msg/Reading", "ros2idl", IDL_OK, sent["/vendor/reading"],
                       [qos_profile("best_effort", "volatile", "keep_last", 5)])]
    topics += [RawTopic(topic, typ, enc, text, sent[topic], SENSOR_QOS) for topic, (typ, enc, text, _) in ODD.items()]
    mcap = write_rosbag2(path, topics, metadata_version=version, custom_data={"test_id": "S-1"})
    return mcap if version is None else path


@pytest.mark.parametrize("version", [8, 9, None], ids=["metadata-v8", "metadata-v9", "bare-mcap"])
def test_odd_schemas_affect_only_their_topic(tmp_path: Path, sent: dict[str, list[tuple[int, bytes]]],
                                             version: int | None) -> None:
    bag = _write(tmp_path / "b", sent, version)
    with open_bag(bag) as b:
        topics = b.topics()
        assert set(topics) == set(sent)
        assert {t: i.message_count for t, i in topics.items()} == {t: len(v) for t, v in sent.items()}
        odd = b.unreadable_topics()
        assert set(odd) == set(ODD)
        for topic, (typ, enc, _text, word) in ODD.items():
            assert odd[topic].msgtype == typ and odd[topic].schema_encoding == enc
            assert word in odd[topic].problem, odd[topic].problem
        # QoS as written, whichever form the bag stores it in (v8 string, v9 list, channel metadata)
        assert topics["/rbt/sensors/roller_speed"].qos == SENSOR_QOS
        assert topics["/vendor/reading"].qos == [qos_profile("best_effort", "volatile", "keep_last", 5)]
        if version is not None:
            assert b.custom_data["test_id"] == "S-1"

        with pytest.warns(SchemaWarning) as caught:
            decoded = list(b.decoded())
        texts = [str(w.message) for w in caught]
        for topic, (typ, *_rest) in ODD.items():  # one warning per odd topic, naming topic and type
            assert sum(topic in t and typ in t for t in texts) == 1, texts
        assert len(texts) == len(ODD)

        got: dict[str, list[Any]] = {}
        for m, msg in decoded:
            got.setdefault(m.topic, []).append(msg)
        assert set(got) == {"/rbt/sensors/roller_speed", "/rbt/sensors/load_cell", "/vendor/reading"}
        rng = random.Random(3)  # the same draws as the fixture: the messages that were written
        for i in range(N):
            assert_msg_equal(got["/rbt/sensors/roller_speed"][i], make_speed(i, rng))
            assert_msg_equal(got["/rbt/sensors/load_cell"][i], make_force(i, rng))
        # the IDL schema rosbags can parse decodes (values packed by hand above)
        assert [(r.value, r.count) for r in got["/vendor/reading"]] == [(0.5 * i, i) for i in range(N)]

        # raw messages of every topic, odd ones included, are there unchanged (copy, replay)
        raw: dict[str, list[tuple[int, bytes]]] = {}
        for m in b.messages():
            raw.setdefault(m.topic, []).append((m.log_time_ns, m.data))
        assert raw == sent
        assert all(r.publish_time_ns == r.log_time_ns - 1 for r in b.records())

        with pytest.raises(SchemaError, match=r"/vendor/blob.*vendor_msgs/msg/Blob"):
            b.deserialize(sent["/vendor/blob"][0][1], "vendor_msgs/msg/Blob")
        with pytest.raises(SchemaError, match="AddTwoInts_Event"):
            b.typestore("/add_two_ints/_service_event")


def test_read_decoded_skips_with_a_warning(tmp_path: Path, sent: dict[str, list[tuple[int, bytes]]]) -> None:
    bag = _write(tmp_path / "b", sent, 9)
    with pytest.warns(SchemaWarning, match="/vendor/broken"):
        n = sum(1 for _ in read_decoded(bag, ["/rbt/sensors/load_cell", "/vendor/broken"]))
    assert n == N


def test_a_schema_encoding_rosbags_cannot_read_is_a_clear_error(tmp_path: Path) -> None:
    """rosbags' MCAP reader refuses a file with a schema encoding outside ros2msg/ros2idl/omgidl/''
    (a ros2-profile file from rosbag2 never has one): the error names the topic and the encoding."""
    bag = tmp_path / "j"
    write_rosbag2(bag, [RawTopic("/json", "vendor/msg/J", "jsonschema", "{}", [(5, b"{}")])], 9)
    with pytest.raises(BagFormatError, match=r"/json.*jsonschema"):
        open_bag(bag)


def test_metadata_that_disagrees_with_the_channels_loses_no_message(tmp_path: Path,
                                                                   sent: dict[str, list[tuple[int, bytes]]]) -> None:
    """rosbags reads a topic only from channels matching its metadata.yaml entry (type, encoding,
    QoS); when they disagree the files' own channels are read instead, with a warning."""
    bag = _write(tmp_path / "b", sent, 9)
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("depth: 100", "depth: 7"))  # the yaml no longer matches
    with pytest.warns(SchemaWarning, match="disagree on .*/rbt/sensors/roller_speed"), open_bag(bag) as b:
        counts: dict[str, int] = {}
        for m in b.messages():
            counts[m.topic] = counts.get(m.topic, 0) + 1
        assert counts == {t: len(v) for t, v in sent.items()}
        assert b.topics()["/rbt/sensors/roller_speed"].qos == SENSOR_QOS  # the channel's
        assert b.custom_data["test_id"] == "S-1"
