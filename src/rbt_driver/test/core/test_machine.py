"""The cell controller's state machine: sequence, every interlock, injected faults, the rules.

Scripted event streams (cellsim.py) at the simulator's block rate; expected times come from the
configured limits and the scripted inputs, never from the code's own output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cellsim import BLOCK, BLOCK_NS, MS, OMEGA_NO_LOAD, Cell_, estimate, force, presence, ready_cell, speed, spin_up
from hypothesis import given, settings
from hypothesis import strategies as st
from rbt_driver.core.config import DriverConfig
from rbt_driver.core.machine import Driver, initial_state, step
from rbt_driver.core.types import (
    MOTOR_ON_STATES,
    CalibrateCmd,
    CalibrationObs,
    Cell,
    EStopCmd,
    Mode,
    MotorAction,
    RequestCalibrationFit,
    ResetCmd,
    StartTestCmd,
    StateAction,
    StopCmd,
    Stream,
    Tick,
    WarnAction,
)


def start_test(c: Cell_, mode: Mode = Mode.INSPECTION, test_id: str = "t1") -> None:
    """Start a test from IDLE and run until TESTING (spin-up with the paper's time constant)."""
    c.t_ns += MS
    acts = c.send(StartTestCmd(c.t_ns, test_id, mode))
    assert acts[-1].accepted, acts  # type: ignore[union-attr]
    c.omega = spin_up(c.t_ns * 1e-9, tau_s=0.3)
    c.run(5.0, until=lambda: c.cell is Cell.TESTING)
    assert c.cell is Cell.TESTING


def feed(c: Cell_, slip: np.ndarray, bf: np.ndarray | float = 1000.0, **kw: object) -> None:
    """Deliver slip / force arrays as estimate blocks of 10 samples, after each sensor block."""
    bfa = np.broadcast_to(np.asarray(bf, dtype=np.float64), slip.shape)
    arr = {k: np.broadcast_to(np.asarray(v, dtype=np.float64), slip.shape) for k, v in kw.items()}
    for k in range(0, slip.shape[0], BLOCK):
        c.block()
        part = {name: a[k:k + BLOCK] for name, a in arr.items()}
        c.send(estimate(c.t_ns, slip[k:k + BLOCK], bfa[k:k + BLOCK], **part))  # type: ignore[arg-type]
        if c.cell is not Cell.TESTING:
            return


def last_state(c: Cell_) -> StateAction:
    return c.states()[-1]


def motor_off_at(c: Cell_) -> int:
    offs = [t for t, a in c.motor() if not a.enable]
    assert offs, "the motor was never switched off"
    return offs[-1]


# ----------------------------------------------------------------------------- start-up, presence
def test_initial_state_and_wheel_switch() -> None:
    c = Cell_()
    assert c.cell is Cell.WAITING_FOR_WHEEL and not c.state.motor_on
    c.run(0.2)
    assert c.states()[-1].reason == "no wheel on the rollers"
    c.place_wheel(True)
    assert c.cell is Cell.IDLE and last_state(c).wheel_present
    assert last_state(c).reason == "wheel detected on the rollers"
    c.place_wheel(False)
    assert c.cell is Cell.WAITING_FOR_WHEEL and last_state(c).reason == "wheel left the rollers"
    assert not c.motor()


def test_motor_commands_before_sensors_are_refused() -> None:
    d = Driver(DriverConfig())
    d.step(presence(1, False))
    reply = d.step(CalibrateCmd(2))[-1]
    assert not reply.accepted and "roller_speed never received" in reply.message  # type: ignore[union-attr]
    d.step(presence(3, True))
    reply = d.step(StartTestCmd(4, "x", Mode.INSPECTION))[-1]
    assert not reply.accepted and "not ready for motion" in reply.message  # type: ignore[union-attr]
    assert d.state.cell is Cell.IDLE and not d.state.motor_on


# ----------------------------------------------------------------------------- calibration rules
def test_calibration_refused_while_a_wheel_is_detected() -> None:
    c = ready_cell()
    acts = c.send(CalibrateCmd(c.t_ns + MS))
    assert not acts[-1].accepted  # type: ignore[union-attr]
    assert "a wheel is detected" in acts[-1].message  # type: ignore[union-attr]
    assert c.cell is Cell.IDLE and not c.motor()


def test_calibration_run_without_wheel() -> None:
    cfg = DriverConfig()
    c = Cell_(cfg=cfg)
    c.run(0.2)
    t_on = c.t_ns + MS
    acts = c.send(CalibrateCmd(t_on))
    assert [type(a) for a in acts] == [MotorAction, StateAction, type(acts[-1])]
    assert acts[0].enable and acts[-1].accepted  # type: ignore[union-attr]
    assert c.cell is Cell.CALIBRATING and c.state.motor_on
    c.omega = spin_up(t_on * 1e-9)
    c.run(5.0, until=lambda: c.cell is not Cell.CALIBRATING)
    assert c.cell is Cell.STOPPED and not c.state.motor_on
    t_off = motor_off_at(c)
    # steady once the fitted acceleration over the 0.3 s window is below 1 rad/s^2: for the
    # first-order spin-up the slope at the window centre is w_end/tau*exp(-t/tau) = 1 at
    # t = tau*ln(w_end/tau) = 0.64 s, so steady near 0.64 + 0.15 s; then 0.2 s settle time
    run_s = (t_off - t_on) * 1e-9
    assert 0.64 + 0.15 + cfg.calibration_settle_s - 0.1 < run_s < 0.64 + 0.15 + cfg.calibration_settle_s + 0.1
    assert "calibration run complete" in last_state(c).reason
    assert not c.of(RequestCalibrationFit)  # the estimator fits by itself (config default)
    c.send(CalibrationObs(c.t_ns + MS, True, 3.8251, "integral-ls"))
    assert "calibration valid: Jc = 3.8251" in last_state(c).reason
    assert c.state.calibration is not None and c.state.calibration.valid


def test_calibration_run_can_request_the_fit() -> None:
    c = Cell_(cfg=DriverConfig(request_calibration_fit=True))
    c.run(0.2)
    t_on = c.t_ns + MS
    c.send(CalibrateCmd(t_on))
    c.omega = spin_up(t_on * 1e-9)
    c.run(5.0, until=lambda: c.cell is not Cell.CALIBRATING)
    (req,) = c.of(RequestCalibrationFit)
    assert req.run_start_ns == t_on and req.run_end_ns == motor_off_at(c)


def test_calibration_refused_while_rollers_turn() -> None:
    c = Cell_(omega=lambda t: 5.0)
    c.run(0.2)
    acts = c.send(CalibrateCmd(c.t_ns + MS))
    assert not acts[-1].accepted and "rollers turning" in acts[-1].message  # type: ignore[union-attr]


def test_wheel_during_calibration_is_a_fault_with_motor_off() -> None:
    c = Cell_()
    c.run(0.2)
    c.send(CalibrateCmd(c.t_ns + MS))
    c.omega = spin_up(c.t_ns * 1e-9)
    c.run(0.3)
    acts = c.place_wheel(True)
    assert isinstance(acts[0], MotorAction) and not acts[0].enable
    assert c.cell is Cell.FAULT and "wheel detected during the no-wheel calibration run" in c.state.reason


def test_calibration_timeout() -> None:
    cfg = DriverConfig(calibration_timeout_s=1.0)
    c = Cell_(cfg=cfg)
    c.run(0.2)
    t_on = c.t_ns + MS
    c.send(CalibrateCmd(t_on))
    c.omega = lambda t: 5.0 * (t - t_on * 1e-9)  # never steady: 5 rad/s^2 > 1 rad/s^2
    c.run(2.0, until=lambda: c.cell is Cell.FAULT)
    assert c.cell is Cell.FAULT and "no steady roller speed within 1 s" in c.state.reason
    # detected on the first block at or after the limit
    assert 0 <= motor_off_at(c) - (t_on + 1_000_000_000) < BLOCK_NS


# ----------------------------------------------------------------------------- test sequence
def test_start_test_without_a_wheel_is_refused() -> None:
    c = Cell_()
    c.run(0.2)
    acts = c.send(StartTestCmd(c.t_ns + MS, "t", Mode.INSPECTION))
    assert not acts[-1].accepted and "no wheel on the rollers" in acts[-1].message  # type: ignore[union-attr]
    assert not c.motor() and c.cell is Cell.WAITING_FOR_WHEEL


def test_sequence_spin_up_ready_testing() -> None:
    c = ready_cell()
    start_test(c)
    cells = [s.state for s in c.states()]
    assert cells[-3:] == [Cell.SPINNING_UP, Cell.READY, Cell.TESTING]
    assert [a.enable for _, a in c.motor()] == [True]
    assert c.states()[-1].test_id == "t1"
    assert "steady roller speed" in c.states()[-2].reason


def test_vehicle_and_tire_ids_are_passed_through() -> None:
    """The start_test request's vehicle_id and tire_id reach cell/state (from the spin-up on, and
    after the test for its test_id) and the result; a later test without them has none."""
    c = ready_cell()
    c.t_ns += MS
    assert c.send(StartTestCmd(c.t_ns, "t1", Mode.INSPECTION, vehicle_id="WVW ZZZ 1K", tire_id="DOT 4521"))[-1].accepted
    c.omega = spin_up(c.t_ns * 1e-9, tau_s=0.3)
    c.run(5.0, until=lambda: c.cell is Cell.TESTING)
    tagged = [(a.state, a.test_id, a.vehicle_id, a.tire_id) for a in c.states() if a.test_id == "t1"]
    assert (Cell.SPINNING_UP, "t1", "WVW ZZZ 1K", "DOT 4521") in tagged
    assert (Cell.TESTING, "t1", "WVW ZZZ 1K", "DOT 4521") in tagged
    c.send(StopCmd(c.t_ns + MS, "stop requested"))
    (r,) = c.results()
    assert (r.test_id, r.vehicle_id, r.tire_id) == ("t1", "WVW ZZZ 1K", "DOT 4521")
    assert (last_state(c).state, last_state(c).vehicle_id, last_state(c).tire_id) == (Cell.STOPPED, "WVW ZZZ 1K",
                                                                                       "DOT 4521")
    start_test(c, test_id="t2")
    assert (last_state(c).test_id, last_state(c).vehicle_id, last_state(c).tire_id) == ("t2", "", "")


@pytest.mark.parametrize(("field", "value"), [("vehicle_id", "car\n2"), ("tire_id", "x" * 129)])
def test_unprintable_or_long_tags_are_refused(field: str, value: str) -> None:
    c = ready_cell()
    acts = c.send(StartTestCmd(c.t_ns + MS, "t", Mode.INSPECTION, **{field: value}))
    assert not acts[-1].accepted and f"{field} " in acts[-1].message  # type: ignore[union-attr]
    assert not c.motor()


def test_spin_up_below_the_minimum_speed_times_out() -> None:
    cfg = DriverConfig(spin_up_timeout_s=1.5)
    c = ready_cell(cfg)
    t0 = c.t_ns + MS
    c.send(StartTestCmd(t0, "t", Mode.INSPECTION))
    c.omega = lambda t: 8.0  # 0.96 m/s < 1.11 m/s (4 km/h): never READY
    c.run(3.0, until=lambda: c.cell is Cell.FAULT)
    assert c.cell is Cell.FAULT and "spin-up" in c.state.reason
    assert 0 <= motor_off_at(c) - (t0 + 1_500_000_000) < BLOCK_NS


def test_tire_modelling_needs_a_calibration() -> None:
    c = ready_cell(calibrated=False)
    acts = c.send(StartTestCmd(c.t_ns + MS, "t", Mode.TIRE_MODELLING))
    assert not acts[-1].accepted and "valid inertia calibration" in acts[-1].message  # type: ignore[union-attr]
    c.send(CalibrationObs(c.t_ns + 2 * MS, False, math.nan, "too few samples"))
    assert not c.send(StartTestCmd(c.t_ns + 3 * MS, "t", Mode.TIRE_MODELLING))[-1].accepted  # type: ignore[union-attr]
    c.calibrated()
    start_test(c, Mode.TIRE_MODELLING)


def test_busy_commands_are_refused() -> None:
    c = ready_cell()
    start_test(c)
    assert not c.send(StartTestCmd(c.t_ns + MS, "again", Mode.INSPECTION))[-1].accepted  # type: ignore[union-attr]
    assert not c.send(CalibrateCmd(c.t_ns + MS))[-1].accepted  # type: ignore[union-attr]
    assert c.cell is Cell.TESTING


# ----------------------------------------------------------------------------- interlocks
def test_slip_cutoff_in_inspection_mode() -> None:
    cfg = DriverConfig()
    c = ready_cell(cfg)
    start_test(c)
    slip = np.linspace(0.0, 0.5, 501)  # 0.1 % per sample
    feed(c, slip, 2000.0)
    assert c.cell is Cell.STOPPED and not c.state.motor_on
    # first sample >= 0.27 is index 270 (the crossing named in the reason); 2 confirming samples
    # -> tripped at sample 271
    (res,) = c.results()
    assert res.cutoff_reason == "slip cut-off 27.0 % >= 27.0 %"
    assert last_state(c).reason == res.cutoff_reason
    # sample 271 is in the 28th block: the motor-off happens in the step of that estimate block
    assert motor_off_at(c) == c.t_ns
    assert abs(res.max_slip - 0.279) < 1e-12  # the whole offending block (samples 270..279) is in
    assert res.peak_brake_force_n == 2000.0


def test_a_single_sample_spike_does_not_trip_the_cutoff() -> None:
    c = ready_cell()
    start_test(c)
    slip = np.full(200, 0.05)
    slip[55] = 0.9
    slip[120] = 0.5  # one sample < slip_confirm_samples = 2
    slip[130:132] = [0.5, 0.01]
    feed(c, slip)
    assert c.cell is Cell.TESTING


def test_tire_modelling_allows_lockup_for_the_time_limit() -> None:
    cfg = DriverConfig(lockup_time_limit_s=0.4)
    c = ready_cell(cfg)
    start_test(c, Mode.TIRE_MODELLING)
    # slip passes the cut-off at sample 50, locks (1.0) from sample 100 on
    slip = np.concatenate([np.linspace(0.0, 0.5, 100), np.ones(600)])
    t_feed = c.t_ns
    feed(c, slip, 3000.0)
    assert c.cell is Cell.STOPPED
    (res,) = c.results()
    assert res.cutoff_reason.startswith("lock-up time limit 0.4 s reached")
    # locked from sample 100; the limit is reached at sample 500 (0.4 s at 1 kHz), which is in the
    # 51st estimate block (delivered 510 ms after the feed started): the motor goes off there
    assert motor_off_at(c) == t_feed + 51 * BLOCK_NS
    assert res.mode is Mode.TIRE_MODELLING


def test_lockup_timer_restarts_when_the_wheel_turns_again() -> None:
    cfg = DriverConfig(lockup_time_limit_s=0.3)
    c = ready_cell(cfg)
    start_test(c, Mode.TIRE_MODELLING)
    slip = np.concatenate([np.ones(250), np.full(10, 0.5), np.ones(250)])
    feed(c, slip, 3000.0)
    assert c.cell is Cell.TESTING


def test_minimum_roller_speed_under_load() -> None:
    cfg = DriverConfig()  # 4 km/h
    c = ready_cell(cfg)
    start_test(c)
    # 8 rad/s * 0.12 m = 0.96 m/s = 3.46 km/h < 4 km/h; under load from sample 100 on
    bf = np.concatenate([np.full(100, 100.0), np.full(300, 2000.0)])
    t_feed = c.t_ns
    feed(c, np.full(400, 0.05), bf, omega=8.0)
    assert c.cell is Cell.STOPPED
    (res,) = c.results()
    assert res.cutoff_reason == "roller speed 3.46 km/h under load below the minimum 4.00 km/h"
    assert abs(res.min_roller_surface_speed_m_s - 0.96) < 1e-12
    # tripped at sample 150 (50 ms after the load came on), in the 16th estimate block
    assert motor_off_at(c) == t_feed + 16 * BLOCK_NS


def test_low_speed_without_load_is_not_a_cutoff() -> None:
    c = ready_cell()
    start_test(c)
    feed(c, np.full(300, 0.01), 100.0, omega=8.0)
    assert c.cell is Cell.TESTING


def test_maximum_test_duration() -> None:
    cfg = DriverConfig(max_test_duration_s=0.5)
    c = ready_cell(cfg)
    start_test(c)
    t_start = c.t_ns
    feed(c, np.full(600, 0.05))
    assert c.cell is Cell.STOPPED
    assert c.results()[0].cutoff_reason == "maximum test duration 0.5 s reached"
    assert 0 <= motor_off_at(c) - (t_start + 500 * MS) < BLOCK_NS


def test_stop_request_ends_the_test_with_a_result() -> None:
    c = ready_cell()
    start_test(c)
    feed(c, np.linspace(0.0, 0.1, 100), np.linspace(0.0, 1500.0, 100))
    acts = c.send(StopCmd(c.t_ns + MS, "operator stop"))
    assert isinstance(acts[0], MotorAction) and not acts[0].enable
    (res,) = c.results()
    assert res.cutoff_reason == "operator stop" and c.cell is Cell.STOPPED
    # peak of the 5-sample average of a ramp: mean of its last 5 samples
    assert abs(res.peak_brake_force_n - np.mean(np.linspace(0.0, 1500.0, 100)[-5:])) < 1e-9
    assert res.test_id == "t1"
    assert c.send(StopCmd(c.t_ns + 2 * MS))[-1].message.startswith("nothing to stop")  # type: ignore[union-attr]


# ----------------------------------------------------------------------------- injected faults
def test_wheel_leaves_mid_test() -> None:
    c = ready_cell()
    start_test(c)
    feed(c, np.full(100, 0.05))
    acts = c.place_wheel(False)
    assert isinstance(acts[0], MotorAction) and not acts[0].enable  # motor off in the same step
    assert c.cell is Cell.FAULT and "wheel left the rollers during test t1" in c.state.reason
    assert c.results()[0].cutoff_reason == c.state.reason


@pytest.mark.parametrize("state", [Cell.SPINNING_UP, Cell.READY])
def test_wheel_leaves_before_the_test(state: Cell) -> None:
    c = ready_cell()
    c.send(StartTestCmd(c.t_ns + MS, "t", Mode.INSPECTION))
    if state is Cell.READY:
        c.omega = lambda t: OMEGA_NO_LOAD
        d = c.state
        c.run(1.0, until=lambda: c.cell is Cell.READY or c.cell is Cell.TESTING)
        del d
    c.place_wheel(False)
    assert c.cell is Cell.WAITING_FOR_WHEEL or c.cell is Cell.FAULT
    assert not c.state.motor_on


@pytest.mark.parametrize("stream", [Stream.LOAD_CELL, Stream.ROLLER, Stream.IDLER])
def test_dead_sensor_during_a_test(stream: Stream) -> None:
    cfg = DriverConfig()
    c = ready_cell(cfg)
    start_test(c)
    feed(c, np.full(50, 0.05))
    last_ok = c.t_ns
    c.dead.add(stream)
    while c.cell is Cell.TESTING:  # sensor blocks every 10 ms, a watchdog tick between them
        c.block(5 * MS)
        c.send(estimate(c.t_ns, np.full(10, 0.05), 1000.0))
        c.tick(5 * MS)
    assert c.cell is Cell.FAULT and f"sensor timeout: {stream.value} silent" in c.state.reason
    t_off = motor_off_at(c)
    # silent for > 100 ms: detected by the first event after last_ok + 100 ms; events come at least
    # every 5 ms here (ticks), as the node's 200 Hz watchdog guarantees
    assert 0 < t_off - (last_ok + round(cfg.sensor_timeout_s * 1e9)) <= 5 * MS
    assert c.results()[0].cutoff_reason == c.state.reason


def test_dead_sensor_while_idle_is_a_fault_and_reset_needs_it_back() -> None:
    c = ready_cell()
    c.dead.add(Stream.LOAD_CELL)
    c.run(0.2)
    assert c.cell is Cell.FAULT
    reply = c.send(ResetCmd(c.t_ns + MS))[-1]
    assert not reply.accepted and "load_cell silent" in reply.message  # type: ignore[union-attr]
    c.dead.clear()
    c.block()
    assert c.cell is Cell.FAULT  # no automatic recovery
    assert c.send(ResetCmd(c.t_ns + MS))[-1].accepted  # type: ignore[union-attr]
    assert c.cell is Cell.IDLE and last_state(c).reason == "reset from FAULT"


def test_presence_switch_timeout_uses_its_own_limit() -> None:
    cfg = DriverConfig(presence_timeout_s=0.5)
    c = ready_cell(cfg)
    c.dead.add(Stream.PRESENCE)
    c.run(0.35)  # silent 0.35-0.45 s (last report up to 100 ms before): within the limit
    assert c.cell is Cell.IDLE
    c.run(0.3)
    assert c.cell is Cell.FAULT and "wheel_present silent" in c.state.reason


def test_estimator_silence_during_a_test() -> None:
    cfg = DriverConfig(estimate_timeout_s=0.25)
    c = ready_cell(cfg)
    start_test(c)
    feed(c, np.full(50, 0.05))
    last = c.t_ns
    c.run(0.2)
    assert c.cell is Cell.TESTING
    c.run(0.1)
    assert c.cell is Cell.FAULT and "estimate silent" in c.state.reason
    assert 0 < motor_off_at(c) - (last + 250 * MS) <= BLOCK_NS


def test_no_estimate_timeout_outside_tests() -> None:
    c = ready_cell()
    c.run(1.0)
    assert c.cell is Cell.IDLE


# ----------------------------------------------------------------------------- e-stop
def test_emergency_stop_service_during_a_test() -> None:
    c = ready_cell()
    start_test(c)
    acts = c.send(EStopCmd(c.t_ns + MS, True, "service"))
    assert isinstance(acts[0], MotorAction) and not acts[0].enable
    assert c.cell is Cell.EMERGENCY_STOP and c.state.reason == "emergency stop (service): motor off"
    assert c.results()[0].cutoff_reason == c.state.reason
    assert not c.send(StartTestCmd(c.t_ns + 2 * MS, "x", Mode.INSPECTION))[-1].accepted  # type: ignore[union-attr]
    assert c.send(ResetCmd(c.t_ns + 3 * MS))[-1].accepted  # type: ignore[union-attr]
    assert c.cell is Cell.IDLE


def test_emergency_stop_button_must_be_released_before_reset() -> None:
    c = ready_cell()
    c.send(EStopCmd(c.t_ns + MS, True, "topic"))
    assert c.cell is Cell.EMERGENCY_STOP
    assert not c.send(ResetCmd(c.t_ns + 2 * MS))[-1].accepted  # type: ignore[union-attr]
    c.send(EStopCmd(c.t_ns + 3 * MS, False, "topic"))
    assert c.cell is Cell.EMERGENCY_STOP  # releasing the button alone does not restart anything
    assert c.send(ResetCmd(c.t_ns + 4 * MS))[-1].accepted  # type: ignore[union-attr]


def test_emergency_stop_overrides_a_fault() -> None:
    c = ready_cell()
    c.dead.add(Stream.ROLLER)
    c.run(0.2)
    assert c.cell is Cell.FAULT
    c.send(EStopCmd(c.t_ns + MS, True, "service"))
    assert c.cell is Cell.EMERGENCY_STOP


# ----------------------------------------------------------------------------- retainer
def test_retainer_warning_when_mu_p_reaches_sin_beta() -> None:
    cfg = DriverConfig()
    c = ready_cell(cfg)
    start_test(c, Mode.TIRE_MODELLING)
    mu = np.concatenate([np.linspace(0.0, 0.9, 100), np.full(100, 0.9)])
    feed(c, np.full(200, 0.05), 3000.0, mu_tire=mu)
    (warn,) = c.of(WarnAction)  # once per test
    assert "retainer warning" in warn.message and "sin(beta) = 0.850" in warn.message
    assert c.cell is Cell.TESTING  # a warning, not a cut-off
    c.send(StopCmd(c.t_ns + MS, "operator stop"))
    assert c.results()[0].retainer_warning


def test_no_retainer_warning_for_the_paper_tire() -> None:
    # the paper (Eq. 24): mu_p = 0.7 < sin(58.2 deg) = 0.85, no retainer needed
    c = ready_cell()
    start_test(c, Mode.TIRE_MODELLING)
    feed(c, np.full(200, 0.05), 3745.0, mu_tire=0.7)
    assert not c.of(WarnAction)


# ----------------------------------------------------------------------------- invariants
_EVENTS = st.sampled_from(["block", "tick", "wheel_on", "wheel_off", "calibrate", "start", "start_tire", "stop",
                           "estop", "estop_release", "reset", "dead_load", "alive", "est_high", "est_low",
                           "calibrated", "spin"])


@settings(max_examples=150, deadline=None)
@given(script=st.lists(st.tuples(_EVENTS, st.integers(1, 30)), min_size=1, max_size=40))
def test_invariants_over_random_sequences(script: list[tuple[str, int]]) -> None:
    """The motor runs only with a wheel present (or in a calibration run without one); every
    change of state is published with a reason; motor commands match the published motor flag."""
    c = Cell_()
    for what, n in script:
        for _ in range(n if what in ("block", "tick") else 1):
            t = c.t_ns + MS
            if what == "block":
                c.block()
            elif what == "tick":
                c.tick()
            elif what in ("wheel_on", "wheel_off"):
                c.place_wheel(what == "wheel_on")
            elif what == "calibrate":
                c.send(CalibrateCmd(t))
            elif what in ("start", "start_tire"):
                c.send(StartTestCmd(t, "", Mode.TIRE_MODELLING if what == "start_tire" else Mode.INSPECTION))
            elif what == "stop":
                c.send(StopCmd(t))
            elif what == "estop":
                c.send(EStopCmd(t, True, "topic"))
            elif what == "estop_release":
                c.send(EStopCmd(t, False, "topic"))
            elif what == "reset":
                c.send(ResetCmd(t))
            elif what == "dead_load":
                c.dead.add(Stream.LOAD_CELL)
            elif what == "alive":
                c.dead.clear()
            elif what in ("est_high", "est_low"):
                c.t_ns = t
                c.send(estimate(t, np.full(10, 0.6 if what == "est_high" else 0.02), 2000.0))
            elif what == "calibrated":
                c.calibrated()
            elif what == "spin":
                c.omega = spin_up(c.t_ns * 1e-9)
            s = c.state
            if s.motor_on:
                assert s.cell in MOTOR_ON_STATES
                if s.cell is Cell.CALIBRATING:
                    assert s.wheel_present is False
                else:
                    assert s.wheel_present is True
            assert (s.cell in MOTOR_ON_STATES) == s.motor_on
    prev_cell = Cell.WAITING_FOR_WHEEL
    motor = False
    for _, a in c.actions:
        if isinstance(a, MotorAction):
            # a change, or the commanded state re-asserted (rollers spun by "spin" with the motor off)
            assert (a.enable != motor or a.reason.startswith("re-asserted")) and a.reason
            motor = a.enable
        if isinstance(a, StateAction):
            assert a.reason
            assert a.motor_on == motor
            prev_cell = a.state
    assert prev_cell is c.cell
    # every result belongs to a test that was TESTING
    assert len(c.results()) <= sum(1 for s in c.states() if s.state is Cell.TESTING)


def test_pure_step_matches_the_wrapper() -> None:
    cfg = DriverConfig()
    events = [presence(1, True), speed(2, Stream.ROLLER, 0.0), speed(3, Stream.IDLER, 0.0), force(4),
              StartTestCmd(5, "a", Mode.INSPECTION), Tick(6)]
    d = Driver(cfg)
    s = initial_state()
    for ev in events:
        s, acts = step(cfg, s, ev)
        assert acts == d.step(ev)
    assert s == d.state


def test_unknown_event_type_raises() -> None:
    with pytest.raises(TypeError, match="unknown driver event"):
        step(DriverConfig(), initial_state(), object())  # type: ignore[arg-type]


def test_a_late_watchdog_tick_only_rearms() -> None:
    """The driver process not being scheduled for 150 ms is not a sensor timeout: the first tick
    after the pause re-arms; the queued blocks arrive next; a real silence trips on the next tick."""
    cfg = DriverConfig()
    c = ready_cell(cfg)
    start_test(c)
    c.t_ns += 150 * MS
    c.send(Tick(c.t_ns))  # late tick: > watchdog_stall_s after the previous one
    assert c.cell is Cell.TESTING
    c.block(MS)  # the queued blocks (and a prompt tick)
    c.send(estimate(c.t_ns, np.full(10, 0.05), 1000.0))
    assert c.cell is Cell.TESTING
    # now the load cell really stops: tripped by the ticks, 100 ms after its last block
    last = c.t_ns
    c.dead.add(Stream.LOAD_CELL)
    while c.cell is Cell.TESTING:
        c.block(5 * MS)
        c.send(estimate(c.t_ns, np.full(10, 0.05), 1000.0))
    assert "load_cell silent" in c.state.reason
    assert 0 < motor_off_at(c) - (last + 100 * MS) <= 5 * MS


def test_wheel_leaving_seen_first_as_a_slip_jump_is_reported_as_leaving() -> None:
    cfg = DriverConfig()
    c = ready_cell(cfg)
    start_test(c)
    feed(c, np.concatenate([np.full(50, 0.01), np.ones(10)]))  # the idler drops to 0: slip 100 %
    assert c.cell is Cell.STOPPED and c.results()[0].cutoff_reason.startswith("slip cut-off 100.0 %")
    n_motor = len(c.motor())
    c.place_wheel(False)  # the switch reports 1 ms later
    assert c.cell is Cell.FAULT
    assert c.state.reason.startswith("wheel left the rollers during test t1 (it was cut off 1 ms before")
    assert len(c.motor()) == n_motor  # the motor was already off


def test_a_later_drive_out_after_a_test_is_normal() -> None:
    cfg = DriverConfig()
    c = ready_cell(cfg)
    start_test(c)
    feed(c, np.concatenate([np.full(50, 0.01), np.full(10, 0.3)]))
    assert c.cell is Cell.STOPPED
    c.run(0.5)
    c.place_wheel(False)
    assert c.cell is Cell.WAITING_FOR_WHEEL
