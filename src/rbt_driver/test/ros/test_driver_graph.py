"""Fault injection through the real graph: plant (sim_plant, its brake API as the vehicle), estimator, driver.

One graph serves the module; every test starts from IDLE with the wheel on the rollers and ends by
restoring it. Each fault must end in the right state with the motor off within one block period
(10 ms) of detection, and the reason published. Latencies are measured from message stamps:
``cell/state`` is stamped with the receive time of the event that caused the transition (the
detection), ``motor/command`` with its publish time, sensor blocks with their first sample time.
The measured numbers are printed (``pytest -s``) and written to the node-log folder.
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
BLOCK_S = 0.010  # 10 samples at 1 kHz (paper_tester.yaml)
SENSOR_TIMEOUT_S = 0.25  # driver.yaml
WATCHDOG_S = 1.0 / 200.0  # driver's watchdog_rate_hz
MEASURED: dict[str, dict[str, float]] = {}


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass
class Graph:
    probe: Any
    cell: Any
    procs: list[Any]
    log_dir: Path
    estimates: list[Any] = field(default_factory=list)
    load_cell: list[Any] = field(default_factory=list)
    presence: list[Any] = field(default_factory=list)
    truth: list[Any] = field(default_factory=list)


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory, workspace_built: Path, shm_guard: None) -> Iterator[Graph]:
    from rbt_driver.ros.cell_client import CellClient
    from rbt_tools.testing import GraphProbe, start_node

    from rbt_msgs.msg import BrakeEstimate, ForceSamples, PlantTruth, PresenceSwitch

    log_dir = tmp_path_factory.mktemp("driver-graph-logs")
    procs = [
        start_node("rbt_sim_plant", "sim_plant", log_dir=log_dir, namespace=NS, params_file=CELL_YAML,
                   parameters={"plant_file": str(PLANT_MODEL_YAML), "scenario": "paper_100", "duration_s": 0.0,
                               "motor_enabled_at_start": False, "use_scenario_brake": False, "seed": 6}),
        start_node("rbt_estimator", "estimator", log_dir=log_dir, namespace=NS, params_file=CELL_YAML),
        start_node("rbt_driver", "driver", ["--ros-args", "--params-file", str(CELL_YAML), "--params-file",
                                            str(DRIVER_YAML)], log_dir=log_dir, namespace=NS),
    ]
    probe = GraphProbe(name="driver_graph_probe")
    g = Graph(probe, CellClient(probe.node, probe.spin_once, NS), procs, log_dir)

    def keep(sink: list[Any]) -> Any:
        return sink.append

    qos = 5000  # the probe must not lose blocks while the test process is busy
    probe.node.create_subscription(BrakeEstimate, f"{NS}/estimate", keep(g.estimates), qos)
    probe.node.create_subscription(ForceSamples, f"{NS}/sensors/load_cell", keep(g.load_cell), qos)
    probe.node.create_subscription(PresenceSwitch, f"{NS}/sensors/wheel_present", keep(g.presence), qos)
    probe.node.create_subscription(PlantTruth, f"{NS}/sim/truth", keep(g.truth), qos)
    try:
        from rbt_msgs.msg import CellState

        g.cell.wait(lambda: bool(g.cell.states) and g.cell.states[-1].msg.wheel_present, 40.0,
                    "the driver seeing the wheel")
        probe.wait_for(lambda: len(g.estimates) > 0, 30.0, "estimates")
        if g.cell.state == CellState.FAULT:
            # processes starting on a loaded machine can pause the plant for longer than the sensor
            # timeout: a FAULT during start-up is correct; clear it once the sensors flow
            n = len(g.load_cell)
            probe.wait_for(lambda: len(g.load_cell) > n + 30, 10.0, "sensor blocks")
            assert g.cell.reset().success
        g.cell.wait(lambda: g.cell.state == CellState.IDLE, 10.0, "IDLE")
        yield g
    finally:
        (log_dir / "measured.json").write_text(json.dumps(MEASURED, indent=2))
        print("\nmeasured:", json.dumps(MEASURED, indent=2))
        probe.close()
        for p in reversed(procs):  # driver first: it latches motor off
            p.stop()
        for p in procs:
            assert p.returncode == 0, f"{p.executable} exited {p.returncode}:\n{p.log()[-3000:]}"


def _restore(g: Graph) -> None:
    """Back to IDLE (or STOPPED) with the wheel on the rollers, no faults, e-stop released, brake released."""
    from rbt_msgs.msg import CellState

    c = g.cell
    c.press_estop(False)
    c.inject_fault("all", 0)
    c.release_brake()
    c.set_wheel(True)
    n_lc, n_pres = len(g.load_cell), len(g.presence)
    g.probe.wait_for(lambda: len(g.load_cell) > n_lc + 5 and len(g.presence) > n_pres, 5.0, "sensors flowing")
    if c.state in (CellState.FAULT, CellState.EMERGENCY_STOP):
        c.wait(lambda: c.states[-1].msg.wheel_present, 5.0, "the wheel flag")
        # a reset needs live and plausible streams: the estimator's blocks flagged while a sensor
        # was dead may still be arriving (it lags the sensors by up to a few hundred ms under load)
        deadline = time.monotonic() + 5.0
        res = c.reset()
        while not res.success and "not ready for motion" in res.message and time.monotonic() < deadline:
            c.spin_for(0.1)
            res = c.reset()
        assert res.success, res.message
    c.wait(lambda: c.state in (CellState.IDLE, CellState.STOPPED) and c.states[-1].msg.wheel_present, 10.0,
           "IDLE or STOPPED with the wheel")


def _start(g: Graph, test_id: str, mode: int = 0) -> int:
    """Start a test and wait until TESTING; returns the index of the TESTING state message."""
    from rbt_msgs.msg import CellState

    c = g.cell
    n = len(c.states)
    res = c.start_test(test_id, mode)
    assert res.accepted, res.message
    c.wait_state(CellState.TESTING, timeout_s=20.0, since=n)
    # (later states may already have arrived: return the TESTING message's own index)
    return next(k for k in range(n, len(c.states)) if c.states[k].msg.state == CellState.TESTING)


def _motor_off_after(g: Graph, since_state: int) -> tuple[Any, Any]:
    """(the first state message after index since_state with the motor off, its motor command)."""
    c = g.cell
    c.wait(lambda: any(not s.msg.motor_on for s in c.states[since_state + 1:]), 5.0, "a motor-off state")
    state = next(s.msg for s in c.states[since_state + 1:] if not s.msg.motor_on)
    t = _ns(state.header.stamp)

    def cmds() -> list[Any]:
        return [m.msg for m in c.motor if not m.msg.enable and _ns(m.msg.header.stamp) >= t]

    c.wait(lambda: bool(cmds()), 5.0, "the motor-off command")
    return state, cmds()[0]


def _reaction_s(state: Any, cmd: Any) -> float:
    return (_ns(cmd.header.stamp) - _ns(state.header.stamp)) * 1e-9


def _plant_motor_off(g: Graph, cmd: Any) -> float:
    """Time from the motor command to the first truth sample with zero motor torque [s]."""
    t_cmd = _ns(cmd.header.stamp)
    g.probe.wait_for(lambda: bool(g.truth) and _ns(g.truth[-1].header.stamp) > t_cmd + 300_000_000, 5.0,
                     "truth after the motor command")
    for m in g.truth:
        t0 = _ns(m.header.stamp)
        tq = np.asarray(m.motor_torque)
        for i, v in enumerate(tq.tolist()):
            t = t0 + round(i * m.sample_period * 1e9)
            if t >= t_cmd and v == 0.0:
                return (t - t_cmd) * 1e-9
    raise AssertionError("the plant's motor torque never went to zero")


def _check_motor_off(g: Graph, name: str, state: Any, cmd: Any, extra: dict[str, float] | None = None) -> None:
    reaction = _reaction_s(state, cmd)
    plant = _plant_motor_off(g, cmd)
    MEASURED[name] = {"driver_reaction_ms": reaction * 1e3, "plant_motor_off_after_command_ms": plant * 1e3,
                      **(extra or {})}
    # the driver acts in the callback of the detecting event: well inside one block period
    assert 0.0 <= reaction <= BLOCK_S, MEASURED[name]
    # the plant applies a command from its next block on (blocks are computed at their first sample
    # time, ~10 ms); a plant running late on a loaded machine adds its lateness: reported, bounded
    # loosely here (the plant's timing is not the driver's)
    assert plant <= 0.25, MEASURED[name]
    assert not state.motor_on and state.reason


# ----------------------------------------------------------------------------- refused commands
def test_a_test_without_wheel_is_refused(graph: Graph) -> None:
    from rbt_msgs.msg import CellState

    c = graph.cell
    _restore(graph)
    c.set_wheel(False)
    c.wait(lambda: c.state == CellState.WAITING_FOR_WHEEL, 5.0, "WAITING_FOR_WHEEL")
    n_motor = len(c.motor)
    res = c.start_test("no-wheel", 0)
    assert not res.accepted and "no wheel on the rollers" in res.message
    assert c.state == CellState.WAITING_FOR_WHEEL
    assert all(not m.msg.enable for m in c.motor[n_motor:])
    _restore(graph)


def test_a_calibration_with_the_wheel_is_refused(graph: Graph) -> None:
    from rbt_msgs.msg import CellState

    c = graph.cell
    _restore(graph)
    n_motor = len(c.motor)
    res = c.calibrate()
    assert not res.success and "a wheel is detected" in res.message
    assert c.state == CellState.IDLE
    assert all(not m.msg.enable for m in c.motor[n_motor:])


# ----------------------------------------------------------------------------- faults mid-test
def test_emergency_stop_service(graph: Graph) -> None:
    from rbt_msgs.msg import CellState

    c = graph.cell
    _restore(graph)
    i = _start(graph, "estop-service")
    t_call = time.monotonic_ns()
    assert c.emergency_stop().success
    state, cmd = _motor_off_after(graph, i)
    assert state.state == CellState.EMERGENCY_STOP and state.reason == "emergency stop (service): motor off"
    _check_motor_off(graph, "emergency_stop_service", state, cmd,
                     {"call_to_state_received_ms": (c.states[-1].recv_ns - t_call) * 1e-6})
    c.wait(lambda: bool(c.results) and c.results[-1].msg.test_id == "estop-service", 5.0, "the test result")
    assert c.results[-1].msg.cutoff_reason == state.reason
    _restore(graph)


def test_emergency_stop_topic_needs_release_before_reset(graph: Graph) -> None:
    from rbt_msgs.msg import CellState

    c = graph.cell
    _restore(graph)
    i = _start(graph, "estop-topic")
    c.press_estop(True)
    state, cmd = _motor_off_after(graph, i)
    assert state.state == CellState.EMERGENCY_STOP and "emergency stop (topic)" in state.reason
    _check_motor_off(graph, "emergency_stop_topic", state, cmd)
    res = c.reset()
    assert not res.success and "still pressed" in res.message
    _restore(graph)


def test_wheel_leaves_mid_test(graph: Graph) -> None:
    from rbt_msgs.msg import CellState

    c = graph.cell
    _restore(graph)
    i = _start(graph, "wheel-leaves")
    n_pres = len(graph.presence)
    c.set_wheel(False)
    # first detection: the switch, or the idler dropping with the wheel (a slip jump through the
    # estimator) when that arrives first; either way the motor goes off, and the cell ends in
    # FAULT naming the wheel leaving during the test
    first, cmd = _motor_off_after(graph, i)
    final = c.wait_state(CellState.FAULT, timeout_s=5.0, since=i + 1)
    assert "wheel left the rollers during test wheel-leaves" in final.reason
    graph.probe.wait_for(lambda: any(not m.present for m in graph.presence[n_pres:]), 5.0, "the switch off")
    switch = next(m for m in graph.presence[n_pres:] if not m.present)
    _check_motor_off(graph, "wheel_leaves", first, cmd, {
        "switch_sample_to_motor_command_ms": (_ns(cmd.header.stamp) - _ns(switch.header.stamp)) * 1e-6,
        "first_detection_was_the_switch": float(first.state == CellState.FAULT)})
    _restore(graph)


def test_load_cell_dies_mid_test(graph: Graph) -> None:
    from rbt_msgs.msg import CellState

    c = graph.cell
    _restore(graph)
    i = _start(graph, "load-cell-dies")
    res = c.inject_fault("load_cell", 1)  # DEAD
    assert res.success, res.message
    state, cmd = _motor_off_after(graph, i)
    # two detections race: the estimator flags its estimates SENSOR_TIMEOUT once the load cell is
    # silent for its partner timeout (0.1 s of stream time) and the driver stops the motor on that
    # estimate (docs/driver.md: a blind estimate); the driver's own watchdog (sensor_timeout_s
    # 0.25 s) is the fallback when the estimator lags
    assert state.state == CellState.FAULT and ("sensor timeout: load_cell silent" in state.reason
                                               or "SENSOR_TIMEOUT" in state.reason), state.reason
    last = max(_ns(m.header.stamp) for m in graph.load_cell if _ns(m.header.stamp) < _ns(state.header.stamp))
    # expiry: the last block's (published at its first sample time) + the driver's timeout
    expiry_to_detection = (_ns(state.header.stamp) - last) * 1e-9 - SENSOR_TIMEOUT_S
    _check_motor_off(graph, "load_cell_dies", state, cmd,
                     {"timeout_expiry_to_detection_ms": expiry_to_detection * 1e3,
                      "detected_on_the_flagged_estimate": float("SENSOR_TIMEOUT" in state.reason)})
    # the watchdog runs at 200 Hz: detection at the latest within a watchdog period of the expiry,
    # plus delivery jitter and the timer's scheduling delay (a few ms idle; up to tens of ms on a
    # loaded 2-core box); the flagged estimate comes earlier (a negative value)
    assert expiry_to_detection <= WATCHDOG_S + 0.05, MEASURED["load_cell_dies"]
    # a reset is refused while the load cell is still silent
    assert not c.reset().success
    _restore(graph)


def test_slip_passes_the_cutoff(graph: Graph) -> None:
    from rbt_msgs.msg import CellState

    c = graph.cell
    _restore(graph)
    c.set_param("sim_plant", "brake_scenario", "paper_100")  # 0 -> 1800 N m in 0.5 s: locks the wheel
    i = _start(graph, "slip-cutoff", 0)
    n_est = len(graph.estimates)
    assert c.start_brake().success
    state, cmd = _motor_off_after(graph, i)
    assert state.state == CellState.STOPPED and state.reason.startswith("slip cut-off")
    slip_pct = float(state.reason.split()[2])
    # the guideline's 27 % (+/- 3 %): the slip where it crossed the cut-off
    assert 27.0 <= slip_pct <= 30.0
    # the offending estimate block: where the 2nd consecutive sample >= 27 % occurs (the probe may
    # lag behind the driver: wait until it has the estimates up to the cut-off)
    t_cut = _ns(state.header.stamp)
    graph.probe.wait_for(lambda: bool(graph.estimates) and _ns(graph.estimates[-1].header.stamp) > t_cut, 5.0,
                         "the estimates up to the cut-off")
    run = 0
    offending = None
    for m in graph.estimates[n_est:]:
        for s in np.asarray(m.slip).tolist():
            if np.isfinite(s):
                run = run + 1 if s >= 0.27 else 0
            if run >= 2 and offending is None:
                offending = m
    assert offending is not None
    # the plant publishes a block at the time of its first sample (its stamp): plant publication of
    # the offending block -> estimator -> driver -> motor command
    _check_motor_off(graph, "slip_cutoff", state, cmd, {
        "offending_block_published_to_motor_command_ms": (_ns(cmd.header.stamp) - _ns(offending.header.stamp))
        * 1e-6, "cutoff_slip_pct": slip_pct})
    c.wait(lambda: bool(c.results) and c.results[-1].msg.test_id == "slip-cutoff", 5.0, "the test result")
    r = c.results[-1].msg
    assert r.cutoff_reason == state.reason
    # the cut-off comes after the tire's peak (9.1 % slip, docs/model.md), so the peak is in the result:
    # the uncorrected peak brake efficiency of a tester on the rollers is at most mu_p/cos(beta/2) = 0.801
    assert 0.3 < r.peak_efficiency < 0.9
    assert 0.0 < r.slip_at_peak < 0.27
    _restore(graph)
