"""``sim_plant``: the live plant node (thin: parameters, timer, publishing; maths in core/).

Publishes (relative names) ``sensors/roller_speed``, ``sensors/idler_speed`` (SpeedSamples),
``sensors/load_cell`` (ForceSamples), ``sensors/wheel_present`` (PresenceSwitch) and ``sim/truth``
(PlantTruth), reliable + transient local, keep last 100. Subscribes ``motor/command``
(MotorCommand, reliable, transient local, depth 1). Services ``sim/set_wheel_present``
(std_srvs/SetBool), ``sim/start_brake`` (std_srvs/Trigger: start the scenario's brake profile
now, time-shifted) and ``sim/inject_fault`` (rbt_msgs/srv/InjectFault: make ``sensors/<sensor>``
dead, frozen or saturated from the next block on; see core/faults.py; truth is never affected).

Parameters: ``params_file`` (default: the shipped paper_table1.yaml), ``scenario``
(default ``paper_100``), ``seed`` (0), ``real_time_factor`` (1.0; > 1 runs faster than real time
and publishes ``/clock``), ``duration_s`` (0: run until stopped, overriding the scenario's end;
< 0: the scenario's duration), ``motor_enabled_at_start`` (true), ``use_scenario_brake`` (true:
the scenario's brake start applies; false: the brake waits for ``sim/start_brake``).

Timing: a wall timer at the block rate; on each tick the number of blocks due is computed from a
monotonic clock (no drift; late ticks catch up). Stamps: real time mode uses the ROS clock at
start as the epoch; faster than real time uses sim time from 0 (also published on /clock).
The block timing jitter (tick lateness against the ideal block instants) is logged as p50/p99
at shutdown and available from :meth:`SimPlantNode.timing_stats`.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from rbt_msgs.msg import MotorCommand
from rbt_msgs.srv import InjectFault
from rbt_sim_plant.core.errors import FaultError
from rbt_sim_plant.core.faults import SensorFaults
from rbt_sim_plant.core.params import load_params
from rbt_sim_plant.core.scenario import load_scenario
from rbt_sim_plant.core.simulator import PlantSimulator
from rbt_sim_plant.offline.simulate_cli import default_params_file
from rbt_sim_plant.ros.convert import MSG_CLASSES, to_msg
from rbt_sim_plant.topics import MOTOR_COMMAND, SENSOR_QOS_DEPTH, SwitchState, block_messages

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SENSOR_QOS_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: at most this many blocks are computed in one tick when catching up (keeps callbacks short)
MAX_CATCH_UP_BLOCKS = 50


class SimPlantNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("sim_plant", **kwargs)
        d = self.declare_parameter
        d("params_file", "", ParameterDescriptor(description="ROS parameter YAML of the plant", read_only=True))
        d("scenario", "paper_100", ParameterDescriptor(description="scenario name or path", read_only=True))
        d("seed", 0, ParameterDescriptor(description="sensor noise seed", read_only=True))
        d("real_time_factor", 1.0, ParameterDescriptor(
            description="1.0 real time; > 1 faster, publishing /clock", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=1000.0)]))
        d("duration_s", -1.0, ParameterDescriptor(
            description="[s] 0: run until stopped; < 0: the scenario's duration", read_only=True))
        d("motor_enabled_at_start", True, ParameterDescriptor(description="motor on before any command"))
        d("use_scenario_brake", True, ParameterDescriptor(description="scenario's brake start applies"))
        g = self.get_parameter
        pf = g("params_file").value or str(default_params_file())
        self._params = load_params(Path(pf))
        sc = load_scenario(g("scenario").value)
        dur = float(g("duration_s").value)
        if dur >= 0.0:
            sc = dataclasses.replace(sc, duration_s=dur)
        sc = dataclasses.replace(sc, motor_enabled_at_start=bool(g("motor_enabled_at_start").value))
        if not g("use_scenario_brake").value:
            sc = dataclasses.replace(sc, brake_start_s=None)
        self._sim = PlantSimulator(self._params, sc, int(g("seed").value))
        self._rtf = float(g("real_time_factor").value)
        self._pubs = {t: self.create_publisher(cls, t, SENSOR_QOS) for t, cls in MSG_CLASSES.items()}
        self._clock_pub = self.create_publisher(Clock, "/clock", 10) if self._rtf != 1.0 else None
        self.create_subscription(MotorCommand, MOTOR_COMMAND, self._on_motor, COMMAND_QOS)
        self.create_service(SetBool, "sim/set_wheel_present", self._on_wheel)
        self.create_service(Trigger, "sim/start_brake", self._on_brake)
        self.create_service(InjectFault, "sim/inject_fault", self._on_fault)
        se = self._params.sensors
        self._faults = SensorFaults((se.load_cell.range_min_n, se.load_cell.range_max_n))
        self._block_s = se.block_size * se.sample_period_s
        self._switch = SwitchState(period_ns=round(se.wheel_switch.publish_period_s * 1e9))
        self._offset_ns = self.get_clock().now().nanoseconds if self._rtf == 1.0 else 0
        self._t0 = time.monotonic()
        self._blocks = 0
        self._lateness_s: list[float] = []
        self._finished = False
        self._timer = self.create_timer(self._block_s / self._rtf, self._on_tick)
        self.get_logger().info(
            f"sim_plant: scenario {sc.name!r}, {1.0 / se.sample_period_s:g} Hz in blocks of {se.block_size}, "
            f"real_time_factor {self._rtf:g}")

    # --------------------------------------------------------------- callbacks
    def _on_motor(self, msg: MotorCommand) -> None:
        self._sim.set_motor_enabled(bool(msg.enable))
        self.get_logger().info(f"motor {'on' if msg.enable else 'off'} ({msg.reason})")

    def _on_wheel(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        self._sim.set_wheel_present(bool(req.data))
        res.success, res.message = True, f"wheel {'on' if req.data else 'off'} the rollers"
        return res

    def _on_brake(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        self._sim.start_brake()
        res.success, res.message = True, f"brake profile started at t = {self._sim.time_s:.3f} s"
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
            for topic, _ns, fields in block_messages(block, self._params, self._offset_ns, self._switch):
                if topic.startswith("sensors/") and self._faults.dead(topic.removeprefix("sensors/")):
                    continue
                self._pubs[topic].publish(to_msg(topic, fields))
            if self._clock_pub is not None:
                t_ns = round(self._sim.time_s * 1e9)
                clk = Clock()
                clk.clock.sec, clk.clock.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
                self._clock_pub.publish(clk)

    def timing_stats(self) -> dict[str, float]:
        """Block timing jitter: lateness of block computation against the ideal instants [s]."""
        if not self._lateness_s:
            return {"blocks": 0.0, "p50_s": float("nan"), "p99_s": float("nan")}
        a = np.asarray(self._lateness_s)
        return {"blocks": float(a.size), "p50_s": float(np.percentile(a, 50)),
                "p99_s": float(np.percentile(a, 99)), "max_s": float(a.max())}


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node: SimPlantNode | None = None
    try:
        node = SimPlantNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # SIGINT/SIGTERM can shut the context down while a timer callback is inside publish();
        # that is a clean stop, anything else is a real error.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            st = node.timing_stats()
            # stderr, not the logger: after an external shutdown the context (and rosout) is gone
            print(f"[sim_plant] block timing: {st['blocks']:.0f} blocks, lateness p50 "
                  f"{st['p50_s'] * 1e3:.3f} ms, p99 {st['p99_s'] * 1e3:.3f} ms", file=sys.stderr)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
