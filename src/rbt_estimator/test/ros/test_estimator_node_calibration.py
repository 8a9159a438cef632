"""The estimator node in-process (no graph): calibration results on the `calibration` topic and
the CALIBRATING run window. Messages are fed to the node's callbacks directly and its publishers
are replaced by recorders, so the order of events is exact (no discovery, no sleeps)."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import sim_util

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="simulator not available")

JC_TRUE = 3.825  # docs/model.md: J_ring + 2 J_r
JD_TRUE = 0.01 * 24.67**2  # Jm G^2 (docs/model.md), for scale only: the node never sees it
S = 1_000_000_000


class Recorder:
    def __init__(self) -> None:
        self.msgs: list[Any] = []

    def publish(self, msg: Any) -> None:
        self.msgs.append(msg)


def cell_parameters() -> list[Any]:
    """The paper cell configuration as the node's cell.* parameters (what --params-file gives it)."""
    from rclpy.parameter import Parameter

    return [Parameter(f"cell.{k}", value=v) for k, v in sim_util.cell().as_dict().items()]


@contextlib.contextmanager
def _node(tmp_path: Path) -> Iterator[Any]:
    """An estimator node on the paper cell, its publishers replaced by recorders."""
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("rbt_msgs.msg")
    from rbt_estimator.ros.estimator_node import EstimatorNode
    from rclpy.parameter import Parameter

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    try:
        n = EstimatorNode(context=ctx, parameter_overrides=[
            Parameter("calibration_file", value=str(tmp_path / "cal.json")), *cell_parameters()])
        n._pub_cal = Recorder()
        n._pub_est = Recorder()
        try:
            yield n
        finally:
            n.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.fixture
def node(tmp_path: Path) -> Iterator[Any]:
    with _node(tmp_path) as n:
        yield n


def _stamp(m: Any, ns: int) -> None:
    m.header.stamp.sec, m.header.stamp.nanosec = ns // S, ns % S


def feed(node: Any, r: Any, t0_s: float, t1_s: float, block: int = 10) -> None:
    """The sensor blocks with first sample in [t0_s, t1_s) through the node's callbacks."""
    from rbt_estimator.core.types import IDLER, ROLLER

    from rbt_msgs.msg import ForceSamples, SpeedSamples

    dt = r.sample_period_s
    for a in range(round(t0_s / dt), min(round(t1_s / dt), len(r.t_s)), block):
        b = slice(a, a + block)
        ns = round(float(r.t_s[a]) * 1e9)
        for sensor, om, cnt in ((ROLLER, r.roller_omega_meas_rad_s, r.roller_count),
                                (IDLER, r.idler_omega_meas_rad_s, r.idler_count)):
            m = SpeedSamples()
            _stamp(m, ns)
            m.first_index, m.sample_period = a, dt
            m.angular_velocity = [float(v) for v in om[b]]
            m.count = [int(v) for v in cnt[b]]
            m.counts_per_revolution = 4096
            node._on_speed(m, sensor)
        f = ForceSamples()
        _stamp(f, ns)
        f.first_index, f.sample_period = a, dt
        f.force = [float(v) for v in r.load_cell_force_meas_n[b]]
        f.range_min, f.range_max = -2500.0, 2500.0
        node._on_force(f)


def calibrate(node: Any, duration_s: float) -> Any:
    from rbt_msgs.srv import Calibrate

    return node._on_calibrate(Calibrate.Request(duration=duration_s), Calibrate.Response())


def test_refused_calibrations_are_published_and_the_last_valid_jc_stays(node: Any, tmp_path: Path) -> None:
    r = sim_util.run_sim("paper_spinup_no_wheel", 1)
    cal, est = node._pub_cal.msgs, node._pub_est.msgs
    # no data yet: refused, and the refusal is on the topic (the controller need not time out)
    resp = calibrate(node, 0.0)
    assert not resp.success
    assert len(cal) == 1 and not cal[0].valid and math.isnan(cal[0].inertia_jc)
    assert cal[0].message.startswith("too_few_samples") and "no valid calibration" in cal[0].message
    assert cal[0].message == resp.message
    feed(node, r, 0.0, 2.5)
    resp = calibrate(node, 0.0)
    assert resp.success, resp.message
    jc = resp.calibration.inertia_jc
    # the node identifies on its buffer exactly what the core does on the same data (the 0.3 %
    # target per seed is test_accuracy_sim's; this spin-up, seed 1, is its -0.38 % case), within 3 sigma
    from rbt_estimator.core.calibration import calibrate_run

    assert jc == calibrate_run(list(node._history), node.base_config, 0, "core").inertia_jc_kg_m2
    assert abs(jc - JC_TRUE) <= 3 * resp.calibration.inertia_jc_stddev
    assert len(cal) == 2 and cal[1].valid and cal[1].inertia_jc == jc
    saved = (tmp_path / "cal.json").read_text()
    # 20 ms of steady data: too few samples -> refused and published with the reason; the
    # estimates, the record file and the node keep the valid Jc
    resp = calibrate(node, 0.02)
    assert not resp.success
    assert len(cal) == 3 and not cal[2].valid
    assert cal[2].message.startswith("too_few_samples")
    assert f"estimates keep Jc = {jc:.5f} kg m^2" in cal[2].message
    assert (tmp_path / "cal.json").read_text() == saved
    n_before = len(est)
    feed(node, r, 2.5, 3.0)
    assert len(est) > n_before
    assert all(e.inertia_jc == jc and not (e.status & 1) for e in est[n_before:])
    assert json.loads(saved)["inertia_jc_kg_m2"] == jc


