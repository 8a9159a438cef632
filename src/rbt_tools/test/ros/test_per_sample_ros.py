"""The per-sample CDR read by rclpy's own deserializer of the generated rbt_msgs types (needs the ROS env).

Raw bytes are not compared with ``serialize_message``: Fast CDR leaves its padding bytes
uninitialised (and pads before empty sequences); the byte layout is checked against rosbags in
test/core/test_per_sample.py. Here every field must come back through the generated type.
"""

from __future__ import annotations

import math

import numpy as np
from rbt_tools.core.per_sample import TESTING_STATE, PointSet, encode_test_points
from rbt_tools.per_sample_msgs import expand

T0 = 1_700_000_000_123_456_789


def _stamped(msg: object, ns: int, frame: str) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)  # type: ignore[attr-defined]
    msg.header.frame_id = frame  # type: ignore[attr-defined]


def test_testing_constant_is_the_messages() -> None:
    from rbt_msgs.msg import CellState

    assert TESTING_STATE == CellState.TESTING


def test_samples_are_what_rclpy_serializes() -> None:
    from rclpy.serialization import deserialize_message

    from rbt_msgs.msg import BrakeEstimate, EstimateSample, ForceSample, ForceSamples, SpeedSample, SpeedSamples

    blk = SpeedSamples(first_index=41, sample_period=1e-3, angular_velocity=[1.0, -2.5, 1e-300],
                       count=[1, 2, 3], counts_per_revolution=4096)
    _stamped(blk, T0, "idler")
    stamps, datas = expand("sensors/idler_speed", blk)
    for k, data in enumerate(datas):
        want = SpeedSample(index=41 + k, angular_velocity=blk.angular_velocity[k])
        _stamped(want, T0 + k * 1_000_000, "idler")
        assert deserialize_message(data, SpeedSample) == want  # generated __eq__: every field
        assert stamps[k] == T0 + k * 1_000_000
    f = ForceSamples(first_index=0, sample_period=0.5e-3, force=[3.0, math.nan], range_min=-1.0, range_max=1.0)
    _stamped(f, T0, "load_cell")
    _s, datas = expand("sensors/load_cell", f)
    back = deserialize_message(datas[1], ForceSample)
    assert back.index == 1 and math.isnan(back.force) and back.header.stamp.nanosec == (T0 + 500_000) % 10**9
    e = BrakeEstimate(first_index=5, sample_period=1e-3, slip=[0.1, 0.2], mu=[0.3, 0.4], mu_corrected=[0.5, 0.6],
                      mu_tire=[0.7, 0.8], brake_force=[1.0, 2.0], brake_force_corrected=[3.0, 4.0],
                      roller_angular_acceleration=[5.0, 6.0], roller_angular_velocity=[7.0, 8.0],
                      idler_angular_velocity=[9.0, 10.0], sample_status=[0, 2048], status=2048)
    _stamped(e, T0, "roller")
    _s, datas = expand("estimate", e)
    want_e = EstimateSample(index=6, slip=0.2, mu=0.4, mu_corrected=0.6, mu_tire=0.8, brake_force=2.0,
                            brake_force_corrected=4.0, roller_angular_acceleration=6.0, roller_angular_velocity=8.0,
                            idler_angular_velocity=10.0, status=2048)
    _stamped(want_e, T0 + 1_000_000, "roller")
    assert deserialize_message(datas[1], EstimateSample) == want_e


def test_test_points_are_what_rclpy_serializes() -> None:
    from rclpy.serialization import deserialize_message

    from rbt_msgs.msg import TestPoints

    for n in (0, 1, 5):
        slip = np.linspace(0.0, 0.5, n)
        want = TestPoints(test_id="t-7", testing=True, stride=2, slip=slip.tolist(), mu=(slip * 2).tolist(),
                          mu_corrected=(slip * 3).tolist())
        _stamped(want, T0, "")
        got = encode_test_points(PointSet(T0, "t-7", True, 2, slip, slip * 2, slip * 3))
        assert deserialize_message(got, TestPoints) == want, n
