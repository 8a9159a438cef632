"""Replay graph tests: bag -> replay -> recorder -> bag gives the same messages; offset, loop, /clock."""

from __future__ import annotations

import random
import signal
import time
from pathlib import Path
from typing import Any

import pytest
from rbt_bag.qos import qos_profile
from rbt_bag.reader import open_bag
from rbt_bag.testing import FORCE, SPEED, assert_msg_equal, make_force, make_speed, serialize
from rbt_bag.writer import BagWriter

pytestmark = pytest.mark.graph

N = 300
PERIOD_NS = 10_000_000  # 100 blocks/s, the cell's nominal block rate
T0_NS = 1_700_000_000_000_000_000
TOPICS = {"/rbt/sensors/roller_speed": SPEED, "/rbt/sensors/load_cell": FORCE}


def make_bag(path: Path) -> None:
    rng = random.Random(5)
    with BagWriter(path) as w:
        for topic, msgtype in TOPICS.items():
            w.add_topic(topic, msgtype, [qos_profile("reliable", "volatile", "keep_last", 100)])
        for i in range(N):
            t = T0_NS + i * PERIOD_NS
            w.write("/rbt/sensors/roller_speed", serialize(make_speed(i, rng), SPEED), t, t)
            w.write("/rbt/sensors/load_cell", serialize(make_force(i, rng), FORCE), t + 1000, t)


def wait_for(pred: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)  # polling interval of a condition


def test_round_trip_replay_then_record_gives_the_same_messages(workspace_built: Path, shm_guard: None,
                                                               node_logs: Path, tmp_path: Path) -> None:
    from rbt_tools.testing import running, start_node

    make_bag(tmp_path / "src")
    rec = start_node("rbt_driver", "recorder", ["--out", str(tmp_path / "again"), "--topics", *TOPICS],
                     log_dir=node_logs)
    with running(rec):
        rep = start_node("rbt_estimator", "replay", [str(tmp_path / "src"), "--rate", "3",
                                                     "--wait-for-subscribers-s", "30"], log_dir=node_logs)
        assert rep.wait(60) == 0, rep.log()
        assert f"done: {2 * N} messages published" in rep.log()
        rec.send(signal.SIGINT)
        assert rec.wait(5) == 0, rec.log()
    with open_bag(tmp_path / "src") as a, open_bag(tmp_path / "again") as b:
        assert {t: i.message_count for t, i in b.topics().items()} == {t: N for t in TOPICS}
        for topic in TOPICS:
            ma = [a.deserialize(m.data, m.msgtype) for m in a.messages([topic])]
            mb = [b.deserialize(m.data, m.msgtype) for m in b.messages([topic])]
            for x, y in zip(ma, mb, strict=True):
                assert_msg_equal(x, y)
        # rate 3: 2.99 s of bag time replays in ~1 s; 0.3 s allows start-up jitter on a loaded CI box
        lo, hi = b.time_range_ns() or (0, 0)
        assert abs((hi - lo) / 1e9 - 2.99 / 3) < 0.3
        assert b.topics()["/rbt/sensors/load_cell"].qos[0]["reliability"] == 1  # recorded QoS was reused


def test_bare_mcap_offset_loop_and_clock(workspace_built: Path, shm_guard: None, node_logs: Path,
                                         tmp_path: Path, probe: Any) -> None:
    from rbt_tools.testing import running, start_node
    from rosgraph_msgs.msg import Clock

    from rbt_msgs.msg import ForceSamples

    make_bag(tmp_path / "src")
    forces = probe.collect("/rbt/sensors/load_cell", ForceSamples)
    clocks = probe.collect("/clock", Clock)
    rep = start_node("rbt_estimator", "replay",
                     [str(tmp_path / "src" / "src_0.mcap"), "--rate", "4", "--start-offset-s", "2", "--loop",
                      "--clock", "50", "--topics", "/rbt/sensors/load_cell", "--wait-for-subscribers-s", "30"],
                     log_dir=node_logs)
    with running(rep):
        # offset 2 s of a 3 s bag: blocks 200..299 (log times >= T0 + 2 s), then again from 200
        probe.wait_for_messages(forces, 150, 60, "/rbt/sensors/load_cell")
    assert rep.returncode == 0 and rep.stop_signals == ["SIGINT"]
    idx = [m.first_index for m in forces]
    assert idx[:100] == [10 * i for i in range(200, 300)]
    assert idx[100:150] == [10 * i for i in range(200, 250)]  # looped
    stamps = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    assert stamps and all(T0_NS + 2 * 10**9 <= s <= T0_NS + 4 * 10**9 for s in stamps)
