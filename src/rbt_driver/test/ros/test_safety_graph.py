"""Safety through the real processes: plant (sim_plant with the cell's motor key), estimator, driver.

Every fault of docs/driver.md's fault table is produced as a user (or an accident) would produce
it -- a foreign publisher, a replayed command, a second controller, a killed process, a second
publisher on a sensor topic, a malicious test id -- and the rollers are judged on the simulator's
truth (``sim/truth``), the reactions on message stamps. The measured numbers are printed
(``pytest -s``) and written to the node-log folder (``measured.json``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[4]
CELL_YAML = REPO / "src/rbt_common/config/cells/paper_tester.yaml"
PLANT_MODEL_YAML = REPO / "src/rbt_sim_plant/config/plant/paper_plant.yaml"
DRIVER_YAML = REPO / "src/rbt_driver/config/driver.yaml"
NS = "/rbt"
#: the rollers count as at rest below this truth speed [rad/s]: a motor switched on for one block
#: (10 ms) from rest already reaches ~0.9 rad/s (88 rad/s^2), so 0.01 rad/s leaves no doubt
AT_REST_RAD_S = 0.01
#: how long the rollers are watched after a refused command [s] (100 plant blocks)
WATCH_S = 1.0
HEARTBEAT_TIMEOUT_S = 0.5  # the plant's default motor_heartbeat_timeout_s
ESTIMATE_TIMEOUT_S = 0.5  # driver.yaml
WATCHDOG_S = 1.0 / 200.0
MEASURED: dict[str, dict[str, float]] = {}


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass
class Cell:
    probe: Any
    client: Any
    procs: dict[str, Any]
    out: Path
    key: Path
    truth: list[Any] = field(default_factory=list)
    estimates: list[Any] = field(default_factory=list)
    status: list[Any] = field(default_factory=list)

    def start(self, name: str) -> None:
        from rbt_tools.testing import start_node

        if name == "estimator":
            self.procs[name] = start_node("rbt_estimator", "estimator", log_dir=self.out / "logs", namespace=NS,
                                          params_file=CELL_YAML, name=f"estimator-{time.monotonic_ns()}")
        elif name == "driver":
            self.procs[name] = start_node(
                "rbt_driver", "driver", ["--ros-args", "--params-file", str(CELL_YAML), "--params-file",
                                         str(DRIVER_YAML)], log_dir=self.out / "logs", namespace=NS,
                parameters={"motor_key_file": str(self.key), "results_dir": str(self.out / "results")},
                name=f"driver-{time.monotonic_ns()}")
        else:
            raise KeyError(name)

    def roller_speeds_after(self, t0_ns: int, seconds: float) -> np.ndarray:
        """The truth roller speeds of the samples stamped in [t0, t0 + seconds] (waits for them)."""
        end = t0_ns + round(seconds * 1e9)
        self.probe.wait_for(lambda: bool(self.truth) and _ns(self.truth[-1].header.stamp) > end, seconds + 10.0,
                            "sim/truth")
        return np.concatenate([np.asarray(m.roller_angular_velocity) for m in self.truth
                               if t0_ns <= _ns(m.header.stamp) <= end])

    def wait_at_rest(self) -> None:
        """Until the rollers have coasted to rest (the plant's coast-down drag: ~6 s from 12.6 rad/s)
        for 0.2 s of truth (the driver judges its own, slightly later, encoder blocks)."""
        def at_rest() -> bool:
            last = self.truth[-20:]
            return len(last) == 20 and all(float(np.max(np.abs(m.roller_angular_velocity))) < AT_REST_RAD_S
                                           for m in last)

        self.probe.wait_for(at_rest, 20.0, "the rollers at rest")

    def now_ns(self) -> int:
        return int(self.probe.node.get_clock().now().nanoseconds)


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory, workspace_built: Path, shm_guard: None) -> Iterator[Cell]:
    from rbt_common.motor_auth import write_key
    from rbt_driver.ros.cell_client import CellClient
    from rbt_tools.testing import GraphProbe, start_node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from rbt_msgs.msg import BrakeEstimate, CellState, MotorStatus, PlantTruth

    out = tmp_path_factory.mktemp("safety-graph")
    key = out / "motor.key"
    write_key(key)
    (out / "results").mkdir()
    plant = start_node("rbt_sim_plant", "sim_plant", log_dir=out / "logs", namespace=NS, params_file=CELL_YAML,
                       parameters={"plant_file": str(PLANT_MODEL_YAML), "scenario": "paper_100", "duration_s": 0.0,
                                   "motor_enabled_at_start": False, "use_scenario_brake": False, "seed": 11,
                                   "motor_key_file": str(key)})
    probe = GraphProbe(name="safety_graph_probe")
    c = Cell(probe, CellClient(probe.node, probe.spin_once, NS), {"plant": plant}, out, key)
    c.start("estimator")
    c.start("driver")
    qos = 5000
    probe.node.create_subscription(PlantTruth, f"{NS}/sim/truth", c.truth.append, qos)
    probe.node.create_subscription(BrakeEstimate, f"{NS}/estimate", c.estimates.append, qos)
    probe.node.create_subscription(MotorStatus, f"{NS}/motor/status", c.status.append, QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    try:
        cl = c.client
        cl.wait(lambda: bool(cl.states) and cl.states[-1].msg.wheel_present, 40.0, "the driver seeing the wheel")
        probe.wait_for(lambda: len(c.estimates) > 0, 30.0, "estimates")
        if cl.state == CellState.FAULT:  # a start-up sensor timeout on a loaded machine: clear it
            n = len(c.truth)
            probe.wait_for(lambda: len(c.truth) > n + 30, 10.0, "sensor blocks")
            assert cl.reset().success
        cl.wait(lambda: cl.state == CellState.IDLE, 10.0, "IDLE")
        yield c
    finally:
        (out / "logs" / "measured.json").write_text(json.dumps(MEASURED, indent=2))
        print("\nmeasured:", json.dumps(MEASURED, indent=2))
        probe.close()
        for name in ("driver", "estimator", "plant"):  # driver first: it latches motor off
            c.procs[name].stop()
        for name, p in c.procs.items():
            assert p.returncode == 0, f"{name} exited {p.returncode}:\n{p.log()[-3000:]}"


def _restore(c: Cell) -> None:
    """IDLE with the wheel on the rollers, the e-stop released, no alarm, the rollers at rest."""
    from rbt_msgs.msg import CellState

    cl = c.client
    cl.press_estop(False)
    cl.inject_fault("all", 0)
    cl.release_brake()
    cl.set_wheel(True)
    c.wait_at_rest()
    try:
        cl.wait(lambda: bool(cl.states) and cl.states[-1].msg.wheel_present and not cl.states[-1].msg.alarms, 10.0,
                "the wheel flag and no alarm")
    except Exception as exc:
        raise AssertionError(f"{exc}; alarms: {list(cl.states[-1].msg.alarms) if cl.states else None}") from exc
    if cl.state in (CellState.FAULT, CellState.EMERGENCY_STOP):
        res = cl.reset()
        assert res.success, res.message
    cl.wait(lambda: cl.state in (CellState.IDLE, CellState.STOPPED), 10.0, "IDLE or STOPPED")


#: the nodes subscribed to each motor topic in this graph
SUBSCRIBERS = {"motor/command": {"sim_plant", "estimator", "driver"}, "motor/heartbeat": {"sim_plant"},
               "motor/status": {"estimator", "driver"}}


def _publisher(c: Cell, topic: str, latched: bool = True) -> Any:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from rbt_msgs.msg import MotorCommand, MotorStatus

    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
    pub = c.probe.node.create_publisher(MotorStatus if topic == "motor/status" else MotorCommand, f"{NS}/{topic}",
                                        qos)

    def matched() -> bool:  # every subscriber node has discovered the new publisher
        nodes = {i.node_name for i in c.probe.node.get_subscriptions_info_by_topic(f"{NS}/{topic}")}
        return SUBSCRIBERS[topic] <= nodes and pub.get_subscription_count() >= len(nodes)

    c.probe.wait_for(matched, 10.0, f"the subscribers of {topic}")
    return pub


def _alarm_after(c: Cell, n_states: int, text: str, timeout_s: float = 5.0) -> Any:
    cl = c.client
    cl.wait(lambda: any(any(text in a for a in s.msg.alarms) for s in cl.states[n_states:]), timeout_s,
            f"an alarm {text!r}")
    return next(s for s in cl.states[n_states:] if any(text in a for a in s.msg.alarms))


# ----------------------------------------------------------------------------- foreign motor commands
@pytest.mark.parametrize("where", ["IDLE", "WAITING_FOR_WHEEL", "EMERGENCY_STOP"])
def test_a_foreign_enable_leaves_the_rollers_at_rest(cell: Cell, where: str) -> None:
    """``ros2 topic pub motor/command {enable: true}`` from another process, in each motor-off state."""
    from rbt_msgs.msg import CellState, MotorCommand

    cl = cell.client
    _restore(cell)
    if where == "WAITING_FOR_WHEEL":
        cl.set_wheel(False)
        cl.wait(lambda: cl.state == CellState.WAITING_FOR_WHEEL, 5.0, where)
    elif where == "EMERGENCY_STOP":
        cl.press_estop(True)
        cl.wait(lambda: cl.state == CellState.EMERGENCY_STOP, 5.0, where)
    pub = _publisher(cell, "motor/command")
    n_states, n_status = len(cl.states), len(cell.status)
    m = MotorCommand()
    m.enable, m.reason = True, "foreign tool"
    t_pub = cell.now_ns()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_pub, 1_000_000_000)
    pub.publish(m)
    try:
        w = cell.roller_speeds_after(t_pub, WATCH_S)
        assert np.max(np.abs(w)) < AT_REST_RAD_S, f"the rollers moved: {np.max(np.abs(w)):.3f} rad/s"
        state = _alarm_after(cell, n_states, "foreign motor command")
        assert cl.state == getattr(CellState, where)  # the state is unchanged, the motor off
        # the plant refused it and says so on motor/status
        cell.probe.wait_for(lambda: any(s.refused > 0 and "no controller session" in s.last_refused
                                        for s in cell.status[n_status:]), 5.0, "the refusal on motor/status")
        # and the driver re-asserted its "off"
        assert any(not x.msg.enable and x.msg.reason.startswith("re-asserted") for x in cl.motor)
        MEASURED[f"foreign_enable_{where}"] = {
            "published_to_alarm_state_ms": (_ns(state.msg.header.stamp) - t_pub) * 1e-6,
            "max_roller_speed_rad_s": float(np.max(np.abs(w)))}
    finally:
        cell.probe.node.destroy_publisher(pub)
    _restore(cell)


def test_a_replayed_and_a_forged_command_and_a_second_controller_session_are_refused(cell: Cell) -> None:
    """The driver's own "on" of a calibration run, recorded and replayed later; a copy of its session
    id with the next sequence but no key; a second controller signing with the cell's key."""
    from rbt_common.motor_auth import Kind, MotorSigner, read_key

    from rbt_msgs.msg import CellState, MotorCommand

    cl = cell.client
    _restore(cell)
    cl.set_wheel(False)
    cl.wait(lambda: cl.state == CellState.WAITING_FOR_WHEEL, 5.0, "WAITING_FOR_WHEEL")
    n_motor = len(cl.motor)
    assert cl.calibrate().success
    cl.wait(lambda: any(m.msg.enable for m in cl.motor[n_motor:]), 5.0, "the calibration's motor on")
    recorded = next(m.msg for m in cl.motor[n_motor:] if m.msg.enable)
    cl.wait_state(CellState.STOPPED, timeout_s=20.0, since=len(cl.states) - 1)
    cell.wait_at_rest()
    pub = _publisher(cell, "motor/command")
    hb = _publisher(cell, "motor/heartbeat", latched=False)
    try:
        tries = {
            "replay": recorded,  # the same message again: its sequence is not new
        }
        forged = MotorCommand()
        forged.enable, forged.reason = True, "forged"
        forged.session, forged.sequence, forged.auth = recorded.session, int(recorded.sequence) + 1000, "00" * 32
        tries["forged"] = forged
        second = MotorSigner(read_key(cell.key))  # a second controller with the cell's own key
        s = second.next(Kind.COMMAND, True)
        other = MotorCommand()
        other.enable, other.reason = True, "second controller"
        other.session, other.sequence, other.auth = s.session, s.sequence, s.auth
        tries["second_controller"] = other
        for name, msg in tries.items():
            n_status, n_states = len(cell.status), len(cl.states)
            t_pub = cell.now_ns()
            pub.publish(msg)
            if name == "second_controller":  # it keeps its session alive with signed heartbeats
                for _ in range(10):
                    h = second.next(Kind.HEARTBEAT, True)
                    hm = MotorCommand()
                    hm.enable, hm.reason, hm.session, hm.sequence, hm.auth = True, "hb", h.session, h.sequence, h.auth
                    hb.publish(hm)
                    cl.spin_for(0.05)
            w = cell.roller_speeds_after(t_pub, WATCH_S)
            assert np.max(np.abs(w)) < AT_REST_RAD_S, f"{name}: the rollers moved ({np.max(np.abs(w)):.3f} rad/s)"
            want = {"replay": "a replay", "forged": "not signed with the cell's session key",
                    "second_controller": "holds the motor"}[name]
            cell.probe.wait_for(lambda w=want, n=n_status: any(w in x.last_refused for x in cell.status[n:]), 5.0,
                                f"{name} refused on motor/status")
            state = _alarm_after(cell, n_states, "foreign motor command")
            MEASURED[f"refused_{name}"] = {"published_to_alarm_state_ms": (_ns(state.msg.header.stamp) - t_pub) * 1e-6,
                                           "max_roller_speed_rad_s": float(np.max(np.abs(w)))}
        assert cell.status[-1].session == recorded.session  # the first controller still holds the motor
    finally:
        cell.probe.node.destroy_publisher(pub)
        cell.probe.node.destroy_publisher(hb)
    _restore(cell)


def test_a_second_driver_process_beside_the_first(cell: Cell) -> None:
    """A second controller process (same namespace, the cell's key): both see the alarm, the second
    cannot move the rollers, the first keeps the motor."""
    from rbt_driver.ros.cell_client import CellClient
    from rbt_tools.testing import start_node

    from rbt_msgs.msg import CellState

    cl = cell.client
    _restore(cell)
    cl.set_wheel(False)
    cl.wait(lambda: cl.state == CellState.WAITING_FOR_WHEEL, 5.0, "WAITING_FOR_WHEEL")
    holder = cell.status[-1].session
    n_states = len(cl.states)
    second = start_node("rbt_driver", "driver", ["--ros-args", "--params-file", str(CELL_YAML), "--params-file",
                                                 str(DRIVER_YAML), "-r", "__node:=driver2"],
                        log_dir=cell.out / "logs", namespace=NS, parameters={"motor_key_file": str(cell.key)},
                        name="driver2")
    try:
        c2 = CellClient(cell.probe.node, cell.probe.spin_once, NS)
        _alarm_after(cell, n_states, "publishers on motor/command", timeout_s=30.0)
        # the second one's view: the motor is held by another session
        cl.wait(lambda: bool(c2.states) and any("held by another controller session" in a
                                                  for s in c2.states for a in s.msg.alarms), 30.0,
                "the second driver's alarm")
        t0 = cell.now_ns()
        res = c2.trigger("driver2/calibrate")
        # refused: by the alarm, or (when its streams are younger than the check) by liveness
        assert not res.success and ("alarm" in res.message or "has not reported yet" in res.message), res.message
        w = cell.roller_speeds_after(t0, WATCH_S)
        assert np.max(np.abs(w)) < AT_REST_RAD_S
        assert cell.status[-1].session == holder
        # the first refuses motion as long as the second publishes on motor/command
        res = cl.calibrate()
        assert not res.success and "publishers on motor/command" in res.message
    finally:
        assert second.stop() == 0, second.log()[-3000:]
    _restore(cell)


def test_motor_status_on_while_commanded_off_is_a_fault(cell: Cell) -> None:
    """A motor that reports "on" while the controller commands off (a welded contactor): FAULT,
    the off re-asserted, an alarm."""
    from rbt_common.motor_auth import Kind, read_key, sign

    from rbt_msgs.msg import CellState, MotorStatus

    cl = cell.client
    _restore(cell)
    pub = _publisher(cell, "motor/status")

    key = read_key(cell.key)

    def reflects_the_last_command() -> bool:  # the report the driver judges: its last command taken
        st = cell.status[-1] if cell.status else None
        own = [x.msg.sequence for x in cl.motor if st is not None and x.msg.session == st.session
               and x.msg.auth == sign(key, Kind.COMMAND, x.msg.session, x.msg.sequence, x.msg.enable)]
        return st is not None and bool(own) and st.command_sequence == max(own)

    cl.wait(reflects_the_last_command, 10.0, "a motor/status that reflects the driver's last command")
    n_states, n_motor = len(cl.states), len(cl.motor)
    real = cell.status[-1]
    m = MotorStatus()  # the real report (it reflects the driver's last command), but the motor on
    m.on, m.commanded, m.reason = True, False, "contactor welded"
    m.session, m.command_sequence, m.refused = real.session, real.command_sequence, real.refused
    t_pub = cell.now_ns()
    pub.publish(m)
    try:
        state = cl.wait_state(CellState.FAULT, timeout_s=5.0, since=n_states)
        assert "motor on (motor/status: contactor welded)" in state.reason
        cl.wait(lambda: any(not x.msg.enable and "re-asserted" in x.msg.reason for x in cl.motor[n_motor:]), 5.0,
                "the off re-asserted")
        MEASURED["motor_status_on_while_off"] = {"published_to_fault_ms": (_ns(state.header.stamp) - t_pub) * 1e-6}
    finally:
        cell.probe.node.destroy_publisher(pub)
    _restore(cell)


def test_a_foreign_command_during_a_test_is_refused_and_the_test_ends_in_fault(cell: Cell) -> None:
    """In motion the foreign command (here an "off" that would cut a test short, and an "on") changes
    nothing at the plant; the driver sees it and stops the test (an alarm in motion is a FAULT)."""
    from rbt_msgs.msg import CellState, MotorCommand

    cl = cell.client
    _restore(cell)
    n = len(cl.states)
    assert cl.start_test("foreign-in-test", 0).accepted
    cl.wait_state(CellState.TESTING, timeout_s=20.0, since=n)
    pub = _publisher(cell, "motor/command")
    i, n_status = len(cl.states), len(cell.status)
    m = MotorCommand()
    m.enable, m.reason = True, "foreign tool"
    t_pub = cell.now_ns()
    pub.publish(m)
    try:
        state = cl.wait_state(CellState.FAULT, timeout_s=5.0, since=i)
        # either detection path may come first: the foreign command itself, or the plant's report that it
        # refused a command that is not this controller's
        assert state.reason.startswith(("alarm: foreign motor command", "alarm: the motor refused commands")), \
            state.reason
        assert not state.motor_on
        cell.probe.wait_for(lambda: any("no controller session" in x.last_refused for x in cell.status[n_status:]),
                            5.0, "the refusal on motor/status")
        MEASURED["foreign_enable_TESTING"] = {"published_to_fault_ms": (_ns(state.header.stamp) - t_pub) * 1e-6}
    finally:
        cell.probe.node.destroy_publisher(pub)
    _restore(cell)


# ----------------------------------------------------------------------------- liveness before motion
def test_start_test_after_the_estimator_was_killed_is_refused(cell: Cell) -> None:
    import signal

    from rbt_msgs.msg import CellState

    cl = cell.client
    _restore(cell)
    est = cell.procs["estimator"]
    est.send(signal.SIGKILL)
    try:
        est.wait(10.0)
        cl.spin_for(ESTIMATE_TIMEOUT_S + 0.2)  # longer than the estimate stream's limit
        n_est = len(cell.estimates)  # (the last ones in flight have arrived by now)
        cl.spin_for(0.2)
        assert len(cell.estimates) == n_est  # the estimator is gone
        t0 = cell.now_ns()
        res = cl.start_test("no-estimator", 0)
        assert not res.accepted and "estimate silent" in res.message, res.message
        cl.set_wheel(False)
        cl.wait(lambda: cl.state == CellState.WAITING_FOR_WHEEL, 5.0, "WAITING_FOR_WHEEL")
        res = cl.calibrate()
        assert not res.success and "estimate silent" in res.message
        cl.emergency_stop()  # a reset (out of EMERGENCY_STOP) is refused too
        cl.press_estop(False)
        res = cl.reset()
        assert not res.success and "estimate silent" in res.message
        w = cell.roller_speeds_after(t0, WATCH_S)
        assert np.max(np.abs(w)) < AT_REST_RAD_S
    finally:
        cell.start("estimator")
        n_est = len(cell.estimates)
        cell.probe.wait_for(lambda: len(cell.estimates) > n_est + 50, 40.0, "estimates again")
    _restore(cell)


def test_the_estimator_killed_during_a_test_stops_the_motor(cell: Cell) -> None:
    import re
    import signal

    from rbt_msgs.msg import CellState

    cl = cell.client
    _restore(cell)
    n = len(cl.states)
    assert cl.start_test("estimator-dies", 0).accepted
    cl.wait_state(CellState.TESTING, timeout_s=20.0, since=n)
    i = len(cl.states)
    est = cell.procs["estimator"]
    t_kill = cell.now_ns()
    est.send(signal.SIGKILL)
    try:
        est.wait(10.0)
        state = cl.wait_state(CellState.FAULT, timeout_s=5.0, since=i)
    finally:
        cell.start("estimator")
        n_est = len(cell.estimates)
        cell.probe.wait_for(lambda: len(cell.estimates) > n_est + 50, 40.0, "estimates again")
    off = next(x.msg for x in cl.motor if not x.msg.enable and _ns(x.msg.header.stamp) >= _ns(state.header.stamp))
    kill_to_fault_s = (_ns(state.header.stamp) - t_kill) * 1e-9
    m = re.search(r"estimate silent for (\d+) ms > (\d+) ms", state.reason)
    MEASURED["estimator_killed_in_test"] = {
        "kill_to_fault_ms": kill_to_fault_s * 1e3,
        "silence_at_detection_ms": float(m.group(1)) if m else float("nan"),
        "fault_to_motor_command_ms": (_ns(off.header.stamp) - _ns(state.header.stamp)) * 1e-6,
        "detected_as_estimate_silence": float(m is not None)}
    # Either the estimate stream's limit (0.5 s, driver.yaml) passes, or -- seen on this machine --
    # the plant's publications stall ~0.25 s right after a subscriber process was SIGKILLed (Fast DDS
    # writing to the dead one) and the sensors' own timeout (0.25 s) trips first: the motor stops
    # either way. The driver judges on 200 Hz ticks (501-503 ms measured idle); a driver that is not
    # scheduled judges late by its stall (up to ~0.12 s seen on the loaded 2-core machine).
    assert m is not None or "sensor timeout" in state.reason, state.reason
    if m is not None:
        assert int(m.group(2)) == 500 and 500 < int(m.group(1)) <= 650, MEASURED["estimator_killed_in_test"]
    assert kill_to_fault_s <= 0.5 + 0.15, MEASURED["estimator_killed_in_test"]
    assert (_ns(off.header.stamp) - _ns(state.header.stamp)) * 1e-9 <= WATCHDOG_S
    _restore(cell)


def test_a_dead_load_cell_in_a_test_stops_the_motor_on_the_flagged_estimate(cell: Cell) -> None:
    """The estimator flags its estimates SENSOR_TIMEOUT once the load cell is silent for its
    partner timeout (0.1 s): the driver stops the motor on that estimate, before its own 0.25 s."""
    from rbt_msgs.msg import CellState

    cl = cell.client
    _restore(cell)
    n = len(cl.states)
    assert cl.start_test("load-cell-dies", 0).accepted
    cl.wait_state(CellState.TESTING, timeout_s=20.0, since=n)
    i = len(cl.states)
    res = cl.inject_fault("load_cell", 1)  # DEAD
    assert res.success
    k_dead = int(res.message.split("from sample ")[1].split()[0])
    state = cl.wait_state(CellState.FAULT, timeout_s=5.0, since=i)
    t_dead = next(_ns(m.header.stamp) + round((k_dead - int(m.first_index)) * m.sample_period * 1e9)
                  for m in cell.truth if int(m.first_index) <= k_dead < int(m.first_index) + len(m.slip))
    MEASURED["load_cell_dies_in_test"] = {"first_dead_sample_to_fault_ms": (_ns(state.header.stamp) - t_dead) * 1e-6,
                                         "reason_is_the_flagged_estimate": float("SENSOR_TIMEOUT" in state.reason)}
    assert "SENSOR_TIMEOUT" in state.reason or "load_cell silent" in state.reason, state.reason
    assert (_ns(state.header.stamp) - t_dead) * 1e-9 <= 0.25 + 0.05, MEASURED["load_cell_dies_in_test"]
    _restore(cell)


# ----------------------------------------------------------------------------- foreign sensor stream
def test_a_second_publisher_on_roller_speed_is_flagged_and_never_takes_the_estimates_over(cell: Cell) -> None:
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rbt_msgs.msg import SpeedSamples

    cl = cell.client
    _restore(cell)
    pub = cell.probe.node.create_publisher(SpeedSamples, f"{NS}/sensors/roller_speed",
                                           QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    cell.probe.wait_for(lambda: pub.get_subscription_count() >= 2, 10.0, "the estimator and driver")
    n_states, n_est = len(cl.states), len(cell.estimates)
    base = cell.truth[-1]
    k0 = int(base.first_index) + 10_000  # 10 s ahead, as in the probe that found the fault
    t_start = cell.now_ns()
    k = 0
    try:
        while cell.now_ns() - t_start < 3e9:  # 3 s at ~100 blocks/s
            m = SpeedSamples()
            stamp = cell.now_ns()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            m.header.frame_id = "roller"
            m.first_index, m.sample_period = k0 + 10 * k, 0.001
            m.angular_velocity = [20.0] * 10
            m.count = [10**6 + 10 * (k0 + 10 * k) + j for j in range(10)]
            m.counts_per_revolution = 4096
            pub.publish(m)
            k += 1
            cl.spin_for(0.01)
        state = _alarm_after(cell, n_states, "sensors/roller_speed")
        # the estimates of the real stream never stopped: no gap in their stamps above two blocks
        st = np.array([_ns(m.header.stamp) for m in cell.estimates[n_est:]], dtype=np.int64)
        st = st[st >= t_start - 100_000_000]
        gap_s = float(np.max(np.diff(st))) * 1e-9
        flagged = sum(bool(int(m.status) & 4096) for m in cell.estimates[n_est:])
        MEASURED["foreign_roller_stream"] = {"first_foreign_block_to_alarm_state_ms": (_ns(state.msg.header.stamp)
                                                                                       - t_start) * 1e-6,
                                             "longest_estimate_gap_ms": gap_s * 1e3,
                                             "estimates_flagged_stream_conflict": float(flagged),
                                             "foreign_blocks_sent": float(k)}
        # (the estimator alone was seen 0.43 s late on a loaded 2-core machine; the fault was ~8 s)
        assert gap_s <= ESTIMATE_TIMEOUT_S, MEASURED["foreign_roller_stream"]
        assert flagged > 0
        # the real rollers' speed in the estimates (at rest), never the foreign 20 rad/s
        w = np.concatenate([np.asarray(m.roller_angular_velocity) for m in cell.estimates[n_est:]])
        assert np.nanmax(np.abs(w)) < 1.0
        res = cl.start_test("on-a-foreign-stream", 0)
        assert not res.accepted and "roller_speed" in res.message
        assert "foreign to the stream dropped" in cell.procs["estimator"].log()  # logged
    finally:
        cell.probe.node.destroy_publisher(pub)
    _restore(cell)


# ----------------------------------------------------------------------------- a dead controller
def test_a_killed_driver_stops_the_motor_within_the_heartbeat_timeout(cell: Cell) -> None:
    import signal

    from rbt_msgs.msg import CellState

    cl = cell.client
    _restore(cell)
    n = len(cl.states)
    assert cl.start_test("driver-dies", 0).accepted
    cl.wait_state(CellState.TESTING, timeout_s=20.0, since=n)
    drv = cell.procs["driver"]
    n_status = len(cell.status)
    t_kill = cell.now_ns()
    drv.send(signal.SIGKILL)  # no "motor off" latched: only the heartbeat tells
    drv.wait(10.0)
    try:
        _heartbeat_stop_measured(cell, t_kill, n_status)
    finally:
        cell.start("driver")  # a new session takes the motor once the old one is stale
    n_states = len(cl.states)
    cl.wait(lambda: len(cl.states) > n_states, 40.0, "the new driver's state")
    _restore(cell)


def _heartbeat_stop_measured(cell: Cell, t_kill: int, n_status: int) -> None:
    cell.probe.wait_for(lambda: any(not s.on and "heartbeat lost" in s.reason for s in cell.status[n_status:]), 5.0,
                        "the plant stopping the motor")
    n_truth = len(cell.truth)

    def torque_off_ns() -> int | None:
        for m in cell.truth[max(0, n_truth - 300):]:  # from 3 s of blocks before the report on
            t0 = _ns(m.header.stamp)
            for j, v in enumerate(np.asarray(m.motor_torque).tolist()):
                t = t0 + round(j * m.sample_period * 1e9)
                if t >= t_kill and v == 0.0:
                    return t
        return None

    cell.probe.wait_for(lambda: torque_off_ns() is not None, 5.0, "motor torque 0 in sim/truth")
    off = torque_off_ns()
    assert off is not None
    MEASURED["driver_killed_in_test"] = {"kill_to_motor_torque_zero_ms": (off - t_kill) * 1e-6}
    # the heartbeat timeout (0.5 s) after the last heartbeat (<= 50 ms before the kill), plus the
    # plant's block (10 ms) and its lateness on a loaded machine
    assert (off - t_kill) * 1e-9 <= HEARTBEAT_TIMEOUT_S + 0.15, MEASURED["driver_killed_in_test"]


# ----------------------------------------------------------------------------- files, coast-down
def test_unsafe_and_repeated_test_ids_are_refused_and_nothing_is_written_outside(cell: Cell) -> None:
    from rbt_msgs.msg import CellState

    cl = cell.client
    _restore(cell)
    before = {p for p in cell.out.parent.rglob("*")}
    for bad in ("../x", "../../escape", str(cell.out / "abs"), "a/b"):
        res = cl.start_test(bad, 0)
        assert not res.accepted and "is not allowed" in res.message, res.message
    n = len(cl.states)
    assert cl.start_test("ok-1", 0).accepted
    cl.wait_state(CellState.TESTING, timeout_s=20.0, since=n)
    assert cl.stop().success
    record = cell.out / "results" / "ok-1.json"
    cell.probe.wait_for(record.exists, 10.0, "the result record")
    text = record.read_text()
    res = cl.start_test("ok-1", 0)
    assert not res.accepted and "already used" in res.message
    assert record.read_text() == text  # never replaced
    after = {p for p in cell.out.parent.rglob("*")}
    new = {p for p in after - before if "logs" not in p.parts}
    assert new == {record}, sorted(map(str, new))
    assert json.loads(text)["test_id"] == "ok-1"
    _restore(cell)


def test_a_second_calibration_in_a_session_works_after_the_coast_down(cell: Cell) -> None:
    from rbt_msgs.msg import CellState

    cl = cell.client
    _restore(cell)
    cl.set_wheel(False)
    cl.wait(lambda: cl.state == CellState.WAITING_FOR_WHEEL, 5.0, "WAITING_FOR_WHEEL")

    def run_complete(since: int) -> Any:
        cl.wait(lambda: any("calibration run complete" in x.msg.reason for x in cl.states[since:]), 20.0,
                "the calibration run complete")
        return next(x.msg for x in cl.states[since:] if "calibration run complete" in x.msg.reason)

    n = len(cl.states)
    assert cl.calibrate().success
    t_stopped = _ns(run_complete(n).header.stamp)
    res = cl.calibrate()  # right after the first run: refused, the rollers still turn
    assert not res.success and "rollers turning" in res.message
    n = len(cl.states)
    cl.wait(lambda: cl.calibrate().success, 20.0, "the calibration accepted once at rest")
    MEASURED["coast_down"] = {"stop_to_second_calibration_accepted_s": (cell.now_ns() - t_stopped) * 1e-9}
    run_complete(n)
    # the paper's drive (9.91 kg m^2) from 12.7 rad/s under the 20 N m coast-down drag: rest 6.3 s
    # after the switch-off, below the 0.3 rad/s standstill threshold 0.15 s earlier; retried every
    # service round trip (a few ms), the rollers were measured at rest by the driver's block means
    assert 5.5 <= MEASURED["coast_down"]["stop_to_second_calibration_accepted_s"] <= 7.5, MEASURED["coast_down"]
    _restore(cell)