def _state(node: Any, state: int, t_s: float, reason: str = "") -> None:
    from rbt_msgs.msg import CellState

    m = CellState()
    _stamp(m, round(t_s * S))
    m.state, m.reason = state, reason
    node._on_state(m)


def _motor(node: Any, enable: bool, t_s: float) -> None:
    from rbt_msgs.msg import MotorCommand

    m = MotorCommand()
    _stamp(m, round(t_s * S))
    m.enable = enable
    node._on_motor(m)


def _spinup(off_s: float, seed: int = 1) -> Any:
    """No wheel, at rest until the motor goes on at 1.0 s (the driver's CALIBRATING), off at off_s."""
    from rbt_sim_plant.core.scenario import MotorEvent, load_scenario
    from rbt_sim_plant.core.simulator import simulate

    scn = dataclasses.replace(load_scenario("paper_spinup_no_wheel"), duration_s=off_s + 0.6,
                              motor_enabled_at_start=False,
                              motor_events=(MotorEvent(1.0, True), MotorEvent(off_s, False)))
    return simulate(sim_util.plant_params(), scn, seed)


@pytest.fixture(scope="module")
def calibration_run() -> Any:
    return _spinup(3.2)


def _late_state_messages(node: Any, r: Any, off_s: float) -> list[Any]:
    """Under load the state messages and the sensor data arrive out of step: CALIBRATING (stamped
    1.0 s) is handled only after the data up to 1.6 s, the transition out (off_s) before the data
    from off_s - 0.1 s. Returns the calibration messages published once the estimates passed the
    run's end + margin (asserting that none came before)."""
    from rbt_estimator.ros.estimator_node import CALIBRATING, RUN_MARGIN_S

    cal = node._pub_cal.msgs
    _motor(node, False, 0.0)
    feed(node, r, 0.0, 1.6)  # the controller switched the motor on at 1.0 s ...
    _motor(node, True, 1.0)
    _state(node, CALIBRATING, 1.0, "no-wheel calibration run: motor on")  # ... its state arrives late
    feed(node, r, 1.6, off_s - 0.1)
    _state(node, 6, off_s, "calibration run complete")  # before the sensor data of the run's last 0.1 s
    _motor(node, False, off_s)
    assert cal == []  # the data of the interval is not all there yet: no identification
    feed(node, r, off_s - 0.1, off_s + RUN_MARGIN_S - 0.01)
    assert cal == []  # the estimates have not reached end + margin
    feed(node, r, off_s + RUN_MARGIN_S - 0.01, off_s + 0.5)
    assert len(cal) == 1, [c.message for c in cal]
    return cal


def test_calibration_run_is_chosen_by_the_state_stamps(node: Any, calibration_run: Any) -> None:
    """The run is the data stamped 1.0-3.2 s (+ margin), identified once the estimates reach its
    end, although CALIBRATING arrived late: exactly the core's identification on those samples.
    The old arrival-time window began at 1.6 s, after the spin-up: no Jc there."""
    from rbt_estimator.core.calibration import calibrate_run
    from rbt_estimator.core.estimator import blocks_in_interval
    from rbt_estimator.ros.estimator_node import RUN_MARGIN_S

    off_s = 3.2
    c = _late_state_messages(node, calibration_run, off_s)[0]
    assert c.valid, c.message
    assert c.data_source == "live: driver calibration run"
    margin = round(RUN_MARGIN_S * S)
    run = blocks_in_interval(list(node._history), S - margin, round(off_s * S) + margin)
    core = calibrate_run(run, node.base_config, 0, "core")
    assert (c.inertia_jc, c.sample_count) == (core.inertia_jc_kg_m2, core.sample_count)
    assert abs(c.inertia_jc - JC_TRUE) <= 3 * c.inertia_jc_stddev
    assert node._pub_est.msgs[-1].inertia_jc == c.inertia_jc  # in use from then on
    # what the arrival-time window (from the late CALIBRATING message on) held: no spin-up
    late = calibrate_run(blocks_in_interval(list(node._history), round(1.6 * S), round(off_s * S)), node.base_config,
                         0, "late window")
    assert not late.valid and late.message.startswith("too_little_acceleration"), late.message


