"""rclpy messages <-> driver-core events and actions (duck-typed on the field names; the sensor
messages through the shared ``rbt_tools.sensor_blocks``, stamps through ``rbt_tools.stamps``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rbt_common.blocks import IDLER, ROLLER
from rbt_tools.sensor_blocks import force_block, presence_sample, speed_block
from rbt_tools.stamps import set_stamp, stamp_ns

from rbt_driver.core.types import (
    CalibrationObs,
    EstimateObs,
    MotorFeedbackObs,
    SensorObs,
    StateAction,
    Stream,
    TestResult,
)

__all__ = ["calibration_obs", "estimate_obs", "fill_result", "fill_state", "motor_feedback_obs", "result_dict",
           "sensor_obs", "set_stamp"]

#: the shared block conversion of each sensor stream
_TO_BLOCK: dict[Stream, Any] = {
    Stream.ROLLER: lambda m: speed_block(m, ROLLER),
    Stream.IDLER: lambda m: speed_block(m, IDLER),
    Stream.LOAD_CELL: force_block,
    Stream.PRESENCE: presence_sample,
}


def _f64(seq: Any) -> np.ndarray:
    """A float64 view of an rclpy float64[] field (array.array('d')) or any sequence."""
    try:
        return np.frombuffer(seq, dtype=np.float64)
    except (TypeError, ValueError):
        return np.asarray(seq, dtype=np.float64)


def sensor_obs(msg: Any, stream: Stream, t_ns: int) -> SensorObs:
    """A sensor message of ``stream`` received at t_ns (raises BlockError when malformed)."""
    return SensorObs(t_ns, _TO_BLOCK[stream](msg))


def estimate_obs(msg: Any, t_ns: int) -> EstimateObs:
    slip = _f64(msg.slip)
    n = slip.shape[0]

    def col(name: str) -> np.ndarray:
        a = _f64(getattr(msg, name, ()))
        return a if a.shape[0] == n else np.full(n, math.nan)

    omega = _f64(getattr(msg, "roller_angular_velocity", ()))
    status = np.asarray(getattr(msg, "sample_status", ()), dtype=np.uint32)
    return EstimateObs(
        t_ns=t_ns, stamp_ns=stamp_ns(msg.header.stamp), sample_period_s=float(msg.sample_period), slip=slip,
        brake_force_n=col("brake_force"), brake_force_corrected_n=col("brake_force_corrected"), mu=col("mu"),
        mu_corrected=col("mu_corrected"), mu_tire=col("mu_tire"),
        roller_omega_rad_s=omega if omega.shape[0] == n else np.zeros(0),
        sample_status=status if status.shape[0] == n else np.zeros(0, dtype=np.uint32),
        status=int(getattr(msg, "status", 0)))


def motor_feedback_obs(msg: Any, own_session: str, own_last_command: int, t_ns: int) -> MotorFeedbackObs:
    """``motor/status`` (MotorStatus); ``own_last_command``: the sequence of our last motor/command."""
    session = str(msg.session)
    ours = session == own_session
    reason = str(msg.reason) + (f"; last refused: {msg.last_refused}" if msg.last_refused else "")
    return MotorFeedbackObs(t_ns, bool(msg.on), ours, session, int(msg.refused), reason,
                            ours and int(msg.command_sequence) >= own_last_command)


def calibration_obs(msg: Any, t_ns: int) -> CalibrationObs:
    return CalibrationObs(t_ns, bool(msg.valid), float(msg.inertia_jc), str(msg.message))


def fill_state(msg: Any, a: StateAction, t_ns: int) -> Any:
    set_stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = ""
    msg.state = int(a.state)
    msg.wheel_present = bool(a.wheel_present)
    msg.motor_on = bool(a.motor_on)
    msg.test_id = a.test_id
    msg.reason = a.reason
    if hasattr(msg, "alarms"):  # added to CellState after contract v1 (docs/interfaces.md)
        msg.alarms = list(a.alarms)
    if hasattr(msg, "vehicle_id"):  # added with StartTest's vehicle_id / tire_id
        msg.vehicle_id, msg.tire_id = a.vehicle_id, a.tire_id
    return msg


def fill_result(msg: Any, r: TestResult) -> Any:
    set_stamp(msg.header.stamp, r.end_ns)
    msg.test_id = r.test_id
    msg.peak_brake_force = r.peak_brake_force_n
    msg.peak_brake_force_corrected = r.peak_brake_force_corrected_n
    msg.peak_efficiency = r.peak_efficiency
    msg.peak_efficiency_corrected = r.peak_efficiency_corrected
    msg.slip_at_peak = r.slip_at_peak
    msg.cutoff_reason = r.cutoff_reason
    msg.duration = r.duration_s
    extra = {"mode": int(r.mode), "peak_mu_tire": r.peak_mu_tire, "max_slip": r.max_slip,
             "min_roller_surface_speed": r.min_roller_surface_speed_m_s,
             "retainer_warning": r.retainer_warning, "sample_count": r.samples, "vehicle_id": r.vehicle_id,
             "tire_id": r.tire_id}
    for name, value in extra.items():
        if hasattr(msg, name):  # fields added to TestResult after contract v1 (docs/interfaces.md)
            setattr(msg, name, value)
    return msg


def result_dict(r: TestResult) -> dict[str, Any]:
    """JSON-friendly record of a result (NaN -> None)."""

    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and not math.isfinite(v) else v

    return {
        "test_id": r.test_id, "mode": r.mode.name.lower(), "start_ns": r.start_ns, "end_ns": r.end_ns,
        "duration_s": r.duration_s, "peak_brake_force_n": clean(r.peak_brake_force_n),
        "peak_brake_force_corrected_n": clean(r.peak_brake_force_corrected_n),
        "peak_efficiency": clean(r.peak_efficiency), "peak_efficiency_corrected": clean(r.peak_efficiency_corrected),
        "slip_at_peak": clean(r.slip_at_peak), "peak_mu_tire": clean(r.peak_mu_tire), "max_slip": clean(r.max_slip),
        "min_roller_surface_speed_m_s": clean(r.min_roller_surface_speed_m_s), "cutoff_reason": r.cutoff_reason,
        "retainer_warning": r.retainer_warning, "sample_count": r.samples,
        "vehicle_id": r.vehicle_id, "tire_id": r.tire_id,
    }
