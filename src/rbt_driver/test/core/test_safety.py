"""Safety rules of the cell controller: motor authority, liveness before motion, stream integrity,
blind estimates, test ids (docs/driver.md, "Motor authority" and the fault table).

Scripted event streams (cellsim.py); the expected times follow from the configured limits and the
scripted inputs.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from cellsim import BLOCK, BLOCK_NS, MS, Cell_, estimate, ready_cell, speed, spin_up
from rbt_common.blocks import ROLLER, PresenceSample, SpeedBlock
from rbt_driver.core import types
from rbt_driver.core.config import DriverConfig
from rbt_driver.core.machine import MAX_TEST_ID_LEN
from rbt_driver.core.types import (
    MOTOR_ON_STATES,
    STATUS_GAP,
    STATUS_INVALID_INPUT,
    STATUS_SENSOR_TIMEOUT,
    STATUS_STREAM_CONFLICT,
    CalibrateCmd,
    Cell,
    EStopCmd,
    ForeignMotorObs,
    GraphObs,
    Mode,
    MotorFeedbackObs,
    ReplyAction,
    ResetCmd,
    SensorObs,
    StartTestCmd,
    Stream,
)

ROOT = Path(__file__).resolve().parents[4]


def _reply(c: Cell_) -> ReplyAction:
    return c.replies()[-1]


def _start(c: Cell_, test_id: str = "t1", mode: Mode = Mode.INSPECTION) -> ReplyAction:
    c.t_ns += MS
    c.send(StartTestCmd(c.t_ns, test_id, mode))
    return _reply(c)


def _to_testing(c: Cell_, test_id: str = "t1") -> None:
    assert _start(c, test_id).accepted
    c.omega = spin_up(c.t_ns * 1e-9, tau_s=0.3)
    c.run(5.0, until=lambda: c.cell is Cell.TESTING)
    assert c.cell is Cell.TESTING


def _feedback(c: Cell_, on: bool, *, ours: bool = True, refused: int = 0, reason: str = "ok",
              current: bool = True) -> None:
    """A motor/status received 1 ms later; ``current``: it reflects the last command sent."""
    c.t_ns += MS
    c.send(MotorFeedbackObs(c.t_ns, on, ours, "s" * 32 if ours else "f" * 32, refused, reason, ours and current))


def _alarms(c: Cell_) -> tuple[str, ...]:
    return c.states()[-1].alarms


def test_status_flags_match_the_message_definition() -> None:
    text = (ROOT / "src/rbt_msgs/msg/BrakeEstimate.msg").read_text()
    defined = {name: int(v) for name, v in re.findall(r"uint32 (STATUS_\w+) = (\d+)", text)}
    mine = {name: getattr(types, name) for name in dir(types) if re.fullmatch(r"STATUS_[A-Z_]+", name)
            and name not in ("STATUS_NAMES", "STATUS_NOT_PLAUSIBLE", "STATUS_BLIND", "STATUS_DO_NOT_USE")}
    assert mine and all(defined[name] == value for name, value in mine.items())


# ----------------------------------------------------------------------------- motor authority
@pytest.mark.parametrize("where", ["idle", "no_wheel", "estop"])
def test_a_foreign_motor_command_is_an_alarm_and_the_off_is_re_asserted(where: str) -> None:
    c = ready_cell()
    if where == "no_wheel":
        c.place_wheel(False)
    elif where == "estop":
        c.send(EStopCmd(c.t_ns + MS, True, "service"))
    before = c.cell
    n_motor = len(c.motor())
    c.t_ns += MS
    c.send(ForeignMotorObs(c.t_ns, True, "session -, not this controller's"))
    (t, cmd), = c.motor()[n_motor:]
    assert t == c.t_ns and cmd.enable is False and cmd.reason.startswith("re-asserted motor off")
    assert c.cell is before and not c.state.motor_on  # no motion, the state unchanged
    assert any("foreign motor command" in a for a in _alarms(c))
    # motion is refused while the alarm lasts (alarm_hold_s), allowed again afterwards
    if where == "idle":
        assert not _start(c).accepted and "foreign motor command" in _reply(c).message
        c.run(c.cfg.alarm_hold_s + 0.05)
        assert not _alarms(c) and _start(c, "t2").accepted


def _in_state(name: str) -> Cell_:
    """A cell brought to ``name`` the way an operator would."""
    c = ready_cell()
    if name == "IDLE":
        return c
    if name in ("WAITING_FOR_WHEEL", "CALIBRATING"):
        c.place_wheel(False)
        if name == "CALIBRATING":
            c.t_ns += MS
            c.send(CalibrateCmd(c.t_ns))
            c.omega = spin_up(c.t_ns * 1e-9)
            c.run(0.05)
        return c
    if name == "EMERGENCY_STOP":
        c.send(EStopCmd(c.t_ns + MS, True, "service"))
        return c
    if name in ("SPINNING_UP", "TESTING", "STOPPED"):
        assert _start(c).accepted
        if name == "SPINNING_UP":
            return c
        c.omega = spin_up(c.t_ns * 1e-9, tau_s=0.3)
        c.run(5.0, until=lambda: c.cell is Cell.TESTING)
        if name == "STOPPED":
            c.t_ns += MS
            c.send(types.StopCmd(c.t_ns))
        return c
    assert name == "FAULT"
    c.dead.add(Stream.LOAD_CELL)
    c.run(0.5, until=lambda: c.cell is Cell.FAULT)
    c.dead.clear()
    return c


@pytest.mark.parametrize("name", [c.name for c in Cell if c is not Cell.READY])  # READY lasts one event
def test_a_foreign_motor_command_in_every_state(name: str) -> None:
    c = _in_state(name)
    assert c.cell.name == name
    was_on = c.state.motor_on
    n_motor = len(c.motor())
    c.t_ns += MS
    c.send(ForeignMotorObs(c.t_ns, True, "session -, not this controller's"))
    assert any("foreign motor command" in a.text for a in c.state.alarms)
    new = c.motor()[n_motor:]
    assert new and all(not a.enable for _, a in new)  # only ever "off" in answer
    if was_on:  # in motion: a FAULT, the motor off
        assert c.cell is Cell.FAULT and not c.state.motor_on
    else:  # the state unchanged, the "off" re-asserted
        assert c.cell.name == name and new[-1][1].reason.startswith("re-asserted motor off")


def test_a_foreign_motor_command_during_a_test_is_a_fault() -> None:
    c = ready_cell()
    _to_testing(c)
    c.t_ns += MS
    c.send(ForeignMotorObs(c.t_ns, True, "session ab12, not this controller's"))
    assert c.cell is Cell.FAULT and not c.state.motor_on
    assert c.motor()[-1][0] == c.t_ns and c.states()[-1].reason.startswith("alarm: foreign motor command")
    (res,) = c.results()
    assert res.cutoff_reason.startswith("alarm: foreign motor command")


@pytest.mark.parametrize("where", ["idle", "no_wheel", "estop"])
def test_motor_feedback_on_while_commanded_off_is_a_fault_with_the_off_re_asserted(where: str) -> None:
    c = ready_cell()
    if where == "no_wheel":
        c.place_wheel(False)
    elif where == "estop":
        c.send(EStopCmd(c.t_ns + MS, True, "service"))
    n_motor = len(c.motor())
    _feedback(c, True, reason="contactor welded")
    assert c.cell is (Cell.EMERGENCY_STOP if where == "estop" else Cell.FAULT)
    (t, cmd), = c.motor()[n_motor:]
    assert t == c.t_ns and not cmd.enable and "re-asserted" in cmd.reason
    assert any("motor on (motor/status: contactor welded)" in a for a in _alarms(c))
    # repeated feedback: the re-assertion is rate-limited (every 100 ms at most)
    for _ in range(5):
        _feedback(c, True)
    assert len(c.motor()) == n_motor + 1
    c.run(0.1)
    _feedback(c, True)
    assert len(c.motor()) == n_motor + 2


def test_motor_feedback_off_after_the_command_on_was_taken_is_a_fault() -> None:
    c = ready_cell()
    _feedback(c, False)
    assert _start(c).accepted and c.state.motor_on
    _feedback(c, False, current=False)  # a report from before the command: not judged
    assert c.cell is Cell.SPINNING_UP
    _feedback(c, False, reason="e-stop pressed")  # the command was taken, the motor stays off
    assert c.cell is Cell.FAULT and "did not switch on (motor/status: e-stop pressed)" in c.states()[-1].reason


def test_an_executor_that_does_not_take_the_command_is_an_alarm_and_in_motion_a_fault() -> None:
    c = ready_cell()
    _feedback(c, False)
    assert _start(c).accepted
    t_cmd = c.t_ns
    for _ in range(45):  # reports every 10 ms that do not reflect the command: 0.45 s, within 0.5 s
        c.block()
        _feedback(c, False, current=False)
    assert c.cell is Cell.SPINNING_UP
    c.run(0.1, until=lambda: c.cell is Cell.FAULT)
    assert c.cell is Cell.FAULT and "did not take the last command within 0.5 s" in c.states()[-1].reason
    assert 0.5 < (c.t_ns - t_cmd) * 1e-9 <= 0.5 + BLOCK_NS * 1e-9 + 0.002


def test_the_motor_held_by_another_session_or_refusing_commands_is_an_alarm() -> None:
    c = ready_cell()
    _feedback(c, False, ours=False)
    assert any("held by another controller session" in a for a in _alarms(c))
    assert not _start(c).accepted
    _feedback(c, False, ours=True)
    assert not _alarms(c)
    _feedback(c, False, refused=3, reason="last refused: no controller session")
    assert any("the motor refused commands" in a for a in _alarms(c))


def test_rollers_accelerating_with_the_motor_off_is_a_fault() -> None:
    c = ready_cell()
    t_spin = c.t_ns * 1e-9
    c.omega = spin_up(t_spin)  # something drives the rollers: 88 rad/s^2 at first
    c.run(0.5, until=lambda: c.cell is Cell.FAULT)
    assert c.cell is Cell.FAULT and "rollers accelerating" in c.states()[-1].reason
    # the window (0.1 s) already holds the rest speeds: the fitted slope passes 5 rad/s^2 and the
    # mean speed the 0.3 rad/s standstill within a few blocks, at the latest one window + one block
    assert BLOCK_NS * 1e-9 <= c.t_ns * 1e-9 - t_spin <= c.cfg.runaway_window_s + 0.011
    motor = c.motor()
    assert motor[-1][1].enable is False and "re-asserted" in motor[-1][1].reason


def test_coasting_after_a_run_and_a_spin_up_stopped_early_are_no_runaway() -> None:
    c = ready_cell()
    _to_testing(c)
    c.t_ns += MS
    c.send(types.StopCmd(c.t_ns))
    assert c.cell is Cell.STOPPED
    w0, t0 = c.omega(c.t_ns * 1e-9), c.t_ns * 1e-9
    c.omega = lambda t: max(0.0, w0 - 2.0 * (t - t0))  # the coast-down drag: -2 rad/s^2
    c.run(1.0)
    assert c.cell is Cell.STOPPED and not _alarms(c)
    # stopped during the spin-up, while the rollers still accelerate fast: the window starts
    # RUNAWAY_SETTLE after the switch-off, when the block means show the coast-down
    c = ready_cell()
    assert _start(c).accepted
    t_on = c.t_ns * 1e-9
    c.omega = spin_up(t_on)
    c.run(0.05)
    c.t_ns += MS
    c.send(types.StopCmd(c.t_ns))
    w1, t1 = c.omega(c.t_ns * 1e-9), c.t_ns * 1e-9
    c.omega = lambda t: max(0.0, w1 - 2.0 * (t - t1))
    c.run(1.0)
    assert c.cell is Cell.STOPPED and not _alarms(c)


def test_more_than_one_publisher_on_a_watched_topic_is_an_alarm_until_it_goes() -> None:
    c = ready_cell()
    one = tuple((t, 1) for t in ("sensors/roller_speed", "motor/command", "estimate"))
    c.send(GraphObs(c.t_ns + MS, (("sensors/roller_speed", 2), *one[1:])))
    assert any("2 publishers on sensors/roller_speed" in a for a in _alarms(c))
    assert not _start(c).accepted
    c.run(3.0)  # a condition alarm does not expire
    assert _alarms(c)
    c.send(GraphObs(c.t_ns + MS, one))
    assert not _alarms(c) and _start(c).accepted


# ----------------------------------------------------------------------------- stream integrity
def _foreign_roller(t_ns: int, ahead_s: float = 10.0) -> SensorObs:
    """A block of a second publisher on sensors/roller_speed: its indices ``ahead_s`` ahead."""
    first = t_ns // MS + round(ahead_s * 1000)
    return SensorObs(t_ns, SpeedBlock(ROLLER, t_ns, first, 0.001, np.array([5.0]), np.zeros(1, dtype=np.int64), 0))


def test_a_second_publisher_on_a_sensor_topic_is_flagged_and_the_cell_refuses_to_test() -> None:
    c = ready_cell()
    for _ in range(20):
        c.block()
        c.send(_foreign_roller(c.t_ns + 1))
    assert any("sensors/roller_speed: foreign block" in a for a in _alarms(c))
    assert not _start(c).accepted and "foreign block" in _reply(c).message
    # the real stream is still followed (its speed, not the foreign 5 rad/s)
    assert c.state.roller_omega_rad_s == 0.0
    c.run(c.cfg.alarm_hold_s + 0.05)  # the foreign publisher stopped: the alarm expires
    assert not _alarms(c) and _start(c).accepted


def test_a_foreign_stream_does_not_keep_a_dead_sensor_alive() -> None:
    c = ready_cell()
    c.dead.add(Stream.ROLLER)
    for _ in range(40):  # 0.4 s: the real roller is silent, the foreign one goes on
        c.block()
        c.send(_foreign_roller(c.t_ns + 1))
    assert c.cell is Cell.FAULT and "roller_speed silent" in c.states()[-1].reason


def test_a_foreign_block_during_a_test_is_a_fault() -> None:
    c = ready_cell()
    _to_testing(c)
    c.send(_foreign_roller(c.t_ns + 1))
    assert c.cell is Cell.FAULT and not c.state.motor_on
    assert "alarm: sensors/roller_speed: foreign block" in c.states()[-1].reason


def test_a_wheel_switch_reading_from_the_past_is_foreign() -> None:
    c = ready_cell()
    c.t_ns += MS
    c.send(SensorObs(c.t_ns, PresenceSample(c.t_ns - 3600 * 10**9, False)))
    assert c.cell is Cell.IDLE and c.state.wheel_present  # not taken
    assert any("sensors/wheel_present: foreign message" in a for a in _alarms(c))


# ----------------------------------------------------------------------------- liveness before motion
def test_motion_is_refused_when_the_estimator_is_dead() -> None:
    c = ready_cell()
    c.dead.add(Stream.ESTIMATE)
    c.run(0.6)  # longer than the estimate limit (0.25 s in the dataclass defaults, 5 periods)
    assert c.cell is Cell.IDLE  # outside a test a silent estimator is no FAULT ...
    r = _start(c)
    assert not r.accepted and "estimate silent" in r.message  # ... but no motion starts
    c.place_wheel(False)
    c.t_ns += MS
    c.send(CalibrateCmd(c.t_ns))
    assert not _reply(c).accepted and "estimate silent" in _reply(c).message
    c.send(EStopCmd(c.t_ns + MS, True, "service"))
    c.t_ns += 2 * MS
    c.send(ResetCmd(c.t_ns))
    assert not _reply(c).accepted and "estimate silent" in _reply(c).message
    assert not c.motor()


@pytest.mark.parametrize("flag", [STATUS_SENSOR_TIMEOUT, STATUS_INVALID_INPUT, STATUS_STREAM_CONFLICT])
def test_motion_is_refused_on_estimates_that_are_not_plausible(flag: int) -> None:
    c = ready_cell()
    c.block()
    e = estimate(c.t_ns + 1, np.zeros(BLOCK))
    c.send(type(e)(**{**e.__dict__, "status": flag}))
    assert not _start(c).accepted and "estimate flagged" in _reply(c).message
    c.block()  # the next (clean) estimate block
    assert _start(c).accepted


def test_motion_is_refused_on_implausible_sensor_blocks() -> None:
    c = ready_cell()
    c.block()
    c.send(speed(c.t_ns + 2, Stream.IDLER, math.nan))
    assert not _start(c).accepted and "idler_speed carries NaN/inf speeds" in _reply(c).message


# ----------------------------------------------------------------------------- blind estimates in a test
@pytest.mark.parametrize("what", ["nan", "timeout", "conflict", "gap"])
def test_a_blind_estimate_during_a_test_stops_the_motor_in_its_own_step(what: str) -> None:
    c = ready_cell()
    _to_testing(c)
    c.block()
    slip = np.full(BLOCK, 0.05)
    status = 0
    if what == "nan":
        slip[3] = math.nan
    else:
        status = {"timeout": STATUS_SENSOR_TIMEOUT, "conflict": STATUS_STREAM_CONFLICT, "gap": STATUS_GAP}[what]
    e = estimate(c.t_ns + 1, slip)
    e = type(e)(**{**e.__dict__, "sample_status": np.full(BLOCK, status, dtype=np.uint32)})
    c.send(e)
    assert c.cell is Cell.FAULT and c.motor()[-1] == (e.t_ns, c.motor()[-1][1]) and not c.motor()[-1][1].enable
    assert "slip cut-off would be blind" in c.states()[-1].reason
    (res,) = c.results()
    assert "estimate not usable" in res.cutoff_reason


def test_flagged_samples_from_before_the_test_delivered_late_are_not_judged_blind() -> None:
    """A lagging estimator (it was busy fitting Jc) delivers flagged samples stamped before TESTING."""
    c = ready_cell()
    _to_testing(c)
    t_start = c.state.test.start_ns if c.state.test is not None else 0
    slip = np.full(BLOCK, math.nan)
    e = estimate(c.t_ns + 1, slip)
    late = type(e)(**{**e.__dict__, "stamp_ns": t_start - 200 * MS,
                      "sample_status": np.full(BLOCK, STATUS_GAP, dtype=np.uint32)})
    c.send(late)
    assert c.cell is Cell.TESTING
    straddling = type(e)(**{**e.__dict__, "t_ns": c.t_ns + 2, "stamp_ns": t_start - 5 * MS,
                            "sample_status": np.full(BLOCK, STATUS_GAP, dtype=np.uint32)})
    c.send(straddling)  # its last 5 samples are in the test
    assert c.cell is Cell.FAULT


def test_the_peaks_and_sample_count_come_from_the_tests_usable_samples() -> None:
    """Samples stamped before the test (a lagging estimator) and TRANSIENT / WARMUP samples (the
    estimator says "do not use") are left out of the result's peaks and sample count."""
    c = ready_cell()
    _to_testing(c)
    t_start = c.state.test.start_ns if c.state.test is not None else 0
    c.run(0.05)  # the blocks below are stamped inside the test
    e = estimate(c.t_ns + 1, np.full(BLOCK, 0.05), 1000.0)
    before = type(e)(**{**e.__dict__, "stamp_ns": t_start - 300 * MS, "brake_force_corrected_n": np.full(BLOCK, 9e4),
                        "mu_tire": np.full(BLOCK, 5.0)})  # a switch-on transient of the spin-up
    c.send(before)
    flagged = type(e)(**{**e.__dict__, "t_ns": c.t_ns + 2, "brake_force_corrected_n": np.full(BLOCK, 8e4),
                         "mu_tire": np.full(BLOCK, 4.0),
                         "sample_status": np.full(BLOCK, types.STATUS_TRANSIENT, dtype=np.uint32)})
    c.send(flagged)
    good = type(e)(**{**e.__dict__, "t_ns": c.t_ns + 3, "brake_force_corrected_n": np.full(BLOCK, 2000.0)})
    c.send(good)
    c.t_ns += 4 * MS
    c.send(types.StopCmd(c.t_ns))
    (res,) = c.results()
    assert res.peak_brake_force_corrected_n == 2000.0 and not res.retainer_warning
    assert res.samples == 2 * BLOCK  # the flagged block counts (its slip was judged), the late one does not
    assert res.peak_brake_force_n == 1000.0  # the uncorrected force is not the filter's: kept


