"""Recovery of truncated bags: everything in complete chunks comes back, the result is valid."""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rbt_bag.errors import BagExistsError, BagFormatError
from rbt_bag.reader import open_bag
from rbt_bag.recover import recover
from rbt_bag.testing import SPEED, assert_msg_equal, make_speed, serialize
from rbt_bag.writer import BagWriter
from rosbags.highlevel import AnyReader

N = 2000


@pytest.fixture(scope="module")
def complete_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[object]]:
    rng = random.Random(7)
    bag = tmp_path_factory.mktemp("src") / "good"
    sent = []
    with BagWriter(bag, chunk_size_bytes=8 * 1024, custom_metadata={"test_id": "R-9"}) as w:
        w.add_topic("/rbt/sensors/roller_speed", SPEED, [{"reliability": "reliable", "depth": 100}])
        for i in range(N):
            msg = make_speed(i, rng)
            sent.append(msg)
            w.write("/rbt/sensors/roller_speed", serialize(msg, SPEED), 10**9 + i * 10**7, i)
    return bag, sent


def _chunk_ends(mcap_path: Path) -> list[tuple[int, int]]:
    """(end offset of each chunk record, messages up to and including that chunk), from the summary."""
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        out, total = [], 0
        for ci in summary.chunk_indexes:  # log times are unique and increasing: a time range = a chunk
            total += sum(1 for _ in reader.iter_messages(starting_at=ci.message_start_time,
                                                         ending_at=ci.message_end_time))
            out.append((ci.chunk_start_offset + ci.chunk_length, total))
    return out


@pytest.mark.parametrize("fraction", [0.0, 0.001, 0.13, 0.5, 0.77, 0.999])
def test_truncated_file_recovers_all_complete_chunks(tmp_path: Path, complete_bag: tuple[Path, list[object]],
                                                     fraction: float) -> None:
    bag, sent = complete_bag
    src = bag / "good_0.mcap"
    data = src.read_bytes()
    cut = int(len(data) * fraction)
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "damaged_0.mcap").write_bytes(data[:cut])
    report = recover(damaged, tmp_path / "fixed")

    # expected: exactly the messages of every chunk record that lies completely before the cut
    expected = max([n for end, n in _chunk_ends(src) if end <= cut] + [0])
    assert report.messages == expected
    assert report.bytes_lost == len(data[:cut]) - report.files[0].good_bytes
    with open(tmp_path / "fixed" / "fixed_0.mcap", "rb") as f:
        assert make_reader(f, validate_crcs=True).get_summary() is not None
    with AnyReader([tmp_path / "fixed"]) as reader:
        got = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
    assert len(got) == report.messages
    for a, b in zip(got, sent, strict=False):  # a prefix, in order, equal
        assert_msg_equal(a, b)
    with open_bag(tmp_path / "fixed") as fixed:
        if cut > 200:  # the custom-data record sits right after the header
            assert fixed.custom_data["test_id"] == "R-9"
        assert fixed.custom_data["rbt_recovered_from"].endswith("damaged")


def test_every_cut_offset_recovers_a_prefix(tmp_path: Path, complete_bag: tuple[Path, list[object]]) -> None:
    """Scan many cut points: recovery never fails and never invents or reorders messages."""
    bag, _ = complete_bag
    data = (bag / "good_0.mcap").read_bytes()
    rng = random.Random(3)
    previous = -1
    for k, cut in enumerate(sorted(rng.sample(range(len(data)), 25))):
        dmg = tmp_path / f"d{k}.mcap"
        dmg.write_bytes(data[:cut])
        report = recover(dmg, tmp_path / f"f{k}")
        assert report.messages >= previous  # more bytes never yield fewer messages
        previous = report.messages
        with open_bag(tmp_path / f"f{k}") as b:
            firsts = [m.publish_time_ns for m in b.records()]
        assert firsts == list(range(len(firsts)))


def test_complete_bag_recovers_fully(tmp_path: Path, complete_bag: tuple[Path, list[object]]) -> None:
    bag, _ = complete_bag
    report = recover(bag, tmp_path / "copy")
    assert report.messages == N and report.bytes_lost == 0 and report.files[0].complete


def test_corrupted_chunk_stops_before_it(tmp_path: Path, complete_bag: tuple[Path, list[object]]) -> None:
    bag, _ = complete_bag
    data = bytearray((bag / "good_0.mcap").read_bytes())
    mid = len(data) // 2
    data[mid:mid + 64] = bytes(64)  # garbage in the middle (bad CRC or bad record)
    dmg = tmp_path / "bad.mcap"
    dmg.write_bytes(bytes(data))
    report = recover(dmg, tmp_path / "fixed")
    assert 0 < report.messages < N
    assert not report.files[0].complete and report.files[0].stop_reason


def test_recover_errors(tmp_path: Path, complete_bag: tuple[Path, list[object]]) -> None:
    bag, _ = complete_bag
    with pytest.raises(BagFormatError):
        recover(tmp_path / "missing", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagFormatError):
        recover(tmp_path / "empty", tmp_path / "out")
    shutil.copytree(bag, tmp_path / "exists")
    with pytest.raises(BagExistsError):
        recover(bag, tmp_path / "exists")


def test_recovery_keeps_stored_schemas_and_provenance(tmp_path: Path) -> None:
    """An empty schema and an IDL schema come back as stored (encoding and text), and the bag says
    who recorded it (the recorder), not the recover tool."""
    rng = random.Random(5)
    idl = "=" * 80 + "\nIDL: v/msg/R\nmodule v { module msg { struct R { double x; }; }; };\n"
    src = tmp_path / "rec"
    with BagWriter(src, chunk_size_bytes=2048, recorded_by="ROS node recorder") as w:
        w.add_topic("/s", SPEED)
        w.add_topic("/blob", "vendor_msgs/msg/Blob", msgdef="", schema_encoding="")
        w.add_topic("/idl", "v/msg/R", msgdef=idl, schema_encoding="ros2idl")
        for i in range(200):
            w.write("/s", serialize(make_speed(i, rng), SPEED), 10 + i, 10 + i)
            w.write("/blob", bytes([i % 256]) * 5, 10 + i, 10 + i)
            w.write("/idl", b"\x00\x01\x00\x00" + bytes(8), 10 + i, 10 + i)
    data = (src / "rec_0.mcap").read_bytes()
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "damaged_0.mcap").write_bytes(data[: len(data) * 2 // 3])  # killed: no summary, cut
    report = recover(damaged, tmp_path / "fixed")
    assert 0 < report.messages < 600
    with open_bag(tmp_path / "fixed") as fixed:
        topics = fixed.topics()
        assert (topics["/blob"].schema_encoding, topics["/blob"].msgdef) == ("", "")
        assert (topics["/idl"].schema_encoding, topics["/idl"].msgdef) == ("ros2idl", idl)
        assert fixed.custom_data["rbt.recorded_by"] == "ROS node recorder"
        assert fixed.custom_data["rbt_recovered_from"].endswith("damaged")
        assert set(fixed.unreadable_topics()) == {"/blob"}  # the IDL one decodes
