"""``driver``: the cell controller node (thin: messages and timers -> core events -> actions).

Topics (relative to the namespace, default /rbt):

* subscribes ``sensors/roller_speed``, ``sensors/idler_speed`` (SpeedSamples), ``sensors/load_cell``
  (ForceSamples), ``sensors/wheel_present`` (PresenceSwitch), ``estimate`` (BrakeEstimate),
  ``calibration`` (InertiaCalibration, transient local), ``emergency_stop`` (std_msgs/Bool,
  transient local: true = button pressed, false = released);
* publishes ``motor/command`` (MotorCommand) and ``cell/state`` (CellState), both reliable +
  transient local depth 1, on every change; ``test/result`` (TestResult, reliable, transient
  local depth 10) at the end of every test; ``motor/heartbeat`` (MotorCommand, the commanded
  state every ``driver.motor_heartbeat_period_s``, on a steady clock);
* motor authority (rbt_common.motor_auth, docs/driver.md): one controller session per start;
  every motor message carries the session, a sequence number and an HMAC under the cell's key
  (``motor_key_file``); the node also subscribes ``motor/command`` (a command it did not send, or
  one of its own received twice, is a foreign command: alarm, own state re-asserted) and
  ``motor/status`` (MotorStatus, the executor's feedback: the motor on while commanded off is a FAULT), and
  counts the publishers of its topics on the graph every ``graph_check_period_s`` (more than one
  on a sensor, estimate or motor topic is an alarm).

Services (node-private, i.e. ``/rbt/driver/...``):

* ``~/calibrate`` (std_srvs/Trigger): no-wheel calibration run (refused while a wheel is detected);
* ``~/start_test`` (rbt_msgs/srv/StartTest): spin up with the wheel, wait for steady speed, test;
* ``~/stop`` (Trigger), ``~/emergency_stop`` (Trigger), ``~/reset`` (Trigger, leaves FAULT or
  EMERGENCY_STOP once the cause is gone).

Parameters: ``cell.roller_radius_m``, ``cell.beta_rad`` (of the cell configuration; required) and
``driver.<field>`` for every DriverConfig field (units and ranges in the descriptors);
``watchdog_rate_hz`` (200: sensor-timeout detection granularity); ``results_dir`` ('' = none:
else one JSON record per test, written atomically, never replacing a file: a test id that has a
record there is refused); ``motor_key_file`` ('' = unsigned commands, development only);
``graph_check_period_s`` (0.5). All decisions are in ``rbt_driver.core.machine``; each callback
converts its message to an event, steps the machine and executes the actions at once (the motor
command first), so a cut-off acts in the callback of the offending block.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import fields
from pathlib import Path
from typing import Any

from rbt_common.errors import BlockError
from rbt_common.errors import ConfigError as KeyConfigError
from rbt_common.motor_auth import Kind, MotorSigner, read_key, sign
from rbt_tools.node_runner import run_node
from rbt_tools.params import descriptor
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from rbt_driver.core.config import FIELD_SPECS, DriverConfig, config_from_mapping
from rbt_driver.core.errors import ConfigError
from rbt_driver.core.machine import WATCHED_PUBLISHERS, Driver, startup_actions
from rbt_driver.core.types import (
    Action,
    CalibrateCmd,
    EStopCmd,
    Event,
    ForeignMotorObs,
    GraphObs,
    Mode,
    MotorAction,
    ReplyAction,
    RequestCalibrationFit,
    ResetCmd,
    ResultAction,
    StartTestCmd,
    StateAction,
    StopCmd,
    Stream,
    Tick,
    WarnAction,
)
from rbt_driver.ros import convert
from rbt_msgs.msg import (
    BrakeEstimate,
    CellState,
    ForceSamples,
    InertiaCalibration,
    MotorCommand,
    MotorStatus,
    PresenceSwitch,
    SpeedSamples,
    TestResult,
)
from rbt_msgs.srv import Calibrate, StartTest

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: e-stop subscription: a press followed quickly by a release must still be seen as a press
ESTOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
RESULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
HEARTBEAT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
#: subscription to motor/command: every command, also several that arrive at once
MOTOR_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: keys of the cell configuration the driver needs (rbt_common CellConfig; required, no default)
SHARED = {"cell.roller_radius_m": "roller_radius_m", "cell.beta_rad": "beta_rad"}
#: own motor command sequences remembered (to tell an echo from a replay)
SENT_MEMORY = 256


class DriverNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("driver", **kwargs)
        self.config = self._declare_config()
        self._watchdog_hz = float(self.declare_parameter("watchdog_rate_hz", 200.0, ParameterDescriptor(
            description="[Hz] sensor-timeout watchdog rate", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=10.0, to_value=2000.0)])).value)
        self._results_dir = str(self.declare_parameter("results_dir", "", ParameterDescriptor(
            description="folder for one JSON record per test ('' = none)", read_only=True)).value)
        key_file = str(self.declare_parameter("motor_key_file", "", ParameterDescriptor(
            description="the cell's motor session key file ('' = unsigned commands, development only)",
            read_only=True)).value)
        graph_s = float(self.declare_parameter("graph_check_period_s", 0.5, ParameterDescriptor(
            description="[s] publishers of the watched topics are counted this often", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.05, to_value=60.0)])).value)
        self._signer = MotorSigner(read_key(key_file) if key_file else None)
        self._sent: OrderedDict[int, bool] = OrderedDict()  # own command sequence -> echo received
        self._refused_seen = 0  # motor messages the executor reported refused (logged)
        # result records are written (fsync'd) off the control loop's thread
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="results")
        self.driver = Driver(self.config, self._now())
        self._pub_motor = self.create_publisher(MotorCommand, "motor/command", LATCHED_QOS)
        self._pub_heartbeat = self.create_publisher(MotorCommand, "motor/heartbeat", HEARTBEAT_QOS)
        self._pub_state = self.create_publisher(CellState, "cell/state", LATCHED_QOS)
        self._pub_result = self.create_publisher(TestResult, "test/result", RESULT_QOS)
        now = self._now
        subs: list[tuple[Any, str, Callable[[Any], Event], QoSProfile]] = [
            (SpeedSamples, "sensors/roller_speed", lambda m: convert.sensor_obs(m, Stream.ROLLER, now()), SENSOR_QOS),
            (SpeedSamples, "sensors/idler_speed", lambda m: convert.sensor_obs(m, Stream.IDLER, now()), SENSOR_QOS),
            (ForceSamples, "sensors/load_cell", lambda m: convert.sensor_obs(m, Stream.LOAD_CELL, now()), SENSOR_QOS),
            (PresenceSwitch, "sensors/wheel_present", lambda m: convert.sensor_obs(m, Stream.PRESENCE, now()),
             SENSOR_QOS),
            (BrakeEstimate, "estimate", lambda m: convert.estimate_obs(m, now()), SENSOR_QOS),
            (InertiaCalibration, "calibration", lambda m: convert.calibration_obs(m, now()), LATCHED_QOS),
            (Bool, "emergency_stop", lambda m: EStopCmd(now(), bool(m.data), "topic"), ESTOP_QOS),
        ]
        for cls, topic, make, qos in subs:
            self.create_subscription(cls, topic, self._callback(make, topic), qos)
        self.create_subscription(MotorCommand, "motor/command", self._on_motor_command, MOTOR_SUB_QOS)
        self.create_subscription(MotorStatus, "motor/status", self._on_motor_status, LATCHED_QOS)
        self.create_service(Trigger, "~/calibrate", self._srv_calibrate)
        self.create_service(StartTest, "~/start_test", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_service(Trigger, "~/emergency_stop", self._srv_estop)
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self._fit_client = self.create_client(Calibrate, "estimator/calibrate")
        self._max_latency_s = 0.0
        # diagnostics: longest receive gap per stream (printed at shutdown; explains a sensor timeout)
        self._gaps: dict[str, tuple[int, int]] = {}  # topic -> (last receive ns, longest gap ns)
        self._execute(startup_actions(self.driver.state), self._now())
        self.create_timer(1.0 / self._watchdog_hz, self._on_tick)
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # the heartbeat is wall time, also with sim time
        self.create_timer(self.config.motor_heartbeat_period_s, self._on_heartbeat, clock=steady)
        self.create_timer(graph_s, self._on_graph, clock=steady)
        c = self.config
        self.get_logger().info(
            f"driver: slip cut-off {c.slip_cutoff * 100:g} %, lock-up limit {c.lockup_time_limit_s:g} s, "
            f"min speed under load {c.min_roller_surface_speed_under_load_m_s * 3.6:.2f} km/h, "
            f"sensor timeout {c.sensor_timeout_s * 1e3:g} ms, watchdog {self._watchdog_hz:g} Hz; motor session "
            f"{self._signer.session[:8]} ({'signed with ' + key_file if key_file else 'UNSIGNED: no motor_key_file'})")

    # ------------------------------------------------------------------ parameters
    def _declare_config(self) -> DriverConfig:
        default = DriverConfig()
        tree: dict[str, Any] = {"cell": {}, "driver": {}}
        for key, name in SHARED.items():
            desc = self._descriptor(name)
            desc.read_only = True
            given = self.declare_parameter(key, Parameter.Type.DOUBLE, desc).value
            if given is None:
                raise ConfigError(f"{key}: missing (the cell configuration is required: --params-file <cell file>)")
            tree["cell"][key.split(".")[1]] = float(given)
        for f in fields(DriverConfig):
            if f.name in SHARED.values():
                continue
            dv = getattr(default, f.name)
            if isinstance(dv, bool):
                v: Any = bool(self.declare_parameter(f"driver.{f.name}", dv, ParameterDescriptor(
                    read_only=True)).value)
            elif FIELD_SPECS[f.name].integer:
                v = int(self.declare_parameter(f"driver.{f.name}", int(dv), self._descriptor(f.name)).value)
            else:
                v = float(self.declare_parameter(f"driver.{f.name}", float(dv), self._descriptor(f.name)).value)
            tree["driver"][f.name] = v
        return config_from_mapping(tree)

    @staticmethod
    def _descriptor(name: str) -> ParameterDescriptor:
        return descriptor(FIELD_SPECS[name], read_only=True)

    # ------------------------------------------------------------------ event loop
    def _now(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def _callback(self, make: Callable[[Any], Event], topic: str) -> Callable[[Any], None]:
        def cb(msg: Any) -> None:
            try:
                ev = make(msg)
            except BlockError as exc:  # dropped: a stream of malformed blocks looks silent to the watchdog
                self.get_logger().warning(f"{topic}: malformed message dropped: {exc}", throttle_duration_sec=5.0)
                return
            last, worst = self._gaps.get(topic, (ev.t_ns, 0))
            self._gaps[topic] = (ev.t_ns, max(worst, ev.t_ns - last))
            self._feed(ev)

        return cb

    def _on_tick(self) -> None:
        self._feed(Tick(self._now()))

    def _motor_msg(self, kind: Kind, enable: bool, reason: str) -> MotorCommand:
        signed = self._signer.next(kind, enable)
        msg = MotorCommand()
        convert.set_stamp(msg.header.stamp, self._now())
        msg.enable, msg.reason = signed.enable, reason
        msg.session, msg.sequence, msg.auth = signed.session, signed.sequence, signed.auth
        return msg

    def _publish_motor(self, enable: bool, reason: str) -> None:
        msg = self._motor_msg(Kind.COMMAND, enable, reason)
        self._sent[int(msg.sequence)] = False
        while len(self._sent) > SENT_MEMORY:
            self._sent.popitem(last=False)
        self._pub_motor.publish(msg)

    def _on_heartbeat(self) -> None:
        self._pub_heartbeat.publish(self._motor_msg(Kind.HEARTBEAT, self.driver.state.motor_on, "heartbeat"))

    def _on_graph(self) -> None:
        ns = self.get_namespace().rstrip("/")
        counts = tuple((t, self.count_publishers(f"{ns}/{t}")) for t in WATCHED_PUBLISHERS)
        self._feed(GraphObs(self._now(), counts))

    def _on_motor_status(self, msg: MotorStatus) -> None:
        refused = int(msg.refused)
        if refused > self._refused_seen:
            self.get_logger().warning(f"motor/status: {refused - self._refused_seen} motor message(s) refused: "
                                      f"{msg.last_refused}", throttle_duration_sec=1.0)
        self._refused_seen = max(self._refused_seen, refused)
        self._feed(convert.motor_feedback_obs(msg, self._signer.session, self._signer.last_sequence(Kind.COMMAND),
                                              self._now()))

    def _on_motor_command(self, msg: MotorCommand) -> None:
        """Every motor/command, own ones included: tell our echoes from foreign or replayed commands."""
        session, seq = str(msg.session), int(msg.sequence)
        why = ""
        if session != self._signer.session:
            why = f"session {session[:8] or '-'}, not this controller's ({self._signer.session[:8]})"
        elif self._signer.key is not None and msg.auth != sign(self._signer.key, Kind.COMMAND, session, seq,
                                                                 bool(msg.enable)):
            why = "our session id without our signature (forged)"
        elif seq not in self._sent:
            why = f"our session id with sequence {seq}, which this controller did not send"
        elif self._sent[seq]:
            why = f"our command #{seq} received twice (a replay)"
        else:
            self._sent[seq] = True  # our own command's echo
            return
        self.get_logger().warning(f"foreign motor/command: enable {bool(msg.enable)}, {why} ({msg.reason})",
                                  throttle_duration_sec=1.0)
        self._feed(ForeignMotorObs(self._now(), bool(msg.enable), why))

    def _feed(self, ev: Event) -> list[Action]:
        t0 = time.monotonic()
        actions = self.driver.step(ev)
        if actions:
            self._execute(actions, ev.t_ns)
            if any(isinstance(a, MotorAction) for a in actions):
                dt = time.monotonic() - t0
                self._max_latency_s = max(self._max_latency_s, dt)
        return actions

    def _execute(self, actions: list[Action], t_event_ns: int) -> None:
        """Motor commands first (stamped when published), then the rest (cell/state is stamped with
        the receive time of the event that caused the transition, so motor.stamp - state.stamp is
        the driver's own reaction time)."""
        for a in actions:
            if isinstance(a, MotorAction):
                self._publish_motor(a.enable, a.reason)
        for a in actions:
            if isinstance(a, StateAction):
                self._pub_state.publish(convert.fill_state(CellState(), a, t_event_ns))
                self.get_logger().info(f"state {a.state.name}: {a.reason}")
                if a.state.name == "FAULT" and "sensor timeout" in a.reason:
                    self.get_logger().warning(f"longest receive gaps so far: {self.gap_report()}")
            elif isinstance(a, ResultAction):
                self._publish_result(a)
            elif isinstance(a, WarnAction):
                self.get_logger().warning(a.message)
            elif isinstance(a, RequestCalibrationFit):
                self._request_fit(a)

    def _publish_result(self, a: ResultAction) -> None:
        r = a.result
        self._pub_result.publish(convert.fill_result(TestResult(), r))
        self.get_logger().info(
            f"test {r.test_id}: peak brake force {r.peak_brake_force_n:.0f} N (corrected "
            f"{r.peak_brake_force_corrected_n:.0f} N), efficiency {r.peak_efficiency:.3f} (corrected "
            f"{r.peak_efficiency_corrected:.3f}), slip at peak {r.slip_at_peak * 100:.1f} %, {r.cutoff_reason}")
        if self._results_dir:
            self._writer.submit(self._store, r.test_id, convert.result_dict(r))

    def _store(self, test_id: str, record: dict[str, Any]) -> None:
        try:
            path = store_result(Path(self._results_dir), test_id, record)
            self.get_logger().info(f"result of {test_id} written to {path}")
        except (OSError, ValueError) as exc:
            self.get_logger().error(f"cannot store the result of {test_id}: {exc}")

    def finish_results(self) -> None:
        """Wait for the result records still being written."""
        self._writer.shutdown(wait=True)

    def _request_fit(self, a: RequestCalibrationFit) -> None:
        if not self._fit_client.service_is_ready():
            self.get_logger().warning("estimator/calibrate is not available: no Jc fit requested")
            return
        req = Calibrate.Request()
        req.duration = (a.run_end_ns - a.run_start_ns) * 1e-9
        fut = self._fit_client.call_async(req)

        def done(f: Any) -> None:
            res = f.result()
            if res is not None:
                self._feed(convert.calibration_obs(res.calibration, self._now()))

        fut.add_done_callback(done)

    # ------------------------------------------------------------------ services
    def _reply(self, actions: list[Action], res: Any, ok_field: str = "success") -> Any:
        replies = [a for a in actions if isinstance(a, ReplyAction)]
        accepted, message = (replies[-1].accepted, replies[-1].message) if replies else (False, "no reply")
        setattr(res, ok_field, accepted)
        res.message = message
        if not accepted:
            self.get_logger().warning(message)
        return res

    def _srv_calibrate(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        return self._reply(self._feed(CalibrateCmd(self._now())), res)

    def _srv_start(self, req: StartTest.Request, res: StartTest.Response) -> StartTest.Response:
        try:
            mode = Mode(int(req.mode))
        except ValueError:
            res.accepted, res.message = False, f"unknown mode {req.mode} (0 inspection, 1 tire modelling)"
            return res
        taken: frozenset[str] = frozenset()
        if self._results_dir and Path(self._results_dir).is_dir():
            taken = frozenset(p.stem for p in Path(self._results_dir).glob("*.json"))
        tags = {k: str(getattr(req, k, "")).strip() for k in ("vehicle_id", "tire_id")}  # '' = unknown
        return self._reply(self._feed(StartTestCmd(self._now(), str(req.test_id), mode, taken, **tags)), res,
                           "accepted")

    def _srv_stop(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        return self._reply(self._feed(StopCmd(self._now(), "stop requested")), res)

    def _srv_estop(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        return self._reply(self._feed(EStopCmd(self._now(), True, "service")), res)

    def _srv_reset(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        return self._reply(self._feed(ResetCmd(self._now())), res)

    def gap_report(self) -> str:
        """Longest receive gap of every subscribed stream so far."""
        return ", ".join(f"{t} {g * 1e-6:.0f} ms" for t, (_, g) in sorted(self._gaps.items()))

    @property
    def max_step_latency_s(self) -> float:
        """Longest step+publish time of an event that switched the motor [s]."""
        return self._max_latency_s


    def shutdown_motor(self) -> None:
        """Latch 'motor off' before the node goes away (the plant also stops on the lost heartbeat)."""
        self._publish_motor(False, "driver shut down: motor off")
        self._pub_motor.wait_for_all_acked(Duration(seconds=1.0))


def store_result(folder: Path, test_id: str, record: dict[str, Any]) -> Path:
    """Write ``folder/<test_id>.json`` atomically (temporary file, fsync, hard link): never replaces
    a file (an existing record gives ``<test_id>~<n>.json``) and never leaves the folder."""
    folder.mkdir(parents=True, exist_ok=True)
    base = folder.resolve()
    text = json.dumps(record, indent=2) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=".result-", suffix=".tmp", dir=base)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        for k in range(1000):
            name = f"{test_id}.json" if k == 0 else f"{test_id}~{k}.json"
            path = base / name
            if path.resolve().parent != base:
                raise ValueError(f"test id {test_id!r} leaves the results folder {base}")
            try:
                os.link(tmp, path)  # fails when the name exists: a record is never replaced
            except FileExistsError:
                continue
            return path
        raise FileExistsError(f"no free record name for {test_id!r} in {base}")
    finally:
        os.unlink(tmp)


def _at_exit(node: DriverNode) -> None:
    try:
        node.shutdown_motor()
    except Exception as exc:  # the context may already be gone: report, still exit cleanly
        print(f"[driver] could not latch motor off at shutdown: {exc}", flush=True)
    node.finish_results()
    print(f"[driver] longest motor-switching step {node.max_step_latency_s * 1e3:.2f} ms", flush=True)
    print(f"[driver] longest receive gaps: {node.gap_report()}", flush=True)


def main(args: list[str] | None = None) -> int:
    # own signal handling (not rclpy's): on SIGINT/SIGTERM the context must still be up so that the
    # driver can latch 'motor off' before it exits; exit 2 on invalid parameters
    return run_node("driver", DriverNode, args=args, own_signals=True, on_exit=_at_exit,
                    config_errors=(ConfigError, KeyConfigError))


if __name__ == "__main__":
    raise SystemExit(main())
