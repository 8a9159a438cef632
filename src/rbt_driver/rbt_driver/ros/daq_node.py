"""``daq``: the device node -- the tester PLC over Modbus TCP in, the sensor topics out (thin: the
protocol, the ring accounting and the scaling are in ``rbt_driver.core.device``; docs/device.md).

Publishes (relative names; the same messages, stamps, rates and blocks as ``sim_plant``):
``sensors/roller_speed``, ``sensors/idler_speed`` (SpeedSamples), ``sensors/load_cell``
(ForceSamples), ``sensors/wheel_present`` (PresenceSwitch, on change and every
``daq.wheel_switch_publish_period_s``), all reliable + transient local depth 100, and
``emergency_stop`` (std_msgs/Bool, reliable + transient local depth 10: true while the PLC's
e-stop chain is open, its e-stop latch is set, or a PLC trip holds the motor off against the
motor-on command). Subscribes ``motor/command`` (MotorCommand, reliable + transient local depth 1),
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

The poll loop runs in its own thread at ``daq.poll_period_s`` (monotonic schedule: a late cycle
does not shift the next ones) and publishes from there. On SIGINT/SIGTERM the node publishes what
it holds, writes RELEASE to the PLC (motor off, command block given up) and exits 0; at exit it
prints the poll timing.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time
from collections import deque
from dataclasses import fields
from typing import Any

import numpy as np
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
from rbt_driver.core.device import DevicePoller, Level, Output, Stream
from rbt_driver.core.errors import ConfigError
from rbt_driver.core.modbus_io import ModbusTcpIO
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
#: longest wait of the executor (signal latency); also the period of motor/status
SIGNAL_POLL_S = 0.1
#: a command the contactor's feedback does not follow within this long is reported as it is (the
#: controller faults on it after its motor_feedback_timeout_s, 0.5 s)
FEEDBACK_SETTLE_S = 0.3
_HOLDS_OFF = int(SampleStatus.TRIPPED | SampleStatus.ESTOP_LATCHED)
#: poll timing samples kept (lateness, duration) for the status and the exit report
TIMING_KEEP = 100_000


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
        self.io = ModbusTcpIO(cfg.host, cfg.port, cfg.unit_id, cfg.request_timeout_s)
        self.poller = DevicePoller(c, cfg, self.io)
        self._pub = {
            Stream.ROLLER: self.create_publisher(SpeedSamples, "sensors/roller_speed", SENSOR_QOS),
            Stream.IDLER: self.create_publisher(SpeedSamples, "sensors/idler_speed", SENSOR_QOS),
            Stream.LOAD_CELL: self.create_publisher(ForceSamples, "sensors/load_cell", SENSOR_QOS),
        }
        self._pub_switch = self.create_publisher(PresenceSwitch, "sensors/wheel_present", SENSOR_QOS)
        self._pub_estop = self.create_publisher(Bool, "emergency_stop", ESTOP_QOS)
        self._pub_status = self.create_publisher(MotorStatus, "motor/status", LATCHED_QOS)
        self._status_lock = threading.Lock()
        self._status_key: tuple[Any, ...] | None = None
        self._applied_seq = 0  # the holder's command sequence the PLC reflects
        self._seq_seen, self._seq_since = 0, time.monotonic()
        self.create_subscription(MotorCommand, "motor/command", lambda m: self._on_motor(m, Kind.COMMAND),
                                 LATCHED_QOS)
        self.create_subscription(MotorCommand, "motor/heartbeat", lambda m: self._on_motor(m, Kind.HEARTBEAT),
                                 HEARTBEAT_QOS)
        self.create_subscription(Bool, "emergency_stop", self._on_estop, ESTOP_QOS)
        self.create_service(Trigger, "~/reset_latch", self._srv_reset)
        self.create_service(Trigger, "~/status", self._srv_status)
        self._cpr = {Stream.ROLLER: c.roller_encoder_counts_per_rev, Stream.IDLER: c.idler_encoder_counts_per_rev}
        self._frame = {Stream.ROLLER: "roller", Stream.IDLER: "idler", Stream.LOAD_CELL: "load_cell"}
        self._logged: dict[str, float] = {}
        self._lateness_s: deque[float] = deque(maxlen=TIMING_KEEP)
        self._duration_s: deque[float] = deque(maxlen=TIMING_KEEP)
        self._publish_s: deque[float] = deque(maxlen=TIMING_KEEP)
        self._lock = threading.Lock()  # the poller between the poll thread and the service callbacks
        self._wake = threading.Event()
        self._running = True
        # publishing has its own thread: a publish that blocks in DDS (a starved subscriber) must not
        # delay the next cycle's heartbeat to the PLC
        self._outbox: queue.SimpleQueue[Output | None] = queue.SimpleQueue()
        self._publisher = threading.Thread(target=self._publish_loop, name="daq_publish", daemon=True)
        self._publisher.start()
        self._thread = threading.Thread(target=self._loop, name="daq_poll", daemon=True)
        self._thread.start()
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
            f"load cell ({cfg.adc_gain_n_per_count:g} N/count, zero {cfg.adc_zero_counts:g} counts)")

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

    def _on_estop(self, msg: Bool) -> None:
        self._gate.set_estop(bool(msg.data))
        self._apply_motor()

    def _on_tick(self) -> None:
        self._apply_motor()
        self._motor_status(force=True)

    def _motor_status(self, force: bool) -> None:
        """motor/status from the PLC's feedback (see the module docstring)."""
        st = self._gate.state
        p = self.poller
        bits, connected, req = p.last_bits, p.connected, p.cmd.motor_enable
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
            if (on == req or not connected or (req and bits & _HOLDS_OFF)
                    or not bits & SampleStatus.ESTOP_CHAIN_CLOSED or now - self._seq_since >= FEEDBACK_SETTLE_S):
                self._applied_seq = st.command_seq
            key = (on, st.enable, st.session, self._applied_seq, reason, st.refused, st.last_refusal)
            if not force and key == self._status_key:
                return
            self._status_key = key
            m = MotorStatus()
            set_stamp(m.header.stamp, self._clock_ns())
            m.on, m.commanded, m.session, m.command_sequence = on, st.enable, st.session, self._applied_seq
            m.refused, m.reason, m.last_refused = st.refused, reason, st.last_refusal
        try:
            self._pub_status.publish(m)
        except Exception:  # the context went away under a signal: the node is stopping
            if self.context.ok():
                raise

    def _apply_motor(self) -> None:
        """The motor-enable bit the PLC gets: what the motor authority allows now."""
        on, why = self._gate.motor_on(time.monotonic_ns())
        if on != self.poller.cmd.motor_enable or why != self._motor_why:
            if on != self.poller.cmd.motor_enable:
                self.get_logger().info(f"motor {'on' if on else 'off'}: {why}")
            self._motor_why = why
            self.poller.set_motor(on)
            self._wake.set()

    def _srv_reset(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        self.poller.request_reset()
        self._wake.set()
        res.success = True
        res.message = "RESET edge sent with the next command write (the PLC resets only with the e-stop chain closed)"
        return res

    def _srv_status(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        with self._lock:
            st = self.poller.status_dict()
        st["poll"] = self.timing_stats()
        st["requests"] = self.io.requests
        res.success = bool(st["connected"])
        res.message = json.dumps(st, default=str)
        return res

    # ------------------------------------------------------------------ the poll loop (own thread)
    def _clock_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def _loop(self) -> None:
        period = self.config.poll_period_s
        t_next = time.monotonic()
        while self._running:
            t0 = time.monotonic()
            self._lateness_s.append(t0 - t_next)

            with self._lock:
                out = self.poller.cycle(time.monotonic_ns(), self._clock_ns)
            self._outbox.put(out)
            self._duration_s.append(time.monotonic() - t0)
            t_next += period
            now = time.monotonic()
            if t_next < now - period:  # more than a period behind: start again from now (no burst)
                t_next = now
            self._wake.wait(max(0.0, t_next - now))
            if self._wake.is_set():
                self._wake.clear()
                t_next = time.monotonic()  # a motor command: write it now, the schedule follows

    def _publish_loop(self) -> None:
        while True:
            out = self._outbox.get()
            if out is None:
                return
            t0 = time.monotonic()
            self._publish(out)
            self._motor_status(force=False)
            self._publish_s.append(time.monotonic() - t0)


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
            if out.estop is not None:
                self._pub_estop.publish(Bool(data=out.estop))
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

    # ------------------------------------------------------------------ stop, diagnostics
    def stop(self) -> None:
        """Stop the poll loop, publish what is held, release the PLC's command block."""
        self._running = False
        self._wake.set()
        self._thread.join(timeout=2.0)
        with self._lock:
            out = self.poller.close()
        self._outbox.put(out)
        self._outbox.put(None)
        self._publisher.join(timeout=2.0)

    def timing_stats(self) -> dict[str, float]:
        late = np.asarray(self._lateness_s, dtype=np.float64)
        dur = np.asarray(self._duration_s, dtype=np.float64)
        pub = np.asarray(self._publish_s, dtype=np.float64)
        if late.size == 0 or dur.size == 0 or pub.size == 0:
            return {"cycles": 0.0}
        return {"cycles": float(late.size), "lateness_p50_s": float(np.percentile(late, 50)),
                "lateness_p99_s": float(np.percentile(late, 99)), "lateness_max_s": float(late.max()),
                "duration_p50_s": float(np.percentile(dur, 50)), "duration_p99_s": float(np.percentile(dur, 99)),
                "duration_max_s": float(dur.max()), "publish_p99_s": float(np.percentile(pub, 99)),
                "publish_max_s": float(pub.max())}


def _at_exit(node: DaqNode) -> None:
    node.stop()
    st = node.timing_stats()
    s = node.poller.status_dict()
    # stderr, not the logger: after an external shutdown the context (and rosout) is gone
    print(f"[daq] poll timing: {st.get('cycles', 0):.0f} cycles, lateness p50 {st.get('lateness_p50_s', 0) * 1e3:.2f} "
          f"ms, p99 {st.get('lateness_p99_s', 0) * 1e3:.2f} ms, max {st.get('lateness_max_s', 0) * 1e3:.1f} ms; "
          f"cycle p99 {st.get('duration_p99_s', 0) * 1e3:.2f} ms, max {st.get('duration_max_s', 0) * 1e3:.1f} ms "
          f"(publishing max {st.get('publish_max_s', 0) * 1e3:.1f} ms); "
          f"samples {s['samples']}, lost {s['lost_samples']}, gaps {s['stream_gaps']}, requests {node.io.requests}",
          file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    # own signals: the context is still up at exit, so the node can publish what it holds and release the PLC
    return run_node("daq", DaqNode, args=args, own_signals=True, on_exit=_at_exit,
                    config_errors=(ConfigError, CommonConfigError))


if __name__ == "__main__":
    raise SystemExit(main())
