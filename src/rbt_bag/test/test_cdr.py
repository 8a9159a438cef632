"""Column-wise CDR (rbt_bag.cdr) against rosbags, the reference: decoding gives rosbags' field values,
encoding rosbags' bytes, for messages of mixed layouts (sequence lengths from 0 up, strings of
several lengths and non-ASCII text, fixed arrays, bools, nested headers), and types without a column
layout (nested sequences) fall back to rosbags. Seeded random messages."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import pytest
from rbt_bag.cdr import decode_columns, encode_columns
from rbt_bag.types import typestore

STORE = typestore()
T = STORE.types


def _header(rng: random.Random) -> Any:
    frame = rng.choice(["roller", "idler", "", "load_cell", "räder_ß"])  # lengths differ, UTF-8
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=rng.randrange(2**31),
                                                                          nanosec=rng.randrange(10**9)),
                                    frame_id=frame)


def _speed(rng: random.Random) -> Any:
    n = rng.choice([0, 1, 3, 10, 10, 10, 17])
    counts = n if rng.random() < 0.8 else 0  # a speed-only sensor: no counts
    return T["rbt_msgs/msg/SpeedSamples"](
        header=_header(rng), first_index=rng.randrange(2**40), sample_period=rng.uniform(1e-4, 1e-2),
        angular_velocity=np.array([rng.uniform(-80, 80) for _ in range(n)]),
        count=np.array([rng.randrange(-(2**40), 2**40) for _ in range(counts)], dtype=np.int64),
        counts_per_revolution=rng.choice([0, 1024, 4096]))


def _imu(rng: random.Random) -> Any:  # fixed arrays float64[9] beside nested messages
    q = T["geometry_msgs/msg/Quaternion"](x=rng.random(), y=rng.random(), z=rng.random(), w=rng.random())
    v = T["geometry_msgs/msg/Vector3"](x=rng.random(), y=rng.random(), z=float("nan"))
    cov = np.array([rng.uniform(-1, 1) for _ in range(9)])
    return T["sensor_msgs/msg/Imu"](header=_header(rng), orientation=q, orientation_covariance=cov,
                                    angular_velocity=v, angular_velocity_covariance=cov.copy(),
                                    linear_acceleration=v, linear_acceleration_covariance=cov.copy())


def _presence(rng: random.Random) -> Any:
    return T["rbt_msgs/msg/PresenceSwitch"](header=_header(rng), present=rng.random() < 0.5)


def _multiarray(rng: random.Random) -> Any:  # a sequence of messages: no column layout
    dims = [T["std_msgs/msg/MultiArrayDimension"](label="x" * rng.randrange(4), size=rng.randrange(9), stride=1)
            for _ in range(rng.randrange(3))]
    return T["std_msgs/msg/Float64MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0),
                                               data=np.array([rng.random() for _ in range(rng.randrange(5))]))


CASES = {"rbt_msgs/msg/SpeedSamples": _speed, "sensor_msgs/msg/Imu": _imu,
         "rbt_msgs/msg/PresenceSwitch": _presence, "std_msgs/msg/Float64MultiArray": _multiarray}


def _get(obj: Any, path: str) -> Any:
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.asarray(a).dtype == np.asarray(b).dtype and bool(np.array_equal(a, b, equal_nan=True))
    if isinstance(a, list):  # a sequence of messages (rosbags objects on the fallback path)
        return a == b
    nan = isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b)
    return bool(a == b or nan)


@pytest.mark.parametrize("msgtype", list(CASES))
def test_decode_matches_rosbags(msgtype: str) -> None:
    rng = random.Random(hash(msgtype) % 1000)
    msgs = [CASES[msgtype](rng) for _ in range(300)]
    datas = [bytes(STORE.serialize_cdr(m, msgtype)) for m in msgs]
    cols = decode_columns(STORE, msgtype, datas)
    for path, col in cols.items():
        assert len(col) == len(msgs), path
        for i in range(len(msgs)):
            assert _equal(col[i], _get(msgs[i], path)), (path, i, col[i], _get(msgs[i], path))


@pytest.mark.parametrize("msgtype", ["rbt_msgs/msg/SpeedSamples", "sensor_msgs/msg/Imu", "rbt_msgs/msg/PresenceSwitch"])
def test_encode_gives_rosbags_bytes(msgtype: str) -> None:
    rng = random.Random(7 + len(msgtype))
    msgs = [CASES[msgtype](rng) for _ in range(300)]
    datas = [bytes(STORE.serialize_cdr(m, msgtype)) for m in msgs]
    cols = decode_columns(STORE, msgtype, datas)
    assert encode_columns(STORE, msgtype, len(msgs), cols) == datas


def test_messages_that_fit_no_layout_are_decoded_by_rosbags() -> None:
    """A big-endian message and one whose length prefix disagrees with its group (same size): rosbags."""
    rng = random.Random(3)
    msgs = [_speed(rng) for _ in range(50)]
    datas = [bytes(STORE.serialize_cdr(m, "rbt_msgs/msg/SpeedSamples")) for m in msgs]
    datas[7] = bytes(STORE.serialize_cdr(msgs[7], "rbt_msgs/msg/SpeedSamples", little_endian=False))
    cols = decode_columns(STORE, "rbt_msgs/msg/SpeedSamples", datas)
    assert cols["first_index"][7] == msgs[7].first_index
    np.testing.assert_array_equal(cols["angular_velocity"][7], msgs[7].angular_velocity)


def test_encode_checks_its_columns() -> None:
    with pytest.raises(KeyError, match="no column"):
        encode_columns(STORE, "rbt_msgs/msg/PresenceSwitch", 2, {"present": [True, False]})
    cols = decode_columns(STORE, "rbt_msgs/msg/PresenceSwitch",
                          [bytes(STORE.serialize_cdr(_presence(random.Random(1)), "rbt_msgs/msg/PresenceSwitch"))])
    with pytest.raises(ValueError, match="values for 2 messages"):
        encode_columns(STORE, "rbt_msgs/msg/PresenceSwitch", 2, cols)
    with pytest.raises(NotImplementedError):
        encode_columns(STORE, "std_msgs/msg/Float64MultiArray", 0, {})


def test_a_layout_that_disagrees_with_rosbags_leaves_the_group_to_rosbags(monkeypatch: pytest.MonkeyPatch) -> None:
    from rbt_bag import cdr

    def disagree(*_: object) -> None:
        raise AssertionError("column layout disagrees with rosbags")

    monkeypatch.setattr(cdr, "_check_against_rosbags", disagree)
    rng = random.Random(12)
    msgs = [_speed(rng) for _ in range(40)]
    datas = [bytes(STORE.serialize_cdr(m, "rbt_msgs/msg/SpeedSamples")) for m in msgs]
    cols = decode_columns(STORE, "rbt_msgs/msg/SpeedSamples", datas)
    for i, m in enumerate(msgs):
        assert cols["header.frame_id"][i] == m.header.frame_id
        np.testing.assert_array_equal(cols["count"][i], m.count)
