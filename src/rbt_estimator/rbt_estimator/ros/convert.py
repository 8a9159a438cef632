"""Messages <-> core records, for rclpy messages and rosbags messages alike (same field names).

Input conversion is duck-typed; output conversion takes the message classes (rclpy's generated
classes in the node, the rosbags typestore's classes offline) so that both paths share one code.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rbt_estimator.core.types import (
    IDLER,
    ROLLER,
    CalibrationRecord,
    EstimateBlock,
    ForceBlock,
    MotorEvent,
    PresenceSample,
    SpeedBlock,
)

_NS = 1_000_000_000


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def speed_block(msg: Any, sensor: str) -> SpeedBlock:
    """SpeedSamples -> SpeedBlock (raises InputError on malformed messages)."""
    if sensor not in (ROLLER, IDLER):
        raise ValueError(sensor)
    return SpeedBlock(sensor, stamp_ns(msg.header.stamp), int(msg.first_index), float(msg.sample_period),
                      np.asarray(msg.angular_velocity, dtype=np.float64), np.asarray(msg.count, dtype=np.int64),
                      int(msg.counts_per_revolution))


def force_block(msg: Any) -> ForceBlock:
    return ForceBlock(stamp_ns(msg.header.stamp), int(msg.first_index), float(msg.sample_period),
                      np.asarray(msg.force, dtype=np.float64), float(getattr(msg, "range_min", math.nan)),
                      float(getattr(msg, "range_max", math.nan)))


def presence(msg: Any) -> PresenceSample:
    return PresenceSample(stamp_ns(msg.header.stamp), bool(msg.present))


def motor_event(msg: Any) -> MotorEvent:
    """MotorCommand -> MotorEvent (the header stamp is the time the command takes effect)."""
    return MotorEvent(stamp_ns(msg.header.stamp), bool(msg.enable))


def _time(cls: Any, ns: int) -> Any:
    return cls(sec=int(ns // _NS), nanosec=int(ns % _NS))


def estimate_msg(block: EstimateBlock, classes: dict[str, Any]) -> Any:
    """EstimateBlock -> rbt_msgs/msg/BrakeEstimate; classes: 'BrakeEstimate', 'Header', 'Time'."""
    header = classes["Header"](stamp=_time(classes["Time"], block.stamp_ns), frame_id="roller")

    def f(a: np.ndarray) -> Any:
        return classes.get("array", lambda x: x)(np.ascontiguousarray(a, dtype=np.float64))

    return classes["BrakeEstimate"](
        header=header, first_index=int(block.first_index), sample_period=float(block.sample_period_s),
        roller_angular_acceleration=f(block.roller_alpha_rad_s2), slip=f(block.slip),
        brake_force=f(block.brake_force_n), brake_force_corrected=f(block.brake_force_corrected_n),
        mu=f(block.mu), mu_corrected=f(block.mu_corrected), mu_tire=f(block.mu_tire),
        inertia_jc=float(block.inertia_jc_kg_m2), status=int(block.status),
        sample_status=classes.get("uarray", lambda x: x)(np.ascontiguousarray(block.sample_status, dtype=np.uint32)),
        roller_angular_velocity=f(block.roller_omega_rad_s), idler_angular_velocity=f(block.idler_omega_rad_s))


def calibration_msg(rec: CalibrationRecord, classes: dict[str, Any]) -> Any:
    """CalibrationRecord -> rbt_msgs/msg/InertiaCalibration."""
    return classes["InertiaCalibration"](
        stamp=_time(classes["Time"], rec.stamp_ns), inertia_jc=float(rec.inertia_jc_kg_m2),
        inertia_jc_stddev=float(rec.inertia_jc_stddev_kg_m2), sample_count=int(rec.sample_count),
        residual_rms=float(rec.residual_rms_nm), method=rec.method, valid=bool(rec.valid), message=rec.message,
        data_source=rec.data_source, tester_configuration=rec.tester_configuration,
        load_cell_offset=float(rec.load_cell_offset_n), viscous_coefficient=float(rec.viscous_coefficient_nm_s_rad),
        load_cell_noise=float(rec.load_cell_sigma_n), drive_free_acceleration=float(rec.drive_free_accel_rad_s2),
        drive_acceleration_slope=float(rec.drive_free_accel_slope_1_s),
        drive_acceleration_slope_stddev=float(rec.drive_free_accel_slope_stddev_1_s),
        drive_no_load_speed=float(rec.drive_no_load_speed_rad_s), drive_inertia=float(rec.drive_inertia_kg_m2),
        drive_inertia_stddev=float(rec.drive_inertia_stddev_kg_m2), drive_inertia_source=rec.drive_inertia_source)


def calibration_from_msg(msg: Any) -> CalibrationRecord:
    def fl(v: Any) -> float:
        x = float(v)
        return x if math.isfinite(x) else math.nan

    return CalibrationRecord(fl(msg.inertia_jc), fl(msg.inertia_jc_stddev), int(msg.sample_count),
                             fl(msg.residual_rms), str(msg.method), bool(msg.valid), str(msg.message),
                             stamp_ns(msg.stamp), str(msg.data_source), str(msg.tester_configuration),
                             fl(msg.load_cell_offset), fl(msg.viscous_coefficient), fl(msg.load_cell_noise),
                             fl(msg.drive_free_acceleration), fl(msg.drive_acceleration_slope),
                             fl(msg.drive_acceleration_slope_stddev), fl(msg.drive_no_load_speed),
                             fl(msg.drive_inertia), fl(msg.drive_inertia_stddev), str(msg.drive_inertia_source))
