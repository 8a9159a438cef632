"""``sim_plant``: the live plant node (thin: parameters, timer, publishing; maths in core/).

Publishes (relative names) ``sensors/roller_speed``, ``sensors/idler_speed`` (SpeedSamples),
``sensors/load_cell`` (ForceSamples), ``sensors/wheel_present`` (PresenceSwitch) and ``sim/truth``
(PlantTruth), reliable + transient local, keep last 100. Subscribes ``motor/command``
(MotorCommand, reliable, transient local, depth 20), ``motor/heartbeat`` (MotorCommand) and
``emergency_stop`` (std_msgs/Bool); publishes ``motor/status`` (MotorStatus: the simulated motor
on or off, the session holding it and its last accepted command, why, the refusals) on every
change and every 0.1 s.

Motor authority (rbt_common.motor_auth, docs/driver.md): until a controller session claims the
motor, the scenario's motor timeline applies (``motor_enabled_at_start``, scripted events). From
the first accepted command on the motor runs only while that session commands "on", its
heartbeat is younger than ``motor_heartbeat_timeout_s`` and the e-stop is released; commands
without the session key (``motor_key_file``), replays and other sessions are refused and logged.

Services:

* ``sim/set_wheel_present`` (std_srvs/SetBool): put the wheel on the rollers or take it off;
* ``sim/start_brake`` (std_srvs/Trigger): apply the selected brake profile from the next sample on
  (profile time 0 there; an applied profile restarts);
* ``sim/release_brake`` (std_srvs/Trigger): brake torque 0 from the next sample on; the profile
  stays selected for the next ``sim/start_brake``;
* ``sim/inject_fault`` (rbt_msgs/srv/InjectFault): make ``sensors/<sensor>`` dead, frozen or
  saturated from the next block on (core/faults.py; truth is never affected).

The brake replies name the first sample concerned ("... from sample N ..."), so that a client can
find the change in ``sim/truth`` (``first_index``).

Parameters:

* ``cell.<key>`` (read-only, every key of :class:`rbt_common.cell.CellConfig` required): the cell
  configuration, from the cell file the other nodes read too (``--params-file <cell file>``);
* ``plant_file`` (read-only, required): the plant-model file (``config/plant/*.yaml``);
* ``scenario`` (default ``paper_100``), ``seed`` (0), ``real_time_factor`` (1.0; > 1 runs faster
  than real time and publishes ``/clock``), ``duration_s`` (0: run until stopped, overriding the
  scenario's end; < 0: the scenario's duration), ``motor_enabled_at_start`` (true),
  ``use_scenario_brake`` (true: the scenario's brake start applies; false: the brake waits for
  ``sim/start_brake``);
* ``motor_key_file`` (read-only, '' = open: unauthenticated, development only): the cell's session
  key (scripts/launch_cell.sh writes a fresh one per launch); ``motor_heartbeat_timeout_s`` (0.5);
* ``brake_scenario`` (settable at run time; default '' = the scenario's own profile): the
  scenario (name or path) whose brake profile ``sim/start_brake`` applies. Setting it at run time
  releases the brake (a profile change mid-test would jump the torque); an unknown scenario is
  refused and changes nothing. At start it replaces the scenario's profile, keeping its start.

Bad parameters (a missing cell key, a bad plant file) end the process with exit code 2 and a
message naming the key (rbt_tools.node_runner).

Timing: a wall timer at the block rate; on each tick the number of blocks due is computed from a
monotonic clock (no drift; late ticks catch up). Stamps: real time mode uses the ROS clock at
start as the epoch; faster than real time uses sim time from 0 (also published on /clock).
The block timing jitter (tick lateness against the ideal block instants) is printed as p50/p99
at exit and available from :meth:`SimPlantNode.timing_stats`.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
from rbt_common.cell import SECTION as CELL_SECTION
from rbt_common.cell import CellConfig, cell_from_tree
from rbt_common.errors import ConfigError
from rbt_common.fields import FieldSpec
from rbt_common.motor_auth import Kind, MotorGate, SignedCommand, read_key
from rbt_common.stamps import s_to_ns
from rbt_tools.node_runner import run_node
from rbt_tools.params import descriptor
from rbt_tools.stamps import set_stamp
from rcl_interfaces.msg import (
    FloatingPointRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from rbt_msgs.msg import MotorCommand, MotorStatus
from rbt_msgs.srv import InjectFault
from rbt_sim_plant.core.errors import FaultError, PlantError, ScenarioError
from rbt_sim_plant.core.faults import SensorFaults
from rbt_sim_plant.core.params import load_plant
from rbt_sim_plant.core.scenario import BrakeProfile, load_scenario
from rbt_sim_plant.core.simulator import PlantSimulator
from rbt_sim_plant.ros.convert import MSG_CLASSES, to_msg
from rbt_sim_plant.topics import MOTOR_COMMAND, SENSOR_QOS_DEPTH, SwitchState, block_messages

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SENSOR_QOS_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: at most this many blocks are computed in one tick when catching up (keeps callbacks short)
MAX_CATCH_UP_BLOCKS = 50
BRAKE_SCENARIO = "brake_scenario"
#: motor/status is re-published this often besides on every change [s]
MOTOR_STATUS_PERIOD_S = 0.1
#: motor/command subscription: every message is judged (a depth of 1 would let a later command of
#: another publisher replace an earlier one before the callback takes it)
COMMAND_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
HEARTBEAT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
ESTOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def signed(msg: Any, kind: Kind) -> SignedCommand:
    """The authority fields of a MotorCommand message (absent fields: unsigned, no session)."""
    return SignedCommand(kind, str(getattr(msg, "session", "")), int(getattr(msg, "sequence", 0)),
                         bool(msg.enable), str(getattr(msg, "auth", "")))


def _cell_descriptor(s: FieldSpec) -> ParameterDescriptor:
    return descriptor(s, read_only=True, note="(cell configuration)")


def declare_cell(node: Node) -> CellConfig:
    """Declare ``cell.<key>`` for every CellConfig field (typed, read-only, no default) and read them.

    A missing key is refused by name (the cell file must give every key); types and ranges are
    checked by rclpy against the descriptors and again by CellConfig.
    """
    values: dict[str, Any] = {}
    missing: list[str] = []
    for f in fields(CellConfig):
        s = f.metadata["spec"]
        name = f"{CELL_SECTION}.{f.name}"
        p = node.declare_parameter(name, Parameter.Type.INTEGER if s.integer else Parameter.Type.DOUBLE,
                                   _cell_descriptor(s))
        if p.type_ == Parameter.Type.NOT_SET:
            missing.append(name)
        else:
            values[f.name] = p.value
    if missing:
        raise ConfigError("cell configuration incomplete: missing " + ", ".join(missing)
                          + " (give the cell file: --ros-args --params-file <cell file>)")
    return cell_from_tree({CELL_SECTION: values})


class SimPlantNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("sim_plant", **kwargs)
        d = self.declare_parameter
        cell = declare_cell(self)
        d("plant_file", "", ParameterDescriptor(description="plant-model file (section plant:)", read_only=True))
        d("scenario", "paper_100", ParameterDescriptor(description="scenario name or path", read_only=True))
        d("seed", 0, ParameterDescriptor(description="sensor noise seed", read_only=True))
        d("real_time_factor", 1.0, ParameterDescriptor(
            description="1.0 real time; > 1 faster, publishing /clock", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=1000.0)]))
        d("duration_s", -1.0, ParameterDescriptor(
            description="[s] 0: run until stopped; < 0: the scenario's duration", read_only=True))
        d("motor_enabled_at_start", True, ParameterDescriptor(description="motor on before any command"))
        d("use_scenario_brake", True, ParameterDescriptor(description="scenario's brake start applies"))
        d("motor_key_file", "", ParameterDescriptor(
            description="the cell's motor session key file ('' = unauthenticated, development only)",
            read_only=True))
        d("motor_heartbeat_timeout_s", 0.5, ParameterDescriptor(
            description="[s] the motor stops when the controller's heartbeat is older than this", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=60.0)]))
        d(BRAKE_SCENARIO, "", ParameterDescriptor(
            description="scenario whose brake profile sim/start_brake applies ('' = the node's scenario); "
                        "setting it releases the brake"))
        g = self.get_parameter
        plant_file = str(g("plant_file").value)
        if not plant_file:
            raise ConfigError("plant_file: required (a plant-model file, e.g. rbt_sim_plant "
                              "config/plant/paper_plant.yaml)")
        self._params = load_plant(cell, Path(plant_file))
        sc = load_scenario(g("scenario").value)
        self._own_brake = (sc.name, sc.brake)
        dur = float(g("duration_s").value)
        if dur >= 0.0:
            sc = dataclasses.replace(sc, duration_s=dur)
        sc = dataclasses.replace(sc, motor_enabled_at_start=bool(g("motor_enabled_at_start").value))
        if not g("use_scenario_brake").value:
            sc = dataclasses.replace(sc, brake_start_s=None)
        self._brake_name, profile = self._profile_of(str(g(BRAKE_SCENARIO).value))
        sc = dataclasses.replace(sc, brake=profile)
        self._pending_brake: tuple[str, BrakeProfile] | None = None
        self._sim = PlantSimulator(self._params, sc, int(g("seed").value))
        key_file = str(g("motor_key_file").value)
        self._gate = MotorGate(read_key(key_file) if key_file else None, float(g("motor_heartbeat_timeout_s").value))
        self._controlled = False  # a controller session holds the motor (the scenario's timeline no longer applies)
        self._motor_reason = "the scenario's motor timeline (no controller session yet)"
        self.add_on_set_parameters_callback(self._check_params)
        self.add_post_set_parameters_callback(self._apply_params)
        self._rtf = float(g("real_time_factor").value)
        self._pubs = {t: self.create_publisher(cls, t, SENSOR_QOS) for t, cls in MSG_CLASSES.items()}
        self._clock_pub = self.create_publisher(Clock, "/clock", 10) if self._rtf != 1.0 else None
        self.create_subscription(MotorCommand, MOTOR_COMMAND, lambda m: self._on_motor(m, Kind.COMMAND),
                                 COMMAND_SUB_QOS)
        self.create_subscription(MotorCommand, "motor/heartbeat", lambda m: self._on_motor(m, Kind.HEARTBEAT),
                                 HEARTBEAT_QOS)
        self.create_subscription(Bool, "emergency_stop", self._on_estop, ESTOP_QOS)
        self._status_pub = self.create_publisher(MotorStatus, "motor/status", COMMAND_QOS)
        self._status_last: tuple[Any, ...] | None = None
        self._status_wall = 0.0
        self.create_service(SetBool, "sim/set_wheel_present", self._on_wheel)
        self.create_service(Trigger, "sim/start_brake", self._on_start_brake)
        self.create_service(Trigger, "sim/release_brake", self._on_release_brake)
        self.create_service(InjectFault, "sim/inject_fault", self._on_fault)
        c = self._params.cell
        self._faults = SensorFaults((c.load_cell_range_min_n, c.load_cell_range_max_n))
        self._block_s = c.block_size * c.sample_period_s
        self._switch = SwitchState(period_ns=s_to_ns(self._params.sensors.wheel_switch.publish_period_s))
        self._offset_ns = self.get_clock().now().nanoseconds if self._rtf == 1.0 else 0
        self._t0 = time.monotonic()
        self._blocks = 0
        self._lateness_s: list[float] = []
        self._finished = False
        self._timer = self.create_timer(self._block_s / self._rtf, self._on_tick)
        if self._gate.authenticated:
            self.get_logger().info(f"motor: obeys the controller session signed with {key_file} only")
        else:
            self.get_logger().warning("motor: no motor_key_file, commands are not authenticated (development "
                                      "only: a tool that copies the session id can switch the motor)")
        self.get_logger().info(
            f"sim_plant: scenario {sc.name!r}, brake profile of {self._brake_name!r} ({profile.kind}), "
            f"{c.sample_rate_hz:g} Hz in blocks of {c.block_size}, real_time_factor {self._rtf:g}; "
            f"plant {plant_file}")

    # --------------------------------------------------------------- brake profile selection
    def _profile_of(self, name: str) -> tuple[str, BrakeProfile]:
        """(scenario name, brake profile) of ``name``; '' is the node's own scenario."""
        if not name:
            return self._own_brake
        sc = load_scenario(name)
        return sc.name, sc.brake

    def _check_params(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name != BRAKE_SCENARIO:
                continue
            if p.type_ != Parameter.Type.STRING:
                return SetParametersResult(successful=False, reason=f"{BRAKE_SCENARIO} must be a string")
            try:
                self._pending_brake = self._profile_of(str(p.value))
            except ScenarioError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_params(self, params: list[Parameter]) -> None:
        if self._pending_brake is None or not any(p.name == BRAKE_SCENARIO for p in params):
            return
        self._brake_name, profile = self._pending_brake
        self._pending_brake = None
        self._sim.set_brake_profile(profile)
        self.get_logger().info(f"brake profile of {self._brake_name!r} ({profile.kind}) selected; brake released "
                               f"from sample {self._sim.sample_index}")

    # --------------------------------------------------------------- callbacks
    def _on_motor(self, msg: MotorCommand, kind: Kind) -> None:
        ok, why = self._gate.offer(signed(msg, kind), time.monotonic_ns())
        if not ok:
            self.get_logger().warning(f"motor/{kind.value}: {why} ({msg.reason})")
        elif not self._controlled:
            self._controlled = True
            self._sim.take_motor_control()
            self.get_logger().info(f"motor: controller session {self._gate.state.session[:8]} holds the motor")
        elif kind is Kind.COMMAND:
            self.get_logger().info(f"motor command {'on' if msg.enable else 'off'} ({msg.reason})")
        self._apply_motor()

    def _on_estop(self, msg: Bool) -> None:
        self._gate.set_estop(bool(msg.data))
        self.get_logger().info(f"e-stop {'pressed' if msg.data else 'released'}")
        self._apply_motor()

    def _apply_motor(self) -> None:
        """Switch the simulated motor as the authority says (from the next sample on) and report it."""
        if self._controlled:
            on, why = self._gate.motor_on(time.monotonic_ns())
            if on != self._sim.motor_enabled:
                self.get_logger().info(f"motor {'on' if on else 'off'}: {why}")
            self._sim.set_motor_enabled(on)
            self._motor_reason = why
        elif self._gate.state.estop and self._sim.motor_enabled:
            self._sim.set_motor_enabled(False)  # the e-stop also stops the scripted timeline's motor
            self._motor_reason = "e-stop pressed"
        self._publish_status()

    def _publish_status(self, force: bool = False) -> None:
        st = self._gate.state
        key = (self._sim.motor_enabled, st.session, st.command_seq, self._motor_reason, st.refused)
        now = time.monotonic()
        if not force and key == self._status_last:
            return
        self._status_last, self._status_wall = key, now
        m = MotorStatus()
        set_stamp(m.header.stamp, self.get_clock().now().nanoseconds)
        m.on, m.commanded = self._sim.motor_enabled, st.enable
        m.session, m.command_sequence = st.session, st.command_seq
        m.refused, m.reason, m.last_refused = st.refused, self._motor_reason, st.last_refusal
        self._status_pub.publish(m)

    def _on_wheel(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        self._sim.set_wheel_present(bool(req.data))
        res.success, res.message = True, f"wheel {'on' if req.data else 'off'} the rollers"
        return res

    def _on_start_brake(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        k = self._sim.sample_index
        self._sim.start_brake()
        res.success = True
        res.message = (f"brake profile of {self._brake_name!r} ({self._sim.brake_profile.kind}) applied from "
                       f"sample {k} (t = {self._sim.time_s:.3f} s)")
        self.get_logger().info(res.message)
        return res

    def _on_release_brake(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        self._sim.release_brake()
        res.success = True
        res.message = f"brake released from sample {self._sim.sample_index} (t = {self._sim.time_s:.3f} s)"
        self.get_logger().info(res.message)
        return res

    def _on_fault(self, req: InjectFault.Request, res: InjectFault.Response) -> InjectFault.Response:
        try:
            self._faults.set(req.sensor, int(req.mode))
        except FaultError as exc:
            res.success, res.message = False, f"fault not set: {exc}"
            self.get_logger().warning(res.message)
            return res
        active = ", ".join(f"{k}={m.name}" for k, m in self._faults.active().items()) or "none"
        res.success = True
        res.message = f"from sample {self._sim.sample_index} on; active faults: {active}"
        self.get_logger().info(f"inject_fault {req.sensor} mode {int(req.mode)}: {res.message}")
        return res

    def _on_tick(self) -> None:
        if self._finished:
            return
        self._apply_motor()  # the heartbeat timeout, from the next block on
        if time.monotonic() - self._status_wall >= MOTOR_STATUS_PERIOD_S:
            self._publish_status(force=True)
        now = time.monotonic()
        due = int((now - self._t0) * self._rtf / self._block_s) + 1 - self._blocks
        for _ in range(min(due, MAX_CATCH_UP_BLOCKS)):
            ideal = self._t0 + self._blocks * self._block_s / self._rtf
            self._lateness_s.append(time.monotonic() - ideal)
            if self._sim.done:
                self._finished = True
                self.get_logger().info("scenario finished")
                return
            block = self._faults.apply(self._sim.advance_block())
            self._blocks += 1
            for topic, _ns, fields_ in block_messages(block, self._params, self._offset_ns, self._switch):
                if topic.startswith("sensors/") and self._faults.dead(topic.removeprefix("sensors/")):
                    continue
                self._pubs[topic].publish(to_msg(topic, fields_))
            if self._clock_pub is not None:
                clk = Clock()
                set_stamp(clk.clock, s_to_ns(self._sim.time_s))
                self._clock_pub.publish(clk)

    def timing_stats(self) -> dict[str, float]:
        """Block timing jitter: lateness of block computation against the ideal instants [s]."""
        if not self._lateness_s:
            return {"blocks": 0.0, "p50_s": float("nan"), "p99_s": float("nan"), "max_s": float("nan")}
        a = np.asarray(self._lateness_s)
        return {"blocks": float(a.size), "p50_s": float(np.percentile(a, 50)),
                "p99_s": float(np.percentile(a, 99)), "max_s": float(a.max())}


def _print_timing(node: SimPlantNode) -> None:
    st = node.timing_stats()
    # stderr, not the logger: after an external shutdown the context (and rosout) is gone
    print(f"[sim_plant] block timing: {st['blocks']:.0f} blocks, lateness p50 {st['p50_s'] * 1e3:.3f} ms, "
          f"p99 {st['p99_s'] * 1e3:.3f} ms, max {st['max_s'] * 1e3:.1f} ms", file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    return run_node("sim_plant", SimPlantNode, args=args, on_exit=_print_timing,
                    config_errors=(ConfigError, PlantError))


if __name__ == "__main__":
    raise SystemExit(main())