def test_the_estimator_dying_during_a_test_stops_the_motor_at_the_estimate_limit() -> None:
    cfg = DriverConfig(estimate_timeout_s=0.5, stream_startup_timeout_s=10.0)
    c = ready_cell(cfg)
    _to_testing(c)
    t_last = c.t_ns
    c.send(estimate(t_last, np.full(BLOCK, 0.05)))
    c.dead.add(Stream.ESTIMATE)
    c.run(1.0, until=lambda: c.cell is not Cell.TESTING)
    assert c.cell is Cell.FAULT and "estimate silent" in c.states()[-1].reason
    # judged on the 10 ms blocks' ticks here: at most one block after the 0.5 s limit
    assert 0.5 < (c.t_ns - t_last) * 1e-9 <= 0.5 + BLOCK_NS * 1e-9


# ----------------------------------------------------------------------------- test ids
@pytest.mark.parametrize("bad", ["../x", "../../etc/passwd", "/tmp/abs", "a/b", ".hidden", "", "x" * 65, "a b",
                                 "ü", "a\nb"])
def test_unsafe_test_ids_are_refused(bad: str) -> None:
    c = ready_cell()
    if not bad:  # '' is the generated id: accepted
        assert _start(c, bad).accepted
        return
    r = _start(c, bad)
    assert not r.accepted and "is not allowed" in r.message and not c.state.motor_on
    assert len("x" * MAX_TEST_ID_LEN) == 64 and _start(c, "x" * MAX_TEST_ID_LEN).accepted


