"""The estimator node in-process (no graph): calibration results on the `calibration` topic and
the CALIBRATING run window. Messages are fed to the node's callbacks directly and its publishers
are replaced by recorders, so the order of events is exact (no discovery, no sleeps)."""

from __future__ import annotations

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
S = 1_000_000_000


class Recorder:
    def __init__(self) -> None:
        self.msgs: list[Any] = []

    def publish(self, msg: Any) -> None:
        self.msgs.append(msg)


@pytest.fixture
def node(tmp_path: Path) -> Iterator[Any]:
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("rbt_msgs.msg")
    from rbt_estimator.ros.estimator_node import EstimatorNode
    from rclpy.parameter import Parameter

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    try:
        n = EstimatorNode(context=ctx, parameter_overrides=[
            Parameter("calibration_file", value=str(tmp_path / "cal.json"))])
        n._pub_cal = Recorder()
        n._pub_est = Recorder()
        try:
            yield n
        finally:
            n.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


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
    assert abs(jc - JC_TRUE) <= 0.003 * JC_TRUE  # the 0.3 % acceptance target on the spin-up (as the graph test)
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


@pytest.fixture(scope="module")
def calibration_run() -> Any:
    """No wheel, at rest until the motor goes on at 1.0 s (the driver's CALIBRATING), off at 2.0 s."""
    from rbt_sim_plant.core.params import params_from_dict
    from rbt_sim_plant.core.scenario import MotorEvent, load_scenario
    from rbt_sim_plant.core.simulator import simulate

    scn = dataclasses.replace(load_scenario("paper_spinup_no_wheel"), duration_s=2.6, motor_enabled_at_start=False,
                              motor_events=(MotorEvent(1.0, True), MotorEvent(2.0, False)))
    return simulate(params_from_dict(sim_util.param_tree()), scn, 1)


def test_calibration_run_is_chosen_by_the_state_stamps(node: Any, calibration_run: Any) -> None:
    """Under load the state messages and the sensor data arrive out of step: CALIBRATING (stamped
    1.0 s) is handled only after the data up to 1.6 s, the transition out (2.0 s) before the data
    from 1.9 s. The run is still the data stamped 1.0-2.0 s (+ margin), identified once the
    estimates reach its end; the old arrival-time window began at 1.6 s, after the spin-up."""
    from rbt_estimator.core.estimator import blocks_in_interval, inertia_samples
    from rbt_estimator.core.inertia import calibrate as core_calibrate
    from rbt_estimator.ros.estimator_node import CALIBRATING, RUN_MARGIN_S

    r = calibration_run
    cal = node._pub_cal.msgs
    _motor(node, False, 0.0)
    feed(node, r, 0.0, 1.6)  # the controller switched the motor on at 1.0 s ...
    _motor(node, True, 1.0)
    _state(node, CALIBRATING, 1.0, "no-wheel calibration run: motor on")  # ... its state arrives late
    feed(node, r, 1.6, 1.9)
    _state(node, 6, 2.0, "calibration run complete")  # before the sensor data of 1.9-2.0 s
    _motor(node, False, 2.0)
    assert cal == []  # the data of the interval is not all there yet: no identification
    feed(node, r, 1.9, 2.0 + RUN_MARGIN_S - 0.01)
    assert cal == []  # the estimates have not reached end + margin
    feed(node, r, 2.0 + RUN_MARGIN_S - 0.01, 2.5)
    assert len(cal) == 1, [c.message for c in cal]
    c = cal[0]
    assert c.valid, c.message
    assert abs(c.inertia_jc - JC_TRUE) <= 0.003 * JC_TRUE  # the 0.3 % acceptance target
    assert c.data_source == "live: driver calibration run"
    # the fit's windows (0.15 s from the switch-on) lie inside the interval + margin: 1.1 s of data
    # = 7 windows of 150 samples at most; at least 6 (a 1 ms jitter of the onset costs one)
    assert 6 * 150 <= c.sample_count <= 7 * 150, c.sample_count
    assert node._pub_est.msgs[-1].inertia_jc == c.inertia_jc  # in use from then on
    # what the arrival-time window (from the late CALIBRATING message on) held: no spin-up
    late = core_calibrate(inertia_samples(blocks_in_interval(list(node._history), round(1.6 * S), round(2.0 * S)),
                                          node.config), node.config, 0, "late window")
    assert not late.valid or abs(late.inertia_jc_kg_m2 - JC_TRUE) > 0.003 * JC_TRUE, late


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