def _jc_of_run(node: Any, r: Any, command_late: bool, off_s: float = 3.2) -> Any:
    from rbt_estimator.ros.estimator_node import CALIBRATING

    _motor(node, False, 0.0)
    if command_late:  # the motor command handled after the data up to 1.6 s (as the state above)
        feed(node, r, 0.0, 1.6)
        _motor(node, True, 1.0)
    else:
        feed(node, r, 0.0, 0.99)
        _motor(node, True, 1.0)
        feed(node, r, 0.99, 1.6)
    _state(node, CALIBRATING, 1.0)
    feed(node, r, 1.6, off_s - 0.1)
    _state(node, 6, off_s)
    _motor(node, False, off_s)
    feed(node, r, off_s - 0.1, off_s + 0.5)
    assert len(node._pub_cal.msgs) == 1
    return node._pub_cal.msgs[0]


def test_a_late_motor_command_does_not_change_the_calibration(tmp_path: Path, calibration_run: Any) -> None:
    """The same run, the command handled on time or after the data up to 1.6 s: the same Jc within
    the on-time fit's sigma."""
    out = {}
    for late in (False, True):
        with _node(tmp_path / f"late{late}") as n:
            out[late] = _jc_of_run(n, calibration_run, late)
    assert out[False].valid and out[True].valid
    assert abs(out[True].inertia_jc - out[False].inertia_jc) <= out[False].inertia_jc_stddev, \
        (out[True].inertia_jc, out[False].inertia_jc, out[False].inertia_jc_stddev)


def test_a_one_second_calibration_run_is_identified(node: Any) -> None:
    """A calibration run as long as the driver makes it on the paper's drive (time constant
    (Jm G^2 + Jc) / (Cm G^2) = 0.14 s: steady after ~0.8 s with steady_window_s 0.3 s, then
    calibration_settle_s 0.2 s): motor on at 1.0 s, CALIBRATING left at 2.0 s. The Jc fit shortens
    its window on a run this short (5 windows are needed)."""
    c = _late_state_messages(node, _spinup(2.0), 2.0)[0]
    assert c.valid, c.message
    assert abs(c.inertia_jc - JC_TRUE) <= 3 * c.inertia_jc_stddev


def test_calibration_run_without_data_is_refused_after_the_wait(node: Any, calibration_run: Any,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """A run whose interval never gets sensor data is refused (published, with the reason) once
    RUN_WAIT_S has passed (the watchdog), not left pending."""
    from rbt_estimator.ros import estimator_node
    from rbt_estimator.ros.estimator_node import CALIBRATING

    feed(node, calibration_run, 0.0, 0.5)
    monkeypatch.setattr(estimator_node, "RUN_WAIT_S", 0.0)
    _state(node, CALIBRATING, 10.0)
    _state(node, 6, 11.0)
    node._watchdog()
    cal = node._pub_cal.msgs
    assert len(cal) == 1 and not cal[0].valid
    assert "no sensor data stamped in the CALIBRATING interval [10.000, 11.000] s" in cal[0].message


def test_session_identifies_the_drive_after_the_test(node: Any) -> None:
    """paper_session through the node: CALIBRATING 0-3 s (Jc, load-cell noise, drive line; the
    kinematic filter), then TESTING 3.2-7.2 s: when the state leaves TESTING, J_d is identified on
    the test's braking data, published and saved, and the filter switches to the drive model."""
    from rbt_estimator.core.store import load_calibration
    from rbt_estimator.ros.estimator_node import CALIBRATING, TESTING

    r = sim_util.run_sim("paper_session", 0)
    cal = node._pub_cal.msgs
    _motor(node, True, 0.0)
    _state(node, CALIBRATING, 0.0)
    feed(node, r, 0.0, 3.0)
    _state(node, 6, 3.0)
    _motor(node, False, 3.0)
    feed(node, r, 3.0, 3.2)
    assert len(cal) == 1 and cal[0].valid, [c.message for c in cal]
    assert abs(cal[0].inertia_jc - JC_TRUE) <= 0.003 * JC_TRUE
    assert math.isfinite(cal[0].drive_acceleration_slope) and math.isnan(cal[0].drive_inertia)
    assert not node.config.use_drive_model and node.config.load_cell_sigma_n == cal[0].load_cell_noise
    _motor(node, True, 3.2)
    _state(node, TESTING, 3.2)
    feed(node, r, 3.2, 7.2)
    assert len(cal) == 1  # nothing identified while the test runs
    _state(node, 6, 7.2)
    assert len(cal) == 2, [c.message for c in cal]
    c = cal[1]
    # within 5 % of Jm G^2 (the hold-out grid's bound, core/test_calibration.py)
    assert c.valid and abs(c.drive_inertia - JD_TRUE) <= 0.05 * JD_TRUE, c.message
    assert c.inertia_jc == cal[0].inertia_jc and c.drive_inertia_source.startswith("live: braking data")
    assert load_calibration(node._cal_file).drive_inertia_kg_m2 == c.drive_inertia
    # the motor is still on: the filter is redesigned at the next switch-on (never mid-braking, where a
    # restart's warm-up would give wrong unflagged values), then the drive model is in use
    assert not node.config.use_drive_model and node._pending_config is not None
    _motor(node, False, 7.2)
    _motor(node, True, 7.3)
    assert node.config.use_drive_model and node.config.drive_inertia_kg_m2 == c.drive_inertia
