"""``plc_bench``: the simulated vehicle and the ground truth of the PLC emulator, on the ROS graph.

The emulator (``plc_emulator``) is ROS-free like the PLC it stands in for; its sensor data reach
the graph only through the device node ``daq`` over Modbus TCP. This node is the other side of the
test bench: it offers the *vehicle* API of ``sim_plant`` (same service names and types, so the
session runner drives either) and republishes the emulator's ground truth, both through the
emulator's bench port (``rbt_sim_plant.emulator.bench``):

* services ``sim/set_wheel_present`` (std_srvs/SetBool), ``sim/start_brake`` and
  ``sim/release_brake`` (std_srvs/Trigger);
* parameter ``brake_scenario`` (settable at run time; default '' = the emulator's scenario): the
  scenario whose brake profile ``sim/start_brake`` applies; setting it releases the brake;
* topic ``sim/truth`` (PlantTruth, reliable + transient local depth 100), one message per block
  of the cell's block size, stamped on the emulator's sample clock (its host time of sample 0
  plus ``k T``), indices = the PLC's sequence numbers (the ``first_index`` the device node
  publishes for the same samples).

Parameters: ``bench_host`` ('127.0.0.1'), ``bench_port`` (required), ``publish_truth`` (true).
No fault injection here: the emulator's faults are bench requests (docs/device.md).
"""

from __future__ import annotations

import threading
from typing import Any

from rbt_common.errors import ConfigError
from rbt_tools.node_runner import run_node
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import SetBool, Trigger

from rbt_msgs.msg import PlantTruth
from rbt_sim_plant.emulator.bench import BenchClient, BenchError
from rbt_sim_plant.ros.convert import to_msg
from rbt_sim_plant.topics import SENSOR_QOS_DEPTH, TRUTH

TRUTH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SENSOR_QOS_DEPTH,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
BRAKE_SCENARIO = "brake_scenario"


class BenchNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plc_bench", **kwargs)
        d = self.declare_parameter
        host = str(d("bench_host", "127.0.0.1", ParameterDescriptor(
            description="host of the emulator's bench port", read_only=True)).value)
        port = d("bench_port", Parameter.Type.INTEGER, ParameterDescriptor(
            description="the emulator's bench port (its --ready-file says which)", read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=65535, step=1)]))
        truth = bool(d("publish_truth", True, ParameterDescriptor(
            description="republish the emulator's ground truth as sim/truth", read_only=True)).value)
        d(BRAKE_SCENARIO, "", ParameterDescriptor(
            description="scenario whose brake profile sim/start_brake applies ('' = the emulator's); "
                        "setting it releases the brake"))
        if port.type_ == Parameter.Type.NOT_SET:
            raise ConfigError("bench_port: required (the emulator's bench port)")
        self._host, self._port = host, int(port.value)
        try:
            self._bench = BenchClient(host, self._port)
            hello = self._bench.request("hello")
        except BenchError as exc:
            raise ConfigError(f"bench_port = {self._port}: {exc}") from exc
        self._lock = threading.Lock()
        self.create_service(SetBool, "sim/set_wheel_present", self._on_wheel)
        self.create_service(Trigger, "sim/start_brake", self._on_start_brake)
        self.create_service(Trigger, "sim/release_brake", self._on_release_brake)
        self.add_on_set_parameters_callback(self._check_params)
        self._truth_pub = self.create_publisher(PlantTruth, TRUTH, TRUTH_QOS) if truth else None
        self._truth_count = 0
        if truth:
            threading.Thread(target=self._truth_loop, name="truth", daemon=True).start()
        self.get_logger().info(f"plc_bench: emulator bench port {host}:{self._port} (Modbus port "
                               f"{hello['modbus_port']}, boot id {hello['boot_id']}); sim/truth "
                               f"{'republished' if truth else 'off'}")

    def _call(self, op: str, **args: Any) -> tuple[bool, str]:
        try:
            with self._lock:
                r = self._bench.raw(op, **args)
        except BenchError as exc:
            return False, str(exc)
        return bool(r.get("ok")), str(r.get("message", ""))

    def _check_params(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name != BRAKE_SCENARIO:
                continue
            if p.type_ != Parameter.Type.STRING:
                return SetParametersResult(successful=False, reason=f"{BRAKE_SCENARIO} must be a string")
            if not p.value:
                return SetParametersResult(successful=True)
            ok, msg = self._call("set_brake", scenario=str(p.value))
            if not ok:
                return SetParametersResult(successful=False, reason=msg)
            self.get_logger().info(msg)
        return SetParametersResult(successful=True)

    def _on_wheel(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        res.success, res.message = self._call("set_wheel", present=bool(req.data))
        return res

    def _on_start_brake(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        res.success, res.message = self._call("start_brake")
        self.get_logger().info(res.message)
        return res

    def _on_release_brake(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        res.success, res.message = self._call("release_brake")
        return res

    def _truth_loop(self) -> None:
        try:
            with BenchClient(self._host, self._port) as stream:
                for fields in stream.truth():
                    if self._truth_pub is None or not self.context.ok():
                        return
                    self._truth_pub.publish(to_msg(TRUTH, fields))
                    self._truth_count += 1
        except (BenchError, OSError, ValueError) as exc:
            if self.context.ok():
                self.get_logger().error(f"truth stream from the emulator ended: {exc}")
        except Exception:
            if self.context.ok():
                raise


def _at_exit(node: BenchNode) -> None:
    print(f"[plc_bench] {node._truth_count} sim/truth blocks republished", flush=True)


def main(args: list[str] | None = None) -> int:
    return run_node("plc_bench", BenchNode, args=args, on_exit=_at_exit, config_errors=(ConfigError,))


if __name__ == "__main__":
    raise SystemExit(main())