def test_a_test_id_is_unique_in_the_session_and_generated_ids_skip_taken_ones() -> None:
    c = ready_cell()
    _to_testing(c, "paper_100")
    c.t_ns += MS
    c.send(types.StopCmd(c.t_ns))
    r = _start(c, "paper_100")
    assert not r.accepted and "already used" in r.message
    c.t_ns += MS
    c.send(StartTestCmd(c.t_ns, "old", Mode.INSPECTION, frozenset({"old", "test-002"})))
    assert not _reply(c).accepted  # a record of that id is in the results folder
    c.t_ns += MS
    c.send(StartTestCmd(c.t_ns, "", Mode.INSPECTION, frozenset({"test-002"})))
    assert _reply(c).accepted and _reply(c).message == "test test-003 accepted"


def test_a_new_alarm_is_published_at_once_and_its_end_too() -> None:
    c = ready_cell()
    n = len(c.states())
    c.send(GraphObs(c.t_ns + MS, (("motor/command", 2),)))
    (st,) = c.states()[n:]
    assert st.state is Cell.IDLE and st.alarms == ("2 publishers on motor/command (one expected: a foreign "
                                                   "publisher, a second plant or controller)",)
    assert not any(s.state in MOTOR_ON_STATES for s in c.states())
    c.send(GraphObs(c.t_ns + 2 * MS, (("motor/command", 1),)))
    assert c.states()[-1].alarms == () and len(c.states()) == n + 2
