"""Messages <-> core records, for rclpy messages and rosbags messages alike (same field names).

Input conversion is duck-typed (the sensor messages through ``rbt_tools.sensor_blocks``, stamps
through ``rbt_tools.stamps``); output conversion takes the message classes (rclpy's generated
classes in the node, the rosbags typestore's classes offline) so that both paths share one code.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rbt_tools.sensor_blocks import force_block, motor_event, presence_sample, speed_block
from rbt_tools.stamps import stamp_ns, time_msg

from rbt_estimator.core.types import CalibrationRecord, EstimateBlock

# the message -> block conversions are the shared ones (the driver uses them too)
__all__ = ["calibration_from_msg", "calibration_msg", "estimate_msg", "force_block", "motor_event",
           "presence_sample", "speed_block", "stamp_ns"]


def estimate_msg(block: EstimateBlock, classes: dict[str, Any]) -> Any:
    """EstimateBlock -> rbt_msgs/msg/BrakeEstimate; classes: 'BrakeEstimate', 'Header', 'Time'."""
    header = classes["Header"](stamp=time_msg(block.stamp_ns, classes["Time"]), frame_id="roller")

    def f(a: np.ndarray) -> Any:
        return classes.get("array", lambda x: x)(np.ascontiguousarray(a, dtype=np.float64))

    return classes["BrakeEstimate"](
        header=header, first_index=int(block.first_index), sample_period=float(block.sample_period_s),
        roller_angular_acceleration=f(block.roller_alpha_rad_s2), slip=f(block.slip),
        brake_force=f(block.brake_force_n), brake_force_corrected=f(block.brake_force_corrected_n),
        mu=f(block.mu), mu_corrected=f(block.mu_corrected), mu_tire=f(block.mu_tire),
        inertia_jc=float(block.inertia_jc_kg_m2), status=int(block.status),
        sample_status=classes.get("uarray", lambda x: x)(np.ascontiguousarray(block.sample_status, dtype=np.uint32)),
        roller_angular_velocity=f(block.roller_omega_rad_s), idler_angular_velocity=f(block.idler_omega_rad_s),
        load_cell_zero=float(block.load_cell_zero_n))


def calibration_msg(rec: CalibrationRecord, classes: dict[str, Any]) -> Any:
    """CalibrationRecord -> rbt_msgs/msg/InertiaCalibration."""
    return classes["InertiaCalibration"](
        stamp=time_msg(rec.stamp_ns, classes["Time"]), inertia_jc=float(rec.inertia_jc_kg_m2),
        inertia_jc_stddev=float(rec.inertia_jc_stddev_kg_m2), sample_count=int(rec.sample_count),
        residual_rms=float(rec.residual_rms_nm), method=rec.method, valid=bool(rec.valid), message=rec.message,
        data_source=rec.data_source, tester_configuration=rec.tester_configuration,
        load_cell_offset=float(rec.load_cell_offset_n), viscous_coefficient=float(rec.viscous_coefficient_nm_s_rad),
        load_cell_noise=float(rec.load_cell_sigma_n), drive_free_acceleration=float(rec.drive_free_accel_rad_s2),
        drive_acceleration_slope=float(rec.drive_free_accel_slope_1_s),
        drive_acceleration_slope_stddev=float(rec.drive_free_accel_slope_stddev_1_s),
        drive_no_load_speed=float(rec.drive_no_load_speed_rad_s),
        drive_line_min_speed=float(rec.drive_line_min_speed_rad_s), drive_inertia=float(rec.drive_inertia_kg_m2),
        drive_inertia_stddev=float(rec.drive_inertia_stddev_kg_m2), drive_inertia_source=rec.drive_inertia_source)


def calibration_from_msg(msg: Any) -> CalibrationRecord:
    def fl(v: Any) -> float:
        x = float(v)
        return x if math.isfinite(x) else math.nan

    return CalibrationRecord(
        inertia_jc_kg_m2=fl(msg.inertia_jc), inertia_jc_stddev_kg_m2=fl(msg.inertia_jc_stddev),
        sample_count=int(msg.sample_count), residual_rms_nm=fl(msg.residual_rms), method=str(msg.method),
        valid=bool(msg.valid), message=str(msg.message), stamp_ns=stamp_ns(msg.stamp),
        data_source=str(msg.data_source), tester_configuration=str(msg.tester_configuration),
        load_cell_offset_n=fl(msg.load_cell_offset), viscous_coefficient_nm_s_rad=fl(msg.viscous_coefficient),
        load_cell_sigma_n=fl(msg.load_cell_noise), drive_free_accel_rad_s2=fl(msg.drive_free_acceleration),
        drive_free_accel_slope_1_s=fl(msg.drive_acceleration_slope),
        drive_free_accel_slope_stddev_1_s=fl(msg.drive_acceleration_slope_stddev),
        drive_no_load_speed_rad_s=fl(msg.drive_no_load_speed), drive_line_min_speed_rad_s=fl(msg.drive_line_min_speed),
        drive_inertia_kg_m2=fl(msg.drive_inertia), drive_inertia_stddev_kg_m2=fl(msg.drive_inertia_stddev),
        drive_inertia_source=str(msg.drive_inertia_source))
