"""per_sample: a bag with hand-built blocks in, the same bag plus one message per sample out (ROS-free)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rbt_bag.reader import open_bag
from rbt_bag.types import typestore
from rbt_bag.writer import BagWriter
from rbt_tools.per_sample_cli import main

MS = 1_000_000
T0 = 1_750_000_000_000_000_000  # stamp of the first sample of the bag
N = 10  # samples per block, 1 kHz


def _make(store: Any, msgtype: str, **values: Any) -> Any:
    """A typestore message with ``values``; every other field at its zero value."""
    cls = store.types[msgtype]
    kwargs: dict[str, Any] = {}
    for name, desc in store.fielddefs[msgtype][1]:
        if name in values:
            kwargs[name] = values[name]
        elif desc[0] == 1:  # a primitive (rosbags node type BASE)
            kwargs[name] = "" if desc[1][0] == "string" else (False if desc[1][0] == "bool" else 0)
        elif desc[0] == 2:  # a nested message
            kwargs[name] = _make(store, desc[1])
        else:  # an array or a sequence
            kwargs[name] = np.zeros(0) if desc[1][0][0] == 1 and desc[1][0][1][0] != "string" else []
    return cls(**kwargs)


def _header(store: Any, ns: int, frame: str) -> Any:
    return _make(store, "std_msgs/msg/Header", stamp=_make(store, "builtin_interfaces/msg/Time", sec=ns // 10**9,
                                                           nanosec=ns % 10**9), frame_id=frame)


def _slip(k: int) -> float:
    return 0.001 * k  # slip of estimate sample k (mu = 2 slip, mu_corrected = 3 slip)


def _write_input(path: Path, *, with_state: bool) -> dict[str, int]:
    store = typestore()
    w = BagWriter(path, custom_metadata={"rbt.source": "test", "x": "y"}, recorded_by="test")
    topics = {"/rbt/sensors/roller_speed": "rbt_msgs/msg/SpeedSamples",
              "/rbt/sensors/load_cell": "rbt_msgs/msg/ForceSamples",
              "/rbt/estimate": "rbt_msgs/msg/BrakeEstimate", "/rbt/other": "std_msgs/msg/String"}
    if with_state:
        topics["/rbt/cell/state"] = "rbt_msgs/msg/CellState"
    for name, t in topics.items():
        w.add_topic(name, t)
    counts = dict.fromkeys(topics, 0)

    def put(topic: str, msg: Any, log_ns: int) -> None:
        w.write(topic, store.serialize_cdr(msg, topics[topic]), log_ns, log_ns)
        counts[topic] += 1

    def state(ns: int, value: int, test_id: str) -> None:
        if with_state:
            put("/rbt/cell/state", _make(store, "rbt_msgs/msg/CellState", header=_header(store, ns, ""),
                                         state=value, test_id=test_id), ns)

    state(T0 - 5 * MS, 0, "")  # IDLE
    state(T0 + 5 * MS, 5, "T1")  # TESTING from 5 ms
    for b in range(3):
        ns = T0 + b * N * MS
        k = np.arange(b * N, (b + 1) * N)
        if b < 2:
            put("/rbt/sensors/roller_speed", _make(
                store, "rbt_msgs/msg/SpeedSamples", header=_header(store, ns, "roller"), first_index=b * N,
                sample_period=1e-3, angular_velocity=10.0 + 0.5 * k, count=k * 3, counts_per_revolution=4096),
                ns + 2 * MS)  # received 2 ms after its first sample
            put("/rbt/sensors/load_cell", _make(
                store, "rbt_msgs/msg/ForceSamples", header=_header(store, ns, "load_cell"), first_index=b * N,
                sample_period=1e-3, force=100.0 * k, range_min=-2500.0, range_max=2500.0), ns + 2 * MS)
        if b == 2:
            state(T0 + 25 * MS, 6, "T1")  # STOPPED at 25 ms, before the last estimate block arrives
        slip = np.array([_slip(int(i)) for i in k])
        slip[3] = math.nan  # one sample without slip: no point
        put("/rbt/estimate", _make(
            store, "rbt_msgs/msg/BrakeEstimate", header=_header(store, ns, "roller"), first_index=b * N,
            sample_period=1e-3, slip=slip, mu=2 * slip, mu_corrected=3 * slip, mu_tire=4 * slip,
            brake_force=k * 1.0, brake_force_corrected=k * 2.0, roller_angular_acceleration=k * 0.1,
            sample_status=np.full(N, 32, dtype=np.uint32), roller_angular_velocity=k * 0.2,
            idler_angular_velocity=k * 0.3), ns + 30 * MS)
    put("/rbt/other", _make(store, "std_msgs/msg/String", data="kept"), T0)
    w.close()
    return counts


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)


def test_per_sample_topics_copy_and_test_points(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    counts = _write_input(src, with_state=True)
    assert main([str(src), "--out", str(out), "--test-points-period-s", "0"]) == 0
    assert "/rbt/samples/estimate: 30" in capsys.readouterr().out
    with open_bag(src) as a, open_bag(out) as b:
        assert b.custom_data["x"] == "y" and b.custom_data["rbt.source"] == "test"
        topics = b.topics()
        assert set(topics) == set(a.topics()) | {"/rbt/samples/roller_speed", "/rbt/samples/load_cell",
                                                 "/rbt/samples/estimate", "/rbt/test/points"}
        # every input record is copied as it was
        assert sorted((m.topic, m.log_time_ns, m.data) for m in a.records()) == sorted(
            (m.topic, m.log_time_ns, m.data) for m in b.records() if m.topic in counts)
        got: dict[str, list[tuple[int, Any]]] = {}
        for m, msg in b.decoded(["/rbt/samples/roller_speed", "/rbt/samples/load_cell", "/rbt/samples/estimate",
                                 "/rbt/test/points"]):
            got.setdefault(m.topic, []).append((m.log_time_ns, msg))
    assert [len(got[t]) for t in ("/rbt/samples/roller_speed", "/rbt/samples/load_cell", "/rbt/samples/estimate")] \
        == [20, 20, 30]  # one message per sample
    for k, (log_ns, msg) in enumerate(got["/rbt/samples/roller_speed"]):
        assert log_ns == _stamp(msg) == T0 + k * MS  # the sample's own time, 1 ms apart
        assert (msg.index, msg.angular_velocity, msg.header.frame_id) == (k, 10.0 + 0.5 * k, "roller")
    assert [m.force for _, m in got["/rbt/samples/load_cell"]] == [100.0 * k for k in range(20)]
    for k, (log_ns, m) in enumerate(got["/rbt/samples/estimate"]):
        assert log_ns == _stamp(m) == T0 + k * MS and m.index == k and m.status == 32
        if k % N != 3:
            assert (m.slip, m.mu, m.mu_corrected, m.mu_tire) == (_slip(k), 2 * _slip(k), 3 * _slip(k), 4 * _slip(k))
        assert (m.brake_force, m.roller_angular_velocity, m.idler_angular_velocity) == (k, k * 0.2, k * 0.3)
    last = got["/rbt/test/points"][-1][1]
    # TESTING from 5 ms to 25 ms: samples 5 ... 24 without the two NaN slips (13, 23)
    want = [_slip(k) for k in range(5, 25) if k % N != 3]
    assert (last.test_id, last.testing, last.stride) == ("T1", False, 1)
    assert last.slip.tolist() == want and last.mu.tolist() == [2 * s for s in want]
    assert last.mu_corrected.tolist() == [3 * s for s in want]
    # IDLE first: an empty set, no test; then the test starts empty and marked running
    idle, first = got["/rbt/test/points"][0][1], got["/rbt/test/points"][1][1]
    assert (idle.test_id, idle.testing, len(idle.slip)) == ("", False, 0)
    assert (first.test_id, first.testing, len(first.slip)) == ("T1", True, 0)
    # a second pass is refused: the output holds the per-sample topics already
    assert main([str(out), "--out", str(tmp_path / "again")]) == 1
    assert "already holds" in capsys.readouterr().err and not (tmp_path / "again").exists()


def test_without_cell_state_all_samples_are_one_test(tmp_path: Path) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    _write_input(src, with_state=False)
    assert main([str(src), "--out", str(out)]) == 0
    with open_bag(out) as b:
        msgs = [msg for _m, msg in b.decoded(["/rbt/test/points"])]
    assert msgs[-1].test_id == "" and msgs[-1].slip.tolist() == [_slip(k) for k in range(30) if k % N != 3]


def test_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 1
    assert "cannot read" in capsys.readouterr().err
    w = BagWriter(tmp_path / "plain", recorded_by="test")
    w.add_topic("/rbt/other", "std_msgs/msg/String")
    w.close()
    assert main([str(tmp_path / "plain"), "--out", str(tmp_path / "o2")]) == 1
    assert "no block topic" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path / "plain")])  # --out missing
    assert exc.value.code == 2
    assert main([str(tmp_path / "plain"), "--out", str(tmp_path / "o3"), "--max-test-points", "1"]) == 2
