"""ROS-free recorder core: selection, QoS rule, stamp extraction, queue and writer thread."""

from __future__ import annotations

import random
import threading
import time
from pathlib import Path

import pytest
import yaml
from rbt_bag.qos import qos_profile
from rbt_bag.reader import open_bag
from rbt_bag.recording import Recording, TopicSelection, choose_qos, incompatible_with, stamp_reader
from rbt_bag.testing import SPEED, make_speed, message, serialize
from rbt_bag.types import typestore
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
    rel_vol = qos_profile("reliable", "volatile", depth=5000)
    be = qos_profile("best_effort", "volatile")
    c = choose_qos([rel_tl])
    assert (c.reliability, c.durability, c.depth, c.warnings) == ("reliable", "transient_local", 1000, ())
    c = choose_qos([rel_tl, rel_vol])
    assert (c.reliability, c.durability, c.depth) == ("reliable", "volatile", 5000)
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
        # publish times come from the stored records (rosbags' message stream does not carry them)
        assert next(b.records()).publish_time_ns == 1_700_000_000_000_000_000  # header stamp of block 0


class _StepClock:
    """Monotonic clock advancing ``step_s`` per call (the writer thread calls it once per message)."""

    def __init__(self, step_s: float) -> None:
        self.step_s = step_s
        self.now = 0.0
        self.lock = threading.Lock()

    def __call__(self) -> float:
        with self.lock:
            self.now += self.step_s
            return self.now


def test_continuous_load_fsyncs_every_period(tmp_path: Path, rng: random.Random,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """Under load the queue never runs empty, yet the open chunk is closed and fsynced every period."""
    w = BagWriter(tmp_path / "load", chunk_interval_s=None, chunk_size_bytes=1 << 30)  # no chunk closing
    syncs: list[int] = []  # messages written when each fsync happened
    real_flush = w.flush

    def spy(*, fsync: bool = False) -> None:
        if fsync:
            syncs.append(w.stats["/s"].message_count)
        real_flush(fsync=fsync)

    monkeypatch.setattr(w, "flush", spy)
    # 1/128 s a message (exact in binary, so no rounding at the period boundary), 1 s period; the
    # idle timeout is far above the test's duration: the idle branch never runs, as under real load
    rec = Recording(w, queue_size=1000, idle_flush_s=3600.0, fsync_period_s=1.0, clock=_StepClock(1 / 128))
    rec.add_topic("/s", SPEED, None)
    data = [serialize(make_speed(i, rng), SPEED) for i in range(20)]
    for i in range(640):  # queued before the thread starts: one uninterrupted burst of 5 s clock time
        assert rec.offer("/s", data[i % 20], 1000 + i)
    rec.start()
    rec.stop()
    assert rec.counts["/s"].written == 640
    # the thread reads the clock once at start and once after each message: message m is written at
    # (m + 1)/128 s, so a sync falls after every 128 messages
    assert syncs == [128, 256, 384, 512, 640]


def test_fsync_leaves_complete_chunks_on_disk_while_recording(tmp_path: Path, rng: random.Random) -> None:
    """After a load-triggered sync, the unfinished file already holds every message written so far."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk

    w = BagWriter(tmp_path / "open", chunk_interval_s=None, chunk_size_bytes=1 << 30)
    rec = Recording(w, queue_size=1000, idle_flush_s=3600.0, fsync_period_s=1.0, clock=_StepClock(1 / 128))
    rec.add_topic("/s", SPEED, None)
    payload = serialize(make_speed(0, rng), SPEED)
    for i in range(150):
        rec.offer("/s", payload, 1000 + i)
    rec.start()
    # wait for the writer thread to take every message (a condition, polled)
    deadline = time.monotonic() + 10.0
    while rec.counts["/s"].written < 150 and time.monotonic() < deadline:
        time.sleep(0.005)
    with open(w.files[0], "rb") as f:  # the file is still open and unfinished
        n = 0
        try:
            for r in StreamReader(f, emit_chunks=True).records:
                if isinstance(r, Chunk):
                    n += sum(1 for x in breakup_chunk(r) if type(x).__name__ == "Message")
        except Exception:  # the stream ends without footer: that is the point
            pass
    rec.stop()
    # the sync after message 128 closed a chunk with those 128; the other 22 are in the open chunk
    assert n == 128, n


def test_latest_calibration_goes_into_custom_data(tmp_path: Path) -> None:
    T = typestore().types
    cal = "rbt_msgs/msg/InertiaCalibration"

    def calib(jc: float) -> bytes:
        msg = message(cal, stamp=T["builtin_interfaces/msg/Time"](sec=7, nanosec=9), inertia_jc=jc,
                      inertia_jc_stddev=0.25, sample_count=4000, residual_rms=1.5, method="integral-ls",
                      valid=True, message="ok", data_source="live", tester_configuration="cell A")
        return serialize(msg, cal)

    rec = Recording(BagWriter(tmp_path / "c"))
    rec.add_topic("/rbt/calibration", cal, None)
    rec.start()
    rec.offer("/rbt/calibration", calib(140.0), 1)
    rec.offer("/rbt/calibration", calib(141.5), 2)
    rec.stop()
    with open_bag(tmp_path / "c") as b:
        stored = yaml.safe_load(b.custom_data["calibration"])
        assert b.topics()["/rbt/calibration"].message_count == 2  # the topic itself is recorded too
    assert stored["topic"] == "/rbt/calibration" and stored["type"] == cal
    assert stored["message"]["inertia_jc"] == 141.5  # the latest one
    assert stored["message"]["stamp"] == {"sec": 7, "nanosec": 9}
    assert stored["message"]["method"] == "integral-ls" and stored["message"]["valid"] is True

    # an explicit calibration (recorder --calibration FILE) wins over the topic
    rec2 = Recording(BagWriter(tmp_path / "d", custom_metadata={"calibration": "from file"}))
    rec2.add_topic("/rbt/calibration", cal, None)
    rec2.start()
    rec2.offer("/rbt/calibration", calib(140.0), 1)
    rec2.stop()
    with open_bag(tmp_path / "d") as b:
        assert b.custom_data["calibration"] == "from file"
