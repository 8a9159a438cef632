"""Recorder graph tests: real processes (scripts/ros2run.sh), a known publisher, checks on the bag."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rbt_bag.reader import open_bag
from rbt_bag.recover import recover
from rosbags.highlevel import AnyReader

pytestmark = pytest.mark.graph

HERE = Path(__file__).resolve().parent
FAKE = HERE / "fake_sensors.py"
sys.path.insert(0, str(HERE))
from fake_sensors import TOPICS, expected_value  # noqa: E402

ALL = [f"/rbt/{t}" for t in TOPICS]
#: The recorder must finish the bag within this time after SIGINT/SIGTERM (acceptance target).
CLOSE_DEADLINE_S = 5.0


def start_fake(tmp: Path, name: str, *extra: str) -> tuple[subprocess.Popen[bytes], Path]:
    out = tmp / f"{name}.json"
    log = (tmp / f"{name}.log").open("wb")
    proc = subprocess.Popen([sys.executable, str(FAKE), "--out", str(out), "--node-name", name, *extra],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    return proc, out


def check_decoded(bag: Path, sent: dict[str, int] | None, block: int = 10) -> dict[str, int]:
    """Every message decodes to the expected values; first_index continuous from 0 on every topic."""
    counts: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            n = counts.get(conn.topic, 0)
            assert msg.first_index == n * block, (conn.topic, msg.first_index, n)
            values = (msg.angular_velocity if "speed" in conn.topic else
                      msg.force if "load_cell" in conn.topic else msg.roller_angular_velocity)
            assert list(values) == [expected_value(conn.topic, n * block + k) for k in range(block)]
            counts[conn.topic] = n + 1
    if sent is not None:
        assert counts == sent
    return counts


def wait_for(pred: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)  # polling interval of a condition


def test_records_everything_and_closes_on_sigterm(workspace_built: Path, shm_guard: None,
                                                  node_logs: Path, tmp_path: Path) -> None:
    from rbt_tools.testing import running, start_node

    bag = tmp_path / "bag"
    rec = start_node("rbt_driver", "recorder", ["--out", str(bag), "--topics", *ALL, "--test-id", "T-42"],
                     log_dir=node_logs)
    with running(rec):
        fake, sent_file = start_fake(tmp_path, "fake", "--duration-s", "5.5", "--wait-subscribers")
        assert fake.wait(timeout=60) == 0
        sent = json.loads(sent_file.read_text())["sent"]
        assert all(n >= 500 for n in sent.values())  # 5.5 s at 100 blocks/s
        # the publisher waited for acks, so every block has reached the recorder
        t_sig = time.monotonic()
        rec.send(signal.SIGTERM)
        wait_for((bag / "metadata.yaml").exists, CLOSE_DEADLINE_S, "metadata.yaml")
        assert time.monotonic() - t_sig < CLOSE_DEADLINE_S
        assert rec.wait(CLOSE_DEADLINE_S) == 0, rec.log()
    check_decoded(bag, sent)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 8
    assert info["message_count"] == sum(sent.values())
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == sent
    assert info["custom_data"]["test_id"] == "T-42"
    assert "software_version" in info["custom_data"] and "provenance" in info["custom_data"]
    counts = yaml.safe_load(info["custom_data"]["rbt_recorder_counts"])
    assert all(c["dropped"] == 0 and c["received"] == c["written"] for c in counts.values())
    with open(bag / "bag_0.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert sum(1 for _ in reader.iter_messages()) == sum(sent.values())
    with open_bag(bag) as b:  # publish time = header stamp, which the fake sets to its send time
        for m in b.records():  # the stored records (rosbags' message stream has no publish times)
            assert 0 <= m.log_time_ns - m.publish_time_ns < 2_000_000_000


def _max_messages_per_chunk(mcap_path: Path) -> int:
    best = 0
    with open(mcap_path, "rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    best = max(best, sum(isinstance(r, Message) for r in breakup_chunk(rec)))
        except Exception:
            pass
    return best


def test_sigkill_then_recover_loses_at_most_the_last_chunk(workspace_built: Path, shm_guard: None,
                                                           node_logs: Path, tmp_path: Path) -> None:
    from rbt_tools.testing import start_node

    bag = tmp_path / "bag"
    rec = start_node("rbt_driver", "recorder", ["--out", str(bag), "--topics", *ALL], log_dir=node_logs)
    fake, _ = start_fake(tmp_path, "fake", "--duration-s", "12", "--wait-subscribers")
    try:
        wait_for(lambda: "subscribed /rbt/sim/truth" in rec.log(), 30, "recorder subscriptions")
        t_start = time.time_ns()
        wait_for(lambda: time.time_ns() - t_start > 5_500_000_000, 10, "5.5 s of recording")
        rec.send(signal.SIGKILL)
        kill_ns = time.time_ns()
        rec.wait(5)
    finally:
        fake.send_signal(signal.SIGINT)
        fake.wait(10)
    report = recover(bag, tmp_path / "fixed")
    counts = check_decoded(tmp_path / "fixed", None)  # gap-free prefix on every topic, exact values
    per_chunk = _max_messages_per_chunk(bag / "bag_0.mcap")
    assert per_chunk > 0
    # Blocks sent before the kill: stamps are send times; 50 ms covers DDS + queue transit.
    with open_bag(tmp_path / "fixed") as fixed:
        last = max(m.publish_time_ns for m in fixed.records())
    rate_per_s = 4 * 100
    sent_before_kill = sum(counts.values()) + (kill_ns - last) * rate_per_s / 1e9
    lost = sent_before_kill - report.messages
    assert lost <= per_chunk + 0.05 * rate_per_s, (lost, per_chunk, report.summary())
    assert report.messages >= 4 * 100 * 4  # at least 4 of the 5.5 s


def test_pause_resume_stop_services_and_start_paused(workspace_built: Path, shm_guard: None, node_logs: Path,
                                                     tmp_path: Path, probe: Any) -> None:
    from rbt_tools.testing import running, start_node
    from std_srvs.srv import Trigger

    bag = tmp_path / "bag"
    rec = start_node("rbt_driver", "recorder",
                     ["--out", str(bag), "--regex", "^/rbt/sensors/", "--exclude", "idler", "--start-paused"],
                     log_dir=node_logs)
    from rbt_msgs.msg import SpeedSamples

    seen = probe.collect("/rbt/sensors/roller_speed", SpeedSamples)
    with running(rec):
        fake, _ = start_fake(tmp_path, "fake", "--duration-s", "30", "--wait-subscribers",
                             "--topics", "sensors/roller_speed", "sensors/load_cell")
        try:
            wait_for(lambda: rec.log().count("subscribed ") >= 2, 30, "subscriptions")
            # data flows while the recorder is paused: the probe sees it, the recorder discards it
            probe.wait_for_messages(seen, 20, 30, "roller speed")
            assert probe.call(Trigger, "/recorder/resume", Trigger.Request()).success
            probe.wait_for_messages(seen, len(seen) + 20, 30, "roller speed")
            late, _ = start_fake(tmp_path, "late", "--duration-s", "30", "--topics", "sensors/idler_speed",
                                 "sim/truth", "--ns", "/rbt")
            try:
                probe.wait_for_publisher("/rbt/sensors/idler_speed")
                assert probe.call(Trigger, "/recorder/pause", Trigger.Request()).success
                probe.wait_for_messages(seen, len(seen) + 20, 30, "roller speed")
                assert probe.call(Trigger, "/recorder/resume", Trigger.Request()).success
                probe.wait_for_messages(seen, len(seen) + 20, 30, "roller speed")
                assert probe.call(Trigger, "/recorder/stop", Trigger.Request()).success
                assert rec.wait(CLOSE_DEADLINE_S) == 0, rec.log()
            finally:
                late.send_signal(signal.SIGINT)
                late.wait(10)
        finally:
            fake.send_signal(signal.SIGINT)
            fake.wait(10)
    with open_bag(bag) as b:
        # regex selects sensors/*, exclude removes idler; truth is not selected at all
        assert set(b.topics()) == {"/rbt/sensors/roller_speed", "/rbt/sensors/load_cell"}
        counts = yaml.safe_load(b.custom_data["rbt_recorder_counts"])
    assert all(c["paused"] > 0 for c in counts.values())  # start paused discarded messages
    assert all(c["written"] > 0 and c["dropped"] == 0 for c in counts.values())


def test_mixed_qos_subscribes_best_effort_and_warns(workspace_built: Path, shm_guard: None, node_logs: Path,
                                                    tmp_path: Path, probe: Any) -> None:
    """A best-effort publisher joining a reliable subscription: warning, re-subscription, its data recorded.

    Deterministic order (the recorder subscribes reliable to the first publisher before the
    best-effort one exists): which publisher DDS discovers first is otherwise a race, and a recorder
    that sees the best-effort publisher first correctly subscribes best-effort without any warning.
    """
    from rbt_tools.testing import running, start_node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rbt_msgs.msg import ForceSamples

    topic = "/rbt/sensors/load_cell"
    bag = tmp_path / "bag"
    # the probe subscribes best-effort: it matches both publishers
    seen = probe.collect(topic, ForceSamples, QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    rel, _ = start_fake(tmp_path, "rel", "--duration-s", "30", "--topics", "sensors/load_cell")
    be = None
    try:
        rec = start_node("rbt_driver", "recorder", ["--out", str(bag), "--all"], log_dir=node_logs)
        with running(rec):
            wait_for(lambda: f"subscribed {topic} [rbt_msgs/msg/ForceSamples] reliable/volatile" in rec.log(), 30,
                     "reliable subscription to the first (reliable) publisher")
            be, _ = start_fake(tmp_path, "be", "--duration-s", "30", "--topics", "sensors/load_cell",
                               "--best-effort", "--ns", "/rbt")
            wait_for(lambda: f"subscribed {topic} [rbt_msgs/msg/ForceSamples] best_effort/volatile" in rec.log(),
                     30, "best-effort re-subscription")
            log = rec.log()
            # The warning names the publisher's node when the graph already knows it; right after
            # discovery DDS may report it as _NODE_NAME_UNKNOWN_, so only the reason is asserted.
            assert "publisher is best_effort, recorder subscribed reliable; re-subscribing" in log, log
            assert "publishers mix reliable and best_effort" in log, log
            assert "(2 publisher(s))" in log.split("best_effort/volatile")[-1].splitlines()[0], log
            # only the best-effort publisher is left: what it sends must still be recorded
            rel.send_signal(signal.SIGINT)
            assert rel.wait(10) == 0
            rel_gone_ns = time.time_ns()
            # 1 s (~100 blocks) of the best-effort publisher alone, as seen by the probe (0.3 s left only
            # 4 recorded blocks once on a loaded machine: the recorder's re-subscription lags the probe)
            probe.wait_for(lambda: bool(seen) and _stamp_ns(seen[-1]) > rel_gone_ns + 1_000_000_000, 30,
                           "best-effort blocks sent after the reliable publisher exited")
        assert rec.returncode == 0, rec.log()
        assert rec.stop_signals == ["SIGINT"]
    finally:
        for p in (rel, be):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                p.wait(10)
    with open_bag(bag) as b:
        stamps = [m.publish_time_ns for m in b.records([topic])]
    # header stamps are the fakes' send times: these came from the best-effort publisher alone
    assert sum(s > rel_gone_ns for s in stamps) >= 10, (len(stamps), rel_gone_ns)


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def test_refuses_existing_and_unwritable_outputs(workspace_built: Path, node_logs: Path, tmp_path: Path) -> None:
    from rbt_tools.testing import start_node

    (tmp_path / "exists").mkdir()
    rec = start_node("rbt_driver", "recorder", ["--out", str(tmp_path / "exists")], log_dir=node_logs, name="r1")
    assert rec.wait(30) == 1
    assert "never overwritten" in rec.log()
    (tmp_path / "file").write_text("x")
    rec2 = start_node("rbt_driver", "recorder", ["--out", str(tmp_path / "file" / "bag")], log_dir=node_logs,
                      name="r2")
    assert rec2.wait(30) == 1
    assert "cannot create bag directory" in rec2.log()
