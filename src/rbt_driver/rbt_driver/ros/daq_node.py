"""``daq``: the device node -- the tester PLC over Modbus TCP in, the sensor topics out (thin: the
protocol, the ring accounting and the scaling are in ``rbt_driver.core.device``; docs/device.md).

Publishes (relative names; the same messages, stamps, rates and blocks as ``sim_plant``):
``sensors/roller_speed``, ``sensors/idler_speed`` (SpeedSamples), ``sensors/load_cell``
(ForceSamples), ``sensors/wheel_present`` (PresenceSwitch, on change and every
``daq.wheel_switch_publish_period_s``), all reliable + transient local depth 100, and
``emergency_stop`` (std_msgs/Bool, reliable + transient local depth 10: true while the PLC's
e-stop chain is open, its e-stop latch is set, or a PLC trip holds the motor off against the
motor-on command, held until the controller commands off: ``core.device.EStopState``).
Subscribes ``motor/command`` (MotorCommand, reliable + transient local depth 1),
``motor/heartbeat`` (MotorCommand, the controller's liveness) and ``emergency_stop``: the motor
authority of docs/driver.md (``rbt_common.motor_auth.MotorGate``, as ``sim_plant`` runs it): only the
controller session signed with ``motor_key_file`` is obeyed, and only while its heartbeat is
younger than ``motor_heartbeat_timeout_s`` and the e-stop is released. What the gate allows is the
motor-enable bit of the command block the node writes to the PLC every poll cycle (with the PLC's
heartbeat); a change wakes the poll loop at once. The PLC's own interlocks decide last. Publishes
``motor/status`` (MotorStatus, reliable + transient local depth 1, on every change and every
0.1 s): ``on`` = the contactor's feedback contact (per-sample bit of the newest sample; false
while the PLC is not connected), ``commanded``/``session`` = the motor authority's holder, and
``command_sequence`` = its last command *once the PLC reflects it* (the feedback agrees, the PLC
says why it does not -- a trip, the e-stop latch, the chain open, no connection -- or
``FEEDBACK_SETTLE_S`` passed): the controller judges a report only when it reflects its last
command, and the contactor needs a poll cycle or two to follow.

Services (node-private): ``~/reset_latch`` (std_srvs/Trigger): a RESET edge to the PLC (clears
its e-stop latch and latched trips when the e-stop chain is closed); ``~/status`` (Trigger): the
device status as JSON in ``message`` (connection, ownership, lost samples, PLC state and trip
reason, poll timing).

Parameters: ``cell.<key>`` for every key of the cell configuration (read-only, required: the cell
file with ``--params-file``), ``daq.<field>`` for every DaqConfig field (read-only; ``host``,
``port``, ``unit_id``, ``adc_gain_n_per_count`` and ``adc_zero_counts`` required: the device
file, e.g. ``rbt_driver/config/daq_emulator.yaml``), ``motor_key_file`` ('' = unauthenticated,
development only; scripts/launch_cell.sh passes the launch's key) and
``motor_heartbeat_timeout_s`` (0.5). Bad parameters: exit 2.

The poll loop (``rbt_driver.core.device_worker``) runs in a spawned process of its own, with
real-time scheduling when allowed: it holds the PLC's heartbeat and must not share the interpreter
lock with rclpy's threads. It polls every ``daq.poll_period_s``, phase-locked just after the
expected end of each block, writes a motor change at once, and sends what it read over a pipe;
this node publishes it from a thread of its own. On SIGINT/SIGTERM the node has the worker
release the PLC's command block (motor off), publishes what it still holds and exits 0; at exit
it prints the poll timing. The worker also stops (and releases) when the node dies.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import asdict, fields
from typing import Any

from rbt_common.cell import CellConfig, cell_from_tree
from rbt_common.errors import ConfigError as CommonConfigError
from rbt_common.motor_auth import Kind, MotorGate, SignedCommand, read_key
from rbt_common.plc_map import SampleStatus
from rbt_tools.node_runner import run_node
from rbt_tools.params import descriptor
from rbt_tools.stamps import set_stamp
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from rbt_driver.core.daq_config import REQUIRED, SECTION, DaqConfig, daq_from_tree
from rbt_driver.core.device import EStopState, Level, Output, Stream
from rbt_driver.core.device_worker import run_worker
from rbt_driver.core.errors import ConfigError
from rbt_msgs.msg import ForceSamples, MotorCommand, MotorStatus, PresenceSwitch, SpeedSamples

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
ESTOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
HEARTBEAT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
#: events logged at most this often per kind (a PLC that is down says so every reconnect attempt)
LOG_THROTTLE_S = 5.0
#: real-time priority of the I/O worker (SCHED_RR, when allowed; 0 = normal scheduling)
WORKER_RT_PRIORITY = 10
#: longest wait of the executor (signal latency); also the period of motor/status
SIGNAL_POLL_S = 0.1
#: a command the contactor's feedback does not follow within this long is reported as it is (the
#: controller faults on it after its motor_feedback_timeout_s, 0.5 s)
FEEDBACK_SETTLE_S = 0.3
#: the worker's start (a spawned interpreter importing numpy and pymodbus) and stop
WORKER_START_S = 30.0
WORKER_STOP_S = 5.0
_HOLDS_OFF = int(SampleStatus.TRIPPED | SampleStatus.ESTOP_LATCHED)


class DaqNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("daq", **kwargs)
        self.cell = self._declare_cell()
        self.config = self._declare_daq()
        c, cfg = self.cell, self.config
        key_file = str(self.declare_parameter("motor_key_file", "", ParameterDescriptor(
            description="the cell's motor session key file ('' = unauthenticated, development only)",
            read_only=True)).value)
        hb_timeout = float(self.declare_parameter("motor_heartbeat_timeout_s", 0.5, ParameterDescriptor(
            description="[s] the motor stops when the controller's heartbeat is older than this", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=3600.0)])).value)
        self._gate = MotorGate(read_key(key_file) if key_file else None, hb_timeout)
        self._motor_why = "no controller session yet"
        self._motor_on = False  # what the node asks the PLC for (the worker writes it)
        self._pub = {
            Stream.ROLLER: self.create_publisher(SpeedSamples, "sensors/roller_speed", SENSOR_QOS),
            Stream.IDLER: self.create_publisher(SpeedSamples, "sensors/idler_speed", SENSOR_QOS),
            Stream.LOAD_CELL: self.create_publisher(ForceSamples, "sensors/load_cell", SENSOR_QOS),
        }
        self._pub_switch = self.create_publisher(PresenceSwitch, "sensors/wheel_present", SENSOR_QOS)
        self._pub_estop = self.create_publisher(Bool, "emergency_stop", ESTOP_QOS)
        self._estop = EStopState()
        self._estop_lock = threading.Lock()
        self._pub_status = self.create_publisher(MotorStatus, "motor/status", LATCHED_QOS)
        self._status_lock = threading.Lock()
        self._status_key: tuple[Any, ...] | None = None
        self._applied_seq = 0  # the holder's command sequence the PLC reflects
        self._seq_seen, self._seq_since = 0, time.monotonic()
        self._device: tuple[int, bool, bool] = (0, False, False)  # newest bits, connected, enable written
        self.device_status: dict[str, Any] = {"connected": False}
        self._cpr = {Stream.ROLLER: c.roller_encoder_counts_per_rev, Stream.IDLER: c.idler_encoder_counts_per_rev}
        self._frame = {Stream.ROLLER: "roller", Stream.IDLER: "idler", Stream.LOAD_CELL: "load_cell"}
        self._logged: dict[str, float] = {}
        # the I/O worker: a spawned process (never fork a process with DDS threads)
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._send_lock = threading.Lock()
        self._worker = ctx.Process(target=run_worker, name="daq_io", daemon=True,
                                   args=(child, asdict(c), asdict(cfg), WORKER_RT_PRIORITY))
        self._worker.start()
        child.close()
        self._finished = threading.Event()
        self.worker_failed = False
        self._reader = threading.Thread(target=self._read_loop, name="daq_publish", daemon=True)
        self._reader.start()
        self.create_subscription(MotorCommand, "motor/command", lambda m: self._on_motor(m, Kind.COMMAND),
                                 LATCHED_QOS)
        self.create_subscription(MotorCommand, "motor/heartbeat", lambda m: self._on_motor(m, Kind.HEARTBEAT),
                                 HEARTBEAT_QOS)
        self.create_subscription(Bool, "emergency_stop", self._on_estop, ESTOP_QOS)
        self.create_service(Trigger, "~/reset_latch", self._srv_reset)
        self.create_service(Trigger, "~/status", self._srv_status)
        # the executor's wait returns at least this often, so that SIGINT/SIGTERM (own handlers,
        # run between Python bytecodes of the main thread) stop the node promptly; each tick also
        # re-checks the controller's liveness (a lost controller heartbeat stops the motor)
        self.create_timer(SIGNAL_POLL_S, self._on_tick)
        if not self._gate.authenticated:
            self.get_logger().warning("motor: no motor_key_file, commands are not authenticated (development "
                                      "only: a tool that copies the session id can switch the motor)")
        self.get_logger().info(
            f"daq: PLC at {cfg.host}:{cfg.port} unit {cfg.unit_id}, poll every {cfg.poll_period_s * 1e3:g} ms "
            f"({cfg.samples_per_read} samples per read), {c.sample_rate_hz:g} Hz in blocks of {c.block_size}, "
            f"load cell ({cfg.adc_gain_n_per_count:g} N/count, zero {cfg.adc_zero_counts:g} counts); "
            f"I/O worker pid {self._worker.pid}")

    # ------------------------------------------------------------------ parameters
    def _declare_cell(self) -> CellConfig:
        values: dict[str, Any] = {}
        missing = []
        for f in fields(CellConfig):
            s = f.metadata["spec"]
            name = f"cell.{f.name}"
            p = self.declare_parameter(name, Parameter.Type.INTEGER if s.integer else Parameter.Type.DOUBLE,
                                       descriptor(s, read_only=True, note="(cell configuration)"))
            if p.type_ == Parameter.Type.NOT_SET:
                missing.append(name)
            else:
                values[f.name] = p.value
        if missing:
            raise ConfigError("cell configuration incomplete: missing " + ", ".join(missing)
                              + " (give the cell file: --ros-args --params-file <cell file>)")
        return cell_from_tree({"cell": values})

    def _declare_daq(self) -> DaqConfig:
        values: dict[str, Any] = {}
        for f in fields(DaqConfig):
            name = f"{SECTION}.{f.name}"
            s = f.metadata.get("spec")
            if s is None:  # host
                p = self.declare_parameter(name, Parameter.Type.STRING, ParameterDescriptor(
                    description="host name or IP address of the PLC (Modbus TCP)", read_only=True))
            elif f.name in REQUIRED:
                p = self.declare_parameter(name, Parameter.Type.INTEGER if s.integer else Parameter.Type.DOUBLE,
                                           descriptor(s, read_only=True, note="(device settings, required)"))
            else:
                default: Any = f.default
                p = self.declare_parameter(name, int(default) if s.integer else float(default),
                                           descriptor(s, read_only=True, note="(device settings)"))
            if p.type_ != Parameter.Type.NOT_SET:
                values[f.name] = p.value
        return daq_from_tree({SECTION: values})

    # ------------------------------------------------------------------ the worker
    def _send(self, *msg: Any) -> None:
        try:
            with self._send_lock:
                self._conn.send(msg)
        except (BrokenPipeError, EOFError, OSError):
            if not self._finished.is_set():
                self.get_logger().error("the I/O worker is gone", throttle_duration_sec=LOG_THROTTLE_S)

    def _read_loop(self) -> None:
        """Receive the worker's output and publish it (own thread: a publish that blocks in DDS
        never delays the worker)."""
        try:
            while True:
                msg = self._conn.recv()
                try:
                    if msg[0] == "out":
                        self._device = msg[2]
                        self._publish(msg[1])
                        self._update_estop()
                        self._motor_status(force=False)
                    elif msg[0] == "status":
                        self.device_status = msg[1]
                    elif msg[0] == "final":
                        self._device = (0, False, False)
                        self.device_status = msg[2]
                        self._publish(msg[1])
                        return
                except Exception as exc:  # one bad message must not end the publishing
                    if not self.context.ok():
                        return
                    self.get_logger().error(f"publishing the device's output failed: {exc!r}",
                                            throttle_duration_sec=LOG_THROTTLE_S)
        except (EOFError, OSError):
            if self.context.ok() and not self._finished.is_set():
                # a device node without its I/O is no device node: stop (exit 1), let the launcher see it
                self.get_logger().error("the I/O worker ended unexpectedly: stopping the node")
                self.worker_failed = True
                os.kill(os.getpid(), signal.SIGTERM)
        finally:
            self._finished.set()

    # ------------------------------------------------------------------ callbacks (executor thread)
    def _on_motor(self, msg: MotorCommand, kind: Kind) -> None:
        cmd = SignedCommand(kind, str(getattr(msg, "session", "")), int(getattr(msg, "sequence", 0)),
                            bool(msg.enable), str(getattr(msg, "auth", "")))
        ok, why = self._gate.offer(cmd, time.monotonic_ns())
        if not ok:
            self.get_logger().warning(f"motor/{kind.value}: {why} ({msg.reason})")
        elif kind is Kind.COMMAND:
            self.get_logger().info(f"motor command {'on' if msg.enable else 'off'} ({msg.reason})")
        self._apply_motor()
        if kind is Kind.COMMAND:
            self._update_estop()

    def _on_estop(self, msg: Bool) -> None:
        self._gate.set_estop(bool(msg.data))
        self._apply_motor()

    def _on_tick(self) -> None:
        self._apply_motor()
        self._update_estop()
        self._motor_status(force=True)

    def _update_estop(self) -> None:
        """emergency_stop from the PLC's newest bits and the controller's command (EStopState)."""
        bits, connected, _ = self._device
        with self._estop_lock:
            if not self._estop.update(bits, connected, self._gate.state.enable):
                return
            value, reason = bool(self._estop.value), self._estop.reason
        if value:  # (one logging call per severity: rclpy ties a call site to its severity)
            self.get_logger().warning(f"emergency stop ACTIVE: {reason}")
        else:
            self.get_logger().info(f"emergency stop clear: {reason}")
        try:
            self._pub_estop.publish(Bool(data=value))
        except Exception:  # the context went away under a signal: the node is stopping
            if self.context.ok():
                raise

    def _apply_motor(self) -> None:
        """The motor-enable bit the PLC gets: what the motor authority allows now."""
        on, why = self._gate.motor_on(time.monotonic_ns())
        if on != self._motor_on or why != self._motor_why:
            if on != self._motor_on:
                self.get_logger().info(f"motor {'on' if on else 'off'}: {why}")
                self._send("motor", on)
            self._motor_on, self._motor_why = on, why

    def _motor_status(self, force: bool) -> None:
        """motor/status from the PLC's feedback (see the module docstring)."""
        st = self._gate.state
        allowed, _ = self._gate.motor_on(time.monotonic_ns())  # what the PLC should do for that state
        bits, connected, req = self._device  # what the worker wrote last, and the PLC's newest sample
        on = connected and bool(bits & SampleStatus.CONTACTOR_CLOSED)
        now = time.monotonic()
        with self._status_lock:
            if st.command_seq != self._seq_seen:
                self._seq_seen, self._seq_since = st.command_seq, now
            if not connected:
                reason = "PLC not connected"
            elif on:
                reason = "PLC: contactor closed"
            elif not bits & SampleStatus.ESTOP_CHAIN_CLOSED:
                reason = "PLC: e-stop chain open"
            elif bits & SampleStatus.ESTOP_LATCHED:
                reason = "PLC: e-stop latch set (reset needed)"
            elif bits & SampleStatus.TRIPPED:
                reason = "PLC: a latched trip holds the motor off"
            elif req:
                reason = "PLC: contactor open (switching on)"
            else:
                reason = self._motor_why
            # the PLC reflects the last command once the worker has written what the authority allows
            # and the feedback agrees, or the PLC says why it does not
            if ((req == allowed and on == allowed) or not connected or (req and allowed and bits & _HOLDS_OFF)
                    or not bits & SampleStatus.ESTOP_CHAIN_CLOSED or now - self._seq_since >= FEEDBACK_SETTLE_S):
                self._applied_seq = st.command_seq
            key = (on, st.enable, st.session, self._applied_seq, reason, st.refused, st.last_refusal)
            if not force and key == self._status_key:
                return
            self._status_key = key
            m = MotorStatus()
            set_stamp(m.header.stamp, int(self.get_clock().now().nanoseconds))
            m.on, m.commanded, m.session, m.command_sequence = on, st.enable, st.session, self._applied_seq
            m.refused, m.reason, m.last_refused = st.refused, reason, st.last_refusal
        try:
            self._pub_status.publish(m)
        except Exception:  # the context went away under a signal: the node is stopping
            if self.context.ok():
                raise

    def _srv_reset(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        self._send("reset")
        res.success = True
        res.message = "RESET edge sent with the next command write (the PLC resets only with the e-stop chain closed)"
        return res

    def _srv_status(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        st = dict(self.device_status)
        res.success = bool(st.get("connected"))
        res.message = json.dumps(st, default=str)
        return res

    # ------------------------------------------------------------------ publishing (reader thread)
    def _publish(self, out: Output) -> None:
        try:
            for b in out.speed:
                m = SpeedSamples()
                set_stamp(m.header.stamp, b.stamp_ns)
                m.header.frame_id = self._frame[b.stream]
                m.first_index = b.first_index
                m.sample_period = self.cell.sample_period_s
                m.angular_velocity = b.omega_rad_s.tolist()
                m.count = b.count.tolist()
                m.counts_per_revolution = self._cpr[b.stream]
                self._pub[b.stream].publish(m)
            for f in out.force:
                fm = ForceSamples()
                set_stamp(fm.header.stamp, f.stamp_ns)
                fm.header.frame_id = "load_cell"
                fm.first_index = f.first_index
                fm.sample_period = self.cell.sample_period_s
                fm.force = f.force_n.tolist()
                fm.range_min = self.cell.load_cell_range_min_n
                fm.range_max = self.cell.load_cell_range_max_n
                self._pub[Stream.LOAD_CELL].publish(fm)
            for p in out.presence:
                pm = PresenceSwitch()
                set_stamp(pm.header.stamp, p.stamp_ns)
                pm.header.frame_id = "wheel_switch"
                pm.present = p.present
                self._pub_switch.publish(pm)
        except Exception:  # the context went away under a signal: the node is stopping
            if self.context.ok():
                raise
        self._log(out)

    def _log(self, out: Output) -> None:
        now = time.monotonic()
        log = self.get_logger()
        for e in out.events:
            throttled = e.key in ("connect_failed", "not_owner", "identity")
            if throttled and now - self._logged.get(e.key, -1e9) < LOG_THROTTLE_S:
                continue
            self._logged[e.key] = now
            if e.level is Level.ERROR:
                log.error(e.text)
            elif e.level is Level.WARN:
                log.warning(e.text)
            else:
                log.info(e.text)

    # ------------------------------------------------------------------ stop
    def stop(self) -> None:
        """Have the worker release the PLC's command block and stop; publish what it still held."""
        self._send("stop")
        self._finished.wait(WORKER_STOP_S)
        self._worker.join(WORKER_STOP_S)
        if self._worker.is_alive():
            self._worker.kill()
        self._finished.set()


def _at_exit(node: DaqNode) -> int | None:
    node.stop()
    s = node.device_status
    st = s.get("poll", {})
    # stderr, not the logger: after an external shutdown the context (and rosout) is gone
    print(f"[daq] poll timing ({'real-time' if s.get('realtime') else 'normal'} scheduling): "
          f"{st.get('cycles', 0):.0f} cycles, lateness p50 {st.get('lateness_p50_s', 0) * 1e3:.2f} ms, p99 "
          f"{st.get('lateness_p99_s', 0) * 1e3:.2f} ms, max {st.get('lateness_max_s', 0) * 1e3:.1f} ms; cycle p99 "
          f"{st.get('duration_p99_s', 0) * 1e3:.2f} ms, max {st.get('duration_max_s', 0) * 1e3:.1f} ms; samples "
          f"{s.get('samples')}, lost {s.get('lost_samples')}, gaps {s.get('stream_gaps')}, requests "
          f"{s.get('requests')}", file=sys.stderr, flush=True)
    return 1 if node.worker_failed else None


def main(args: list[str] | None = None) -> int:
    # own signals: the context is still up at exit, so the node can publish what it holds and release the PLC
    return run_node("daq", DaqNode, args=args, own_signals=True, on_exit=_at_exit,
                    config_errors=(ConfigError, CommonConfigError))


if __name__ == "__main__":
    raise SystemExit(main())
