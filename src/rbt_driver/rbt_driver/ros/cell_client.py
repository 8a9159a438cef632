"""Client side of a running cell: the driver's services, the simulated vehicle, state tracking.

Used by the session runner (``session``) and by the graph tests. It does not own a node: give it
an rclpy node and a ``spin_once`` function (e.g. a GraphProbe's), and it waits by spinning, with
timeouts, never by sleeping.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from rbt_msgs.msg import CellState, InertiaCalibration, MotorCommand, TestResult
from rbt_msgs.srv import Calibrate, InjectFault, StartTest

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: subscriber side of the latched topics: the latest message on joining (transient local), and a
#: queue deep enough that back-to-back transitions (READY then TESTING) are all seen
LATCHED_SUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
RESULTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATE_NAMES = {v: k for k, v in vars(CellState).items() if k.isupper() and isinstance(v, int)}


class CellError(RuntimeError):
    """A condition was not met in time or a service failed."""


@dataclass
class Stamped:
    recv_ns: int  # time.monotonic_ns() at the callback
    msg: Any


def state_name(value: int) -> str:
    return STATE_NAMES.get(int(value), str(value))


class CellClient:
    def __init__(self, node: Node, spin_once: Callable[[], None], namespace: str = "/rbt") -> None:
        self.node = node
        self.spin_once = spin_once
        self.ns = namespace.rstrip("/")
        self.states: list[Stamped] = []
        self.motor: list[Stamped] = []
        self.results: list[Stamped] = []
        self.calibrations: list[Stamped] = []
        self._sub(CellState, "cell/state", self.states, LATCHED_SUB)
        self._sub(MotorCommand, "motor/command", self.motor, LATCHED_SUB)
        self._sub(TestResult, "test/result", self.results, RESULTS)
        self._sub(InertiaCalibration, "calibration", self.calibrations, LATCHED_SUB)
        self._estop_pub = node.create_publisher(Bool, self.topic("emergency_stop"), LATCHED)
        self._clients: dict[tuple[Any, str], Any] = {}

    def topic(self, rel: str) -> str:
        return f"{self.ns}/{rel}"

    def _sub(self, cls: Any, rel: str, sink: list[Stamped], qos: QoSProfile) -> None:
        self.node.create_subscription(cls, self.topic(rel), lambda m: sink.append(Stamped(time.monotonic_ns(), m)),
                                      qos)

    # ------------------------------------------------------------------ waiting
    def wait(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise CellError(f"timed out after {timeout_s:.1f} s waiting for {what} "
                                f"(cell: {self.describe()})")
            self.spin_once()

    def spin_for(self, seconds: float) -> None:
        """Keep processing messages for ``seconds`` (a retry interval, not synchronisation)."""
        end = time.monotonic() + seconds
        self.wait(lambda: time.monotonic() >= end, seconds + 1.0, "the retry interval")

    def describe(self) -> str:
        if not self.states:
            return "no cell/state yet"
        m = self.states[-1].msg
        return f"{state_name(m.state)} ({m.reason})"

    @property
    def state(self) -> int | None:
        return int(self.states[-1].msg.state) if self.states else None

    def wait_state(self, *states: int, timeout_s: float = 20.0, since: int = 0) -> Any:
        """Wait until a cell/state message with one of ``states`` arrives at index >= ``since``."""
        def found() -> bool:
            return any(int(s.msg.state) in states for s in self.states[since:])

        self.wait(found, timeout_s, "cell state " + " or ".join(state_name(s) for s in states))
        return next(s.msg for s in self.states[since:] if int(s.msg.state) in states)

    # ------------------------------------------------------------------ services
    def call(self, srv_type: Any, rel: str, request: Any, timeout_s: float = 10.0) -> Any:
        name = self.topic(rel)
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        client = self._clients[key]
        self.wait(client.service_is_ready, timeout_s, f"service {name}")
        future = client.call_async(request)
        self.wait(future.done, timeout_s, f"response of {name}")
        res = future.result()
        if res is None:
            raise CellError(f"service {name} failed: {future.exception()}")
        return res

    def trigger(self, rel: str) -> Any:
        return self.call(Trigger, rel, Trigger.Request())

    def calibrate(self) -> Any:
        return self.trigger("driver/calibrate")

    def start_test(self, test_id: str, mode: int) -> Any:
        req = StartTest.Request()
        req.test_id, req.mode = test_id, int(mode)
        return self.call(StartTest, "driver/start_test", req)

    def stop(self) -> Any:
        return self.trigger("driver/stop")

    def emergency_stop(self) -> Any:
        return self.trigger("driver/emergency_stop")

    def reset(self) -> Any:
        return self.trigger("driver/reset")

    def estimator_calibrate(self, duration_s: float) -> Any:
        """Ask the estimator to fit Jc on the last ``duration_s`` of buffered data."""
        req = Calibrate.Request()
        req.duration = float(duration_s)
        return self.call(Calibrate, "estimator/calibrate", req, timeout_s=30.0)

    def press_estop(self, pressed: bool) -> None:
        msg = Bool()
        msg.data = pressed
        self._estop_pub.publish(msg)

    # ------------------------------------------------------------------ the simulated vehicle
    def set_wheel(self, present: bool) -> Any:
        req = SetBool.Request()
        req.data = present
        return self.call(SetBool, "sim/set_wheel_present", req)

    def start_brake(self) -> Any:
        return self.trigger("sim/start_brake")

    def release_brake(self) -> Any:
        return self.trigger("sim/release_brake")

    def inject_fault(self, sensor: str, mode: int) -> Any:
        req = InjectFault.Request()
        req.sensor, req.mode = sensor, int(mode)
        return self.call(InjectFault, "sim/inject_fault", req)

    def set_param(self, node_name: str, name: str, value: str) -> None:
        req = SetParameters.Request()
        p = Parameter()
        p.name = name
        p.value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        req.parameters = [p]
        res = self.call(SetParameters, f"{node_name}/set_parameters", req)
        if not res.results or not res.results[0].successful:
            reason = res.results[0].reason if res.results else "no result"
            raise CellError(f"cannot set {node_name}.{name} = {value!r}: {reason}")
