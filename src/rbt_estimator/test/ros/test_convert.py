"""ros/convert.py: the calibration record through InertiaCalibration and back (every field of format
version 2, NaN = not identified), and the estimate block's load-cell zero in BrakeEstimate; with
the rosbags typestore's classes and CDR (the offline path) and with rclpy's generated classes (the
node's path, when the ROS environment is there)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from rbt_estimator.core.types import CalibrationRecord, EstimateBlock
from rbt_estimator.ros import convert

FULL = CalibrationRecord(
    inertia_jc_kg_m2=3.8213, inertia_jc_stddev_kg_m2=0.0057, sample_count=2100, residual_rms_nm=0.148,
    method="integral-ls", valid=True, message="Jc ok; drive free acceleration ...", stamp_ns=1_700_000_000_123_456_789,
    data_source="live: driver calibration run", tester_configuration="r_r=0.12 m, r_id=0.09125 m, L=0.5 m",
    load_cell_offset_n=0.195, viscous_coefficient_nm_s_rad=0.0, load_cell_sigma_n=5.03,
    drive_free_accel_rad_s2=89.07, drive_free_accel_slope_1_s=6.998, drive_free_accel_slope_stddev_1_s=0.038,
    drive_no_load_speed_rad_s=12.727, drive_line_min_speed_rad_s=6.46, drive_inertia_kg_m2=6.06,
    drive_inertia_stddev_kg_m2=0.051, drive_inertia_source="live: braking data of a test (1400 braking samples)")
#: a record before the drive inertia was identified (NaN fields)
PARTIAL = dataclasses.replace(FULL, drive_inertia_kg_m2=math.nan, drive_inertia_stddev_kg_m2=math.nan,
                              drive_inertia_source="")


def _same(a: CalibrationRecord, b: CalibrationRecord) -> None:
    for f in dataclasses.fields(CalibrationRecord):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), f.name
        else:
            assert x == y and type(x) is type(y), (f.name, x, y)


def _typestore_classes() -> tuple[Any, dict[str, Any]]:
    from rbt_bag.types import typestore

    store = typestore()
    names = {"InertiaCalibration": "rbt_msgs/msg/InertiaCalibration", "BrakeEstimate": "rbt_msgs/msg/BrakeEstimate",
             "Header": "std_msgs/msg/Header", "Time": "builtin_interfaces/msg/Time"}
    return store, {k: store.types[v] for k, v in names.items()}


def test_every_record_field_is_in_the_message() -> None:
    """InertiaCalibration holds a field for each CalibrationRecord field (a new record field without
    one would silently not reach the node's listeners)."""
    store, classes = _typestore_classes()
    msg = convert.calibration_msg(FULL, classes)
    assert len(store.fielddefs["rbt_msgs/msg/InertiaCalibration"][1]) == len(dataclasses.fields(CalibrationRecord))
    _same(convert.calibration_from_msg(msg), FULL)


@pytest.mark.parametrize("record", [FULL, PARTIAL], ids=["identified", "drive_not_identified"])
def test_record_round_trips_through_cdr(record: CalibrationRecord) -> None:
    store, classes = _typestore_classes()
    data = store.serialize_cdr(convert.calibration_msg(record, classes), "rbt_msgs/msg/InertiaCalibration")
    back = convert.calibration_from_msg(store.deserialize_cdr(data, "rbt_msgs/msg/InertiaCalibration"))
    _same(back, record)


def _block(zero_n: float) -> EstimateBlock:
    n = 10
    f = np.linspace(0.1, 0.2, n)
    return EstimateBlock(
        stamp_ns=1_700_000_000_000_000_000, first_index=30, sample_period_s=1e-3, segment=0, roller_omega_rad_s=f,
        idler_omega_rad_s=f, roller_alpha_rad_s2=f, slip=f, brake_force_n=f, brake_force_corrected_n=f, mu=f,
        mu_corrected=f, mu_tire=f, sample_status=np.full(n, 2048, dtype=np.uint32), inertia_jc_kg_m2=3.82,
        roller_counts_per_rev=4096, idler_counts_per_rev=4096, roller_angle_rad=f, idler_angle_rad=f,
        load_torque_nm=f, wheel_present=np.ones(n, bool), roller_state=np.zeros((n, 5)),
        idler_state=np.zeros((n, 3)), load_cell_zero_n=zero_n)


def test_estimate_carries_the_load_cell_zero_and_the_transient_flag() -> None:
    store, classes = _typestore_classes()
    data = store.serialize_cdr(convert.estimate_msg(_block(20.179), classes), "rbt_msgs/msg/BrakeEstimate")
    msg = store.deserialize_cdr(data, "rbt_msgs/msg/BrakeEstimate")
    assert msg.load_cell_zero == 20.179
    assert msg.status == 2048 and list(msg.sample_status) == [2048] * 10


def test_rclpy_messages() -> None:
    """The node's classes: the same round trip (rclpy's generated InertiaCalibration/BrakeEstimate)."""
    pytest.importorskip("rclpy")
    msgs = pytest.importorskip("rbt_msgs.msg")
    from builtin_interfaces.msg import Time
    from rbt_estimator.ros.estimator_node import _float_array, _uint_array
    from std_msgs.msg import Header

    classes = {"InertiaCalibration": msgs.InertiaCalibration, "BrakeEstimate": msgs.BrakeEstimate, "Header": Header,
               "Time": Time, "array": _float_array, "uarray": _uint_array}
    for record in (FULL, PARTIAL):
        _same(convert.calibration_from_msg(convert.calibration_msg(record, classes)), record)
    assert convert.estimate_msg(_block(-3.5), classes).load_cell_zero == -3.5
