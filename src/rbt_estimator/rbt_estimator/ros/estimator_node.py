"""Live estimator node: sensor blocks in, `estimate` blocks and `calibration` out.

Topics (relative to the node namespace, default /rbt):
  subscribes  sensors/roller_speed, sensors/idler_speed (SpeedSamples), sensors/load_cell
              (ForceSamples), sensors/wheel_present (PresenceSwitch), cell/state (CellState),
              motor/command (MotorCommand: motor on/off events, a known input of the filter;
              once motor/status names the session holding the motor, only that session's)
  publishes   estimate (BrakeEstimate, reliable keep_last 100),
              calibration (InertiaCalibration, reliable transient_local depth 1): every
              calibration result, valid or not (an invalid one says why in `message`; the
              estimates keep the last valid Jc)
Service     estimator/calibrate (rbt_msgs/srv/Calibrate): identify Jc on the buffered no-wheel data
            (the last `duration` seconds, 0 = the whole buffer); a driver-signalled calibration run
            (cell/state CALIBRATING) is identified on the data stamped in the CALIBRATING interval
            (state stamps +- RUN_MARGIN_S) once the estimates cover it after the state left it.
Parameters  cell.<key> for every key of the cell configuration (rbt_common.cell.CellConfig; read-only,
            required: pass the cell file with --params-file), estimator.<field> for the tuning
            (EstimatorTuning: units and ranges in the descriptors), calibration_file (JSON record,
            loaded at start, written after each valid calibration and drive identification),
            calibration_buffer_s. Nothing of the plant (inertias, motor law, noise) is a parameter:
            the calibration run identifies Jc, the load-cell noise and the drive's free acceleration,
            the braking data of each test (TESTING interval) the drive inertia (docs/estimator.md).
All arithmetic is in the core (`rbt_estimator.core`); callbacks convert, step, publish.
"""

from __future__ import annotations

import array
import math
import time
from collections import deque
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from rbt_common.cell import CellConfig, cell_from_tree
from rbt_common.errors import BlockError
from rbt_common.errors import ConfigError as CellConfigError
from rbt_common.fields import FieldSpec
from rbt_tools.node_runner import run_node
from rbt_tools.params import descriptor
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from rbt_estimator.core.calibration import calibrate_run, identify_drive, needs_redesign, with_calibration
from rbt_estimator.core.config import EstimatorConfig, EstimatorTuning, config_from_cell
from rbt_estimator.core.errors import ConfigError, EstimatorError
from rbt_estimator.core.estimator import Estimator, blocks_in_interval
from rbt_estimator.core.store import load_calibration, save_calibration
from rbt_estimator.core.types import IDLER, ROLLER, CalibrationRecord, EstimateBlock
from rbt_estimator.ros import convert

CALIBRATING = 4  # rbt_msgs/msg/CellState.CALIBRATING
# A driver-signalled calibration run is the data stamped in [CALIBRATING stamp - margin, stamp of
# the transition out of CALIBRATING + margin]: the motor switch-on the fit aligns its windows to
# comes with the state (the fit needs >= 5 rest samples before it: 0.1 s = 100 at 1 kHz) and the
# spin-down just after the run still obeys Jc*alpha = L*F_l. The run is identified as soon as the
# estimates have reached its end + margin (sensor data may lag the state message under load), at
# the latest RUN_WAIT_S (wall clock) after the transition, with the data there is.
RUN_MARGIN_S = 0.1
RUN_WAIT_S = 2.0
LOG_THROTTLE_S = 5.0

TESTING = 5  # rbt_msgs/msg/CellState.TESTING
#: input blocks of one test kept for the drive identification (at 1 kHz, 10-sample blocks)
TEST_INPUT_LIMIT_S = 60.0


def _float_array(a: np.ndarray) -> array.array:
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return out


def _uint_array(a: np.ndarray) -> array.array:
    out = array.array("I")
    out.frombytes(np.ascontiguousarray(a, dtype=np.uint32).tobytes())
    return out


class EstimatorNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("estimator", **kwargs)  # kwargs: rclpy Node options (context, overrides)
        from builtin_interfaces.msg import Time
        from std_msgs.msg import Header

        from rbt_msgs.msg import (
            BrakeEstimate,
            CellState,
            ForceSamples,
            InertiaCalibration,
            MotorCommand,
            MotorStatus,
            PresenceSwitch,
            SpeedSamples,
        )
        from rbt_msgs.srv import Calibrate

        self._classes: dict[str, Any] = {"BrakeEstimate": BrakeEstimate, "InertiaCalibration": InertiaCalibration,
                                         "Header": Header, "Time": Time, "array": _float_array,
                                         "uarray": _uint_array}
        self.config = self._declare_config()
        self._cal_file = str(self.declare_parameter(
            "calibration_file", "", ParameterDescriptor(description="calibration record (JSON); '' = none")).value)
        self._buffer_s = float(self.declare_parameter(
            "calibration_buffer_s", 30.0, ParameterDescriptor(
                description="[s] sensor history kept for a calibration request",
                floating_point_range=[FloatingPointRange(from_value=1.0, to_value=600.0)])).value)
        self.base_config = self.config  # the cell + tuning; self.config adds what calibrations identified
        self._record: CalibrationRecord | None = None  # the valid record in use
        self._pending_config: EstimatorConfig | None = None  # a redesign waiting for the next motor switch-on
        self._motor_on = False  # the last motor command
        self.estimator = Estimator(self.config)
        self._test_inputs: list[Any] | None = None  # input blocks of the open TESTING interval
        self._test_inputs_s = 0.0
        self._history: deque[EstimateBlock] = deque()
        self._run_start_ns: int | None = None  # stamp of the open CALIBRATING interval
        # a closed CALIBRATING interval waiting for its data: (start ns, end ns, wall deadline)
        self._run_pending: tuple[int, int, float] | None = None
        self._last_roller_wall = time.monotonic()
        self._errors = 0
        self._conflicts: dict[str, tuple[int, int]] = {}  # stream -> (foreign blocks, switches) logged
        self._jc_in_use = math.nan  # Jc of the last valid calibration (the estimates use it)

        sensor_qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)
        latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub_est = self.create_publisher(BrakeEstimate, "estimate", sensor_qos)
        self._pub_cal = self.create_publisher(InertiaCalibration, "calibration", latched)
        self.create_subscription(SpeedSamples, "sensors/roller_speed", lambda m: self._on_speed(m, ROLLER), sensor_qos)
        self.create_subscription(SpeedSamples, "sensors/idler_speed", lambda m: self._on_speed(m, IDLER), sensor_qos)
        self.create_subscription(ForceSamples, "sensors/load_cell", self._on_force, sensor_qos)
        self.create_subscription(PresenceSwitch, "sensors/wheel_present", self._on_presence, sensor_qos)
        self.create_subscription(CellState, "cell/state", self._on_state, latched)
        self.create_subscription(MotorCommand, "motor/command", self._on_motor, latched)
        # the executor's feedback names the controller session holding the motor (docs/driver.md):
        # commands of any other session (a foreign tool, a replay) are no motor events
        self._motor_session: str | None = None
        self.create_subscription(MotorStatus, "motor/status", self._on_motor_status, latched)
        self.create_service(Calibrate, "estimator/calibrate", self._on_calibrate)
        self.create_timer(0.5, self._watchdog)
        self._load_calibration()

    # ------------------------------------------------------------------ parameters
    def _declare_config(self) -> EstimatorConfig:
        cell: dict[str, Any] = {}
        for f in fields(CellConfig):
            spec = f.metadata["spec"]
            ptype = Parameter.Type.INTEGER if spec.integer else Parameter.Type.DOUBLE
            desc = self._descriptor(spec)
            desc.read_only = True
            v = self.declare_parameter(f"cell.{f.name}", ptype, desc).value
            if v is not None:
                cell[f.name] = v
        est: dict[str, Any] = {}
        default = EstimatorTuning()
        for f in fields(EstimatorTuning):
            dv = getattr(default, f.name)
            if isinstance(dv, bool):
                est[f.name] = bool(self.declare_parameter(f"estimator.{f.name}", dv).value)
            else:
                est[f.name] = float(self.declare_parameter(f"estimator.{f.name}", float(dv),
                                                           self._descriptor(f.metadata["spec"])).value)
        self.cell = cell_from_tree({"cell": cell})  # ConfigError naming the missing keys
        return config_from_cell(self.cell, EstimatorTuning(**est))

    @staticmethod
    def _descriptor(spec: FieldSpec) -> ParameterDescriptor:
        return descriptor(spec)

    # ------------------------------------------------------------------ callbacks
    def _feed(self, block: Any) -> None:
        if self._test_inputs is not None and self._test_inputs_s < TEST_INPUT_LIMIT_S:
            self._test_inputs.append(block)
            if getattr(block, "sensor", None) == ROLLER:
                self._test_inputs_s += len(block) * block.sample_period_s
        try:
            for est in self.estimator.step(block):
                self._pub_est.publish(convert.estimate_msg(est, self._classes))
                self._remember(est)
        except EstimatorError as exc:
            self._errors += 1
            self.get_logger().warn(f"sensor block rejected: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
        self._log_conflicts()

    def _log_conflicts(self) -> None:
        """Log blocks the streams' integrity guards dropped (a second publisher, an index/time jump)."""
        st = self.estimator.state
        for name, stream in (("roller_speed", st.roller), ("idler_speed", st.idler), ("load_cell", st.force)):
            g = stream.guard
            seen = self._conflicts.get(name, (0, 0))
            self._conflicts[name] = (g.foreign_blocks, g.switches)  # (a new Estimator starts from 0)
            if g.foreign_blocks > seen[0] or g.switches > seen[1]:
                self.get_logger().warn(f"sensors/{name}: {g.foreign_blocks} block(s) foreign to the stream dropped, "
                                       f"{g.switches} re-base(s); last: {g.last_reason}",
                                       throttle_duration_sec=LOG_THROTTLE_S)

    def _on_speed(self, msg: Any, sensor: str) -> None:
        if sensor == ROLLER:
            self._last_roller_wall = time.monotonic()
        try:
            block = convert.speed_block(msg, sensor)
        except BlockError as exc:
            self.get_logger().warn(f"{sensor} message rejected: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
            return
        self._feed(block)

    def _on_force(self, msg: Any) -> None:
        try:
            block = convert.force_block(msg)
        except BlockError as exc:
            self.get_logger().warn(f"load-cell message rejected: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
            return
        self._feed(block)

    def _on_presence(self, msg: Any) -> None:
        self._feed(convert.presence_sample(msg))

    def _on_motor(self, msg: Any) -> None:
        session = str(getattr(msg, "session", ""))
        if self._motor_session is not None and session != self._motor_session:
            self.get_logger().warn(f"motor/command of session {session[:8] or '-'} ignored: the motor is held by "
                                   f"session {self._motor_session[:8]}", throttle_duration_sec=LOG_THROTTLE_S)
            return
        event = convert.motor_event(msg)
        if event.enabled and self._pending_config is not None:
            # a redesigned filter takes over at a motor switch-on (the rollers at rest): never mid-test
            self.config, self._pending_config = self._pending_config, None
            self.estimator = Estimator(self.config, self._jc_in_use)
            self.get_logger().info(f"filter redesigned for the identified drive (J_d = "
                                   f"{self.config.drive_inertia_kg_m2:.4g} kg m^2)")
        self._motor_on = bool(event.enabled)
        self._feed(event)

    def _on_motor_status(self, msg: Any) -> None:
        self._motor_session = str(getattr(msg, "session", "")) or None

    def _remember(self, est: EstimateBlock) -> None:
        self._history.append(est)
        limit_ns = est.stamp_ns - round(self._buffer_s * 1e9)
        margin_ns = round(RUN_MARGIN_S * 1e9)
        for start in (self._run_start_ns, self._run_pending[0] if self._run_pending else None):
            if start is not None:  # keep a run's data, however long it is
                limit_ns = min(limit_ns, start - margin_ns)
        while self._history and self._history[0].stamp_ns < limit_ns:
            self._history.popleft()
        self._finish_run()

    def _latest_ns(self) -> int | None:
        """Stamp of the newest estimated sample."""
        if not self._history:
            return None
        b = self._history[-1]
        return b.stamp_ns + round((len(b) - 1) * b.sample_period_s * 1e9)

    def _on_state(self, msg: Any) -> None:
        # the interval by the state messages' stamps (the controller's clock = the sensors'); an
        # unstamped message counts from the newest estimated sample
        stamp = convert.stamp_ns(msg.header.stamp) or self._latest_ns() or 0
        if msg.state == TESTING and self._test_inputs is None:
            self._test_inputs, self._test_inputs_s = [], 0.0
        elif msg.state != TESTING and self._test_inputs is not None:
            inputs, self._test_inputs = self._test_inputs, None
            self._identify_drive(inputs)
        if msg.state == CALIBRATING and self._run_start_ns is None:
            self._finish_run(force=True)  # a previous run still waiting for data: identify it now
            self._run_start_ns = stamp
            self.get_logger().info("calibration run started (cell/state CALIBRATING)")
        elif msg.state != CALIBRATING and self._run_start_ns is not None:
            start, self._run_start_ns = self._run_start_ns, None
            self._run_pending = (start, max(start, stamp), time.monotonic() + RUN_WAIT_S)
            self._finish_run()

    def _finish_run(self, force: bool = False) -> None:
        """Identify Jc on a closed CALIBRATING interval once the estimates cover it (or when forced /
        after RUN_WAIT_S)."""
        if self._run_pending is None:
            return
        start, end, deadline = self._run_pending
        margin_ns = round(RUN_MARGIN_S * 1e9)
        latest = self._latest_ns()
        if not (force or (latest is not None and latest >= end + margin_ns) or time.monotonic() >= deadline):
            return
        self._run_pending = None
        blocks = blocks_in_interval(list(self._history), start - margin_ns, end + margin_ns)
        source = "live: driver calibration run"
        if not blocks:
            self._calibrate([], source, f"too_few_samples: no sensor data stamped in the CALIBRATING interval "
                                        f"[{start / 1e9:.3f}, {end / 1e9:.3f}] s (+- {RUN_MARGIN_S} s)")
        else:
            self._calibrate(blocks, source)

    def _on_calibrate(self, request: Any, response: Any) -> Any:
        blocks = list(self._history)
        if request.duration > 0.0 and blocks:
            start = blocks[-1].stamp_ns - round(request.duration * 1e9)
            blocks = [b for b in blocks if b.stamp_ns >= start]
        rec = self._calibrate(blocks, "live: calibrate service")
        response.success = rec.valid
        response.message = rec.message
        response.calibration = convert.calibration_msg(rec, self._classes)
        return response

    def _calibrate(self, blocks: list[EstimateBlock], source: str,
                   empty_reason: str = "too_few_samples: no sensor data buffered") -> CalibrationRecord:
        stamp = self.get_clock().now().nanoseconds
        if not blocks:
            rec = CalibrationRecord.invalid(empty_reason, stamp, source, self.config.digest())
        else:
            rec = calibrate_run(blocks, self.base_config, stamp, source)
        if rec.valid:
            if self._record is not None and math.isfinite(self._record.drive_inertia_kg_m2):
                # the drive inertia of an earlier test stays valid for the same drive
                rec = replace(rec, drive_inertia_kg_m2=self._record.drive_inertia_kg_m2,
                              drive_inertia_stddev_kg_m2=self._record.drive_inertia_stddev_kg_m2,
                              drive_inertia_source=self._record.drive_inertia_source)
            self._apply(rec)
            self._pub_cal.publish(convert.calibration_msg(rec, self._classes))
            self.get_logger().info(rec.message)
            if self._cal_file:
                try:
                    save_calibration(rec, self._cal_file)
                except OSError as exc:
                    self.get_logger().error(f"cannot write {self._cal_file}: {exc}")
        else:
            # every listener learns of the refusal and why (the controller need not time out); the
            # estimates keep the last valid Jc (BrakeEstimate.inertia_jc), the file is not touched
            keep = (f"estimates keep Jc = {self._jc_in_use:.5f} kg m^2 (the last valid calibration)"
                    if math.isfinite(self._jc_in_use) else "no valid calibration: corrected values stay NaN")
            rec = replace(rec, message=f"{rec.message}; {keep}")
            self._pub_cal.publish(convert.calibration_msg(rec, self._classes))
            self.get_logger().warn(f"calibration refused: {rec.message}")
        return rec

    def _apply(self, rec: CalibrationRecord) -> None:
        """Use a valid record: Jc, and a filter redesigned for the identified noise and drive."""
        self._record = rec
        self._jc_in_use = rec.inertia_jc_kg_m2
        config = with_calibration(self.base_config, rec)
        self.estimator.set_inertia(rec.inertia_jc_kg_m2)
        cur = self.config
        if not needs_redesign(cur, config, rec.drive_inertia_stddev_kg_m2):
            self._pending_config = None  # the same model within its uncertainty: keep the running filter
            return
        if self._motor_on:
            self._pending_config = config  # redesigned at the next switch-on (the filter restarts there)
        else:
            self.config, self._pending_config = config, None
            self.estimator = Estimator(config, rec.inertia_jc_kg_m2)

    def _identify_drive(self, inputs: list[Any]) -> None:
        """After a test: the drive inertia from its braking data (kept when not identifiable)."""
        rec = self._record
        if rec is None or not inputs:
            return
        try:
            new = identify_drive(rec, self.base_config, inputs, "live: braking data of a test")
        except EstimatorError as exc:
            self.get_logger().info(f"drive inertia not identified on this test: {exc}")
            return
        new = replace(new, message=f"{rec.message}; drive inertia {new.drive_inertia_kg_m2:.4g} +- "
                      f"{new.drive_inertia_stddev_kg_m2:.2g} kg m^2 from {new.drive_inertia_source}")
        self._apply(new)
        self._pub_cal.publish(convert.calibration_msg(new, self._classes))
        self.get_logger().info(new.message)
        if self._cal_file:
            try:
                save_calibration(new, self._cal_file)
            except OSError as exc:
                self.get_logger().error(f"cannot write {self._cal_file}: {exc}")

    def _load_calibration(self) -> None:
        if not self._cal_file or not Path(self._cal_file).exists():
            self.get_logger().info("no calibration record: corrected values are NaN until a calibration")
            return
        try:
            rec = load_calibration(self._cal_file)
        except EstimatorError as exc:
            self.get_logger().error(f"calibration file ignored: {exc}")
            return
        if rec.tester_configuration != self.config.digest():
            self.get_logger().warn(f"calibration record is for '{rec.tester_configuration}', the tester is "
                                   f"'{self.config.digest()}': using it anyway, recalibrate")
        if rec.valid and math.isfinite(rec.inertia_jc_kg_m2):
            self._apply(rec)
            self._pub_cal.publish(convert.calibration_msg(rec, self._classes))
            self.get_logger().info(f"loaded {self._cal_file}: {rec.message}")

    def _watchdog(self) -> None:
        self._finish_run()  # a run whose data never arrived: identify after RUN_WAIT_S
        silent = time.monotonic() - self._last_roller_wall
        if silent > max(1.0, self.config.sensor_timeout_s):
            self.get_logger().warn(f"no roller encoder data for {silent:.1f} s: no estimates",
                                   throttle_duration_sec=LOG_THROTTLE_S)


def main(args: list[str] | None = None) -> int:
    # exit 2 on a missing or invalid cell key / tuning parameter (the message names it)
    return run_node("estimator", EstimatorNode, args=args, config_errors=(CellConfigError, ConfigError))


if __name__ == "__main__":
    raise SystemExit(main())
