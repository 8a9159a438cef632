"""``daq``: the device node -- the tester PLC over Modbus TCP in, the sensor topics out (thin: the
protocol, the ring accounting and the scaling are in ``rbt_driver.core.device``; docs/device.md).

Publishes (relative names; the same messages, stamps, rates and blocks as ``sim_plant``):
``sensors/roller_speed``, ``sensors/idler_speed`` (SpeedSamples), ``sensors/load_cell``
(ForceSamples), ``sensors/wheel_present`` (PresenceSwitch, on change and every
``daq.wheel_switch_publish_period_s``), all reliable + transient local depth 100, and
``emergency_stop`` (std_msgs/Bool, reliable + transient local depth 10: true while the PLC's
e-stop chain is open, its e-stop latch is set, or a PLC trip holds the motor off against the
motor-on command). Subscribes ``motor/command`` (MotorCommand, reliable + transient local depth 1):
the motor-enable bit of the command block the node writes to the PLC every poll cycle (with the
heartbeat); a new command wakes the poll loop at once.

Services (node-private): ``~/reset_latch`` (std_srvs/Trigger): a RESET edge to the PLC (clears
its e-stop latch and latched trips when the e-stop chain is closed); ``~/status`` (Trigger): the
device status as JSON in ``message`` (connection, ownership, lost samples, PLC state and trip
reason, poll timing).

Parameters: ``cell.<key>`` for every key of the cell configuration (read-only, required: the cell
file with ``--params-file``) and ``daq.<field>`` for every DaqConfig field (read-only; ``host``,
``port``, ``unit_id``, ``adc_gain_n_per_count`` and ``adc_zero_counts`` required: the device
file, e.g. ``rbt_driver/config/daq_emulator.yaml``). Bad parameters: exit 2.

The poll loop runs in its own thread at ``daq.poll_period_s`` (monotonic schedule: a late cycle
does not shift the next ones) and publishes from there. On SIGINT/SIGTERM the node publishes what
it holds, writes RELEASE to the PLC (motor off, command block given up) and exits 0; at exit it
prints the poll timing.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import deque
from dataclasses import fields
from typing import Any

import numpy as np
from rbt_common.cell import CellConfig, cell_from_tree
from rbt_common.errors import ConfigError as CommonConfigError
from rbt_tools.node_runner import run_node
from rbt_tools.params import descriptor
from rbt_tools.stamps import set_stamp
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from rbt_driver.core.daq_config import REQUIRED, SECTION, DaqConfig, daq_from_tree
from rbt_driver.core.device import DevicePoller, Level, Output, Stream
from rbt_driver.core.errors import ConfigError
from rbt_driver.core.modbus_io import ModbusTcpIO
from rbt_msgs.msg import ForceSamples, MotorCommand, PresenceSwitch, SpeedSamples

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
ESTOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: events logged at most this often per kind (a PLC that is down says so every reconnect attempt)
LOG_THROTTLE_S = 5.0
#: longest wait of the executor (signal latency)
SIGNAL_POLL_S = 0.1
#: poll timing samples kept (lateness, duration) for the status and the exit report
TIMING_KEEP = 100_000


class DaqNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("daq", **kwargs)
        self.cell = self._declare_cell()
        self.config = self._declare_daq()
        c, cfg = self.cell, self.config
        self.io = ModbusTcpIO(cfg.host, cfg.port, cfg.unit_id, cfg.request_timeout_s)
        self.poller = DevicePoller(c, cfg, self.io)
        self._pub = {
            Stream.ROLLER: self.create_publisher(SpeedSamples, "sensors/roller_speed", SENSOR_QOS),
            Stream.IDLER: self.create_publisher(SpeedSamples, "sensors/idler_speed", SENSOR_QOS),
            Stream.LOAD_CELL: self.create_publisher(ForceSamples, "sensors/load_cell", SENSOR_QOS),
        }
        self._pub_switch = self.create_publisher(PresenceSwitch, "sensors/wheel_present", SENSOR_QOS)
        self._pub_estop = self.create_publisher(Bool, "emergency_stop", ESTOP_QOS)
        self.create_subscription(MotorCommand, "motor/command", self._on_motor, LATCHED_QOS)
        self.create_service(Trigger, "~/reset_latch", self._srv_reset)
        self.create_service(Trigger, "~/status", self._srv_status)
        self._cpr = {Stream.ROLLER: c.roller_encoder_counts_per_rev, Stream.IDLER: c.idler_encoder_counts_per_rev}
        self._frame = {Stream.ROLLER: "roller", Stream.IDLER: "idler", Stream.LOAD_CELL: "load_cell"}
        self._logged: dict[str, float] = {}
        self._lateness_s: deque[float] = deque(maxlen=TIMING_KEEP)
        self._duration_s: deque[float] = deque(maxlen=TIMING_KEEP)
        self._lock = threading.Lock()  # the poller between the poll thread and the service callbacks
        self._wake = threading.Event()
        self._running = True
        self._thread = threading.Thread(target=self._loop, name="daq_poll", daemon=True)
        self._thread.start()
        # the executor's wait returns at least this often, so that SIGINT/SIGTERM (own handlers,
        # run between Python bytecodes of the main thread) stop the node promptly
        self.create_timer(SIGNAL_POLL_S, lambda: None)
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
    def _on_motor(self, msg: MotorCommand) -> None:
        self.poller.set_motor(bool(msg.enable))
        self._wake.set()
        self.get_logger().info(f"motor {'on' if msg.enable else 'off'} ({msg.reason})")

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
            self._publish(out)
            self._duration_s.append(time.monotonic() - t0)
            t_next += period
            now = time.monotonic()
            if t_next < now - period:  # more than a period behind: start again from now (no burst)
                t_next = now
            self._wake.wait(max(0.0, t_next - now))
            if self._wake.is_set():
                self._wake.clear()
                t_next = time.monotonic()  # a motor command: write it now, the schedule follows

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
        self._publish(out)

    def timing_stats(self) -> dict[str, float]:
        late = np.asarray(self._lateness_s, dtype=np.float64)
        dur = np.asarray(self._duration_s, dtype=np.float64)
        if late.size == 0:
            return {"cycles": 0.0}
        return {"cycles": float(late.size), "lateness_p50_s": float(np.percentile(late, 50)),
                "lateness_p99_s": float(np.percentile(late, 99)), "lateness_max_s": float(late.max()),
                "duration_p50_s": float(np.percentile(dur, 50)), "duration_p99_s": float(np.percentile(dur, 99)),
                "duration_max_s": float(dur.max())}


def _at_exit(node: DaqNode) -> None:
    node.stop()
    st = node.timing_stats()
    s = node.poller.status_dict()
    # stderr, not the logger: after an external shutdown the context (and rosout) is gone
    print(f"[daq] poll timing: {st.get('cycles', 0):.0f} cycles, lateness p50 {st.get('lateness_p50_s', 0) * 1e3:.2f} "
          f"ms, p99 {st.get('lateness_p99_s', 0) * 1e3:.2f} ms, max {st.get('lateness_max_s', 0) * 1e3:.1f} ms; "
          f"samples {s['samples']}, lost {s['lost_samples']}, gaps {s['stream_gaps']}, requests {node.io.requests}",
          file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    # own signals: the context is still up at exit, so the node can publish what it holds and release the PLC
    return run_node("daq", DaqNode, args=args, own_signals=True, on_exit=_at_exit,
                    config_errors=(ConfigError, CommonConfigError))


if __name__ == "__main__":
    raise SystemExit(main())
