"""The cell controller: a pure state machine ``step(config, state, event) -> (state, actions)``.

The node turns messages, service calls and a watchdog timer into events (``core.types``) and
executes the returned actions (motor command first, then ``cell/state``, results, replies), so all
decisions are here and are unit-tested without ROS. Every check runs on the event that carries the
offending data (the estimate or sensor block), not on a slow timer; the timer only detects silence.

Rules (see the package README for the table):

* The motor runs only with a wheel on the rollers (SPINNING_UP, READY, TESTING), except the explicit
  no-wheel calibration run (CALIBRATING), which is refused while a wheel is detected and aborted
  (FAULT) if one appears.
* A start request spins the rollers up, waits for steady speed (READY) and starts the test
  (TESTING). The test ends (motor off, STOPPED, a result) on: the slip cut-off (inspection mode),
  the lock-up time limit (tire-modelling mode), the roller speed under load below the minimum,
  the maximum test duration, or a stop request.
* FAULT (motor off, result if a test was running): the wheel leaving the rollers during a test, a
  stream silent longer than max(its timeout, ``watchdog_periods`` x its own period) once it has
  appeared (``sensor_timeout_s``; the switch ``presence_timeout_s``; estimates during a test
  ``estimate_timeout_s``), a stream never received within ``stream_startup_timeout_s`` of the
  driver's start, a wheel during calibration, no steady speed in time.
* EMERGENCY_STOP from the e-stop topic or service, from any state. FAULT and EMERGENCY_STOP need a
  reset (refused while the cause persists: silent sensors, e-stop button still pressed).
* Retainer warning when the tire's peak friction mu_p (mu_tire, averaged) reaches sin(beta)
  (paper Eq. 23): published with the state and in the result; the test goes on.
* Liveness before motion: calibrate, start_test and reset are refused unless every stream is
  live (sensors and estimates, judged on their silence limits), the last sensor blocks are
  plausible (finite, the load cell not saturated), the last estimate carries none of the
  not-plausible flags, and no alarm is active. During a test an estimate with a NaN slip or a
  blind flag (gap, invalid input, sensor timeout, missing partner, stream conflict, negative
  speed) is a FAULT in that estimate's step: the slip cut-off is never blind.
* Alarms (published in cell/state): a sensor block foreign to its stream (rbt_common.continuity),
  more than one publisher on a watched topic, a motor command this controller did not send, the
  motor executor refusing commands or held by another session, the motor on or the rollers
  accelerating while the motor is commanded off. Motion is refused while an alarm is active; an
  alarm raised in motion is a FAULT; the motor on / rollers accelerating with the motor off is a
  FAULT in any state, with the motor command re-asserted off.
* Test ids: a safe character set (letters, digits, ``._-``, starting with a letter or digit), at
  most ``MAX_TEST_ID_LEN`` characters, unique in the session (and not already in the results).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace

import numpy as np
from rbt_common.blocks import FloatArray, ForceBlock, PresenceSample, SpeedBlock
from rbt_common.continuity import GuardLimits, StreamGuard, Verdict, check
from rbt_common.stamps import NS_PER_S

from rbt_driver.core.config import DriverConfig
from rbt_driver.core.detectors import PeakTracker, SteadyWindow
from rbt_driver.core.types import (
    MOTOR_ON_STATES,
    SENSOR_STREAMS,
    STATUS_BLIND,
    STATUS_DO_NOT_USE,
    STATUS_NOT_PLAUSIBLE,
    Action,
    CalibrateCmd,
    CalibrationObs,
    Cell,
    EstimateObs,
    EStopCmd,
    Event,
    ForeignMotorObs,
    GraphObs,
    Mode,
    MotorAction,
    MotorFeedbackObs,
    ReplyAction,
    RequestCalibrationFit,
    ResetCmd,
    ResultAction,
    SensorObs,
    StartTestCmd,
    StateAction,
    StopCmd,
    Stream,
    TestResult,
    Tick,
    WarnAction,
    status_names,
)

#: stamp spacings kept per stream for its period (the median rejects on-change reports and gaps)
PERIOD_HISTORY = 5
#: test ids: a safe file-name character set, starting with a letter or digit
TEST_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
MAX_TEST_ID_LEN = 64
#: longest vehicle_id / tire_id of a start_test request (free printable text: a VIN, a DOT code)
MAX_TAG_LEN = 128
#: the driver's topics, relative to the namespace, and how many publishers each may have
WATCHED_PUBLISHERS = {"sensors/roller_speed": 1, "sensors/idler_speed": 1, "sensors/load_cell": 1,
                      "sensors/wheel_present": 1, "estimate": 1, "motor/command": 1, "motor/heartbeat": 1}
#: the runaway window starts this long after the motor went off (the block means lag the switch)
RUNAWAY_SETTLE_NS = 30_000_000
#: the motor command is re-asserted at most this often [ns]
REASSERT_EVERY_NS = 100_000_000
#: stream integrity tolerances (rbt_common.continuity; the estimator uses the same)
GUARD_LIMITS = GuardLimits()


@dataclass(frozen=True)
class Alarm:
    """An active alarm: ``until_ns`` None = until its condition clears, else when it expires."""

    key: str
    text: str
    until_ns: int | None = None


@dataclass(frozen=True)
class StreamLive:
    """One stream's watchdog record: last receive time, last sensor stamp, recent stamp spacings."""

    last_ns: int
    stamp_ns: int | None = None
    spacings_ns: tuple[int, ...] = ()

    @property
    def period_ns(self) -> int | None:
        """Median spacing of the stream's sensor stamps (None until two stamped messages)."""
        if not self.spacings_ns:
            return None
        return sorted(self.spacings_ns)[len(self.spacings_ns) // 2]

    def seen(self, t_ns: int, stamp_ns: int | None) -> StreamLive:
        sp = self.spacings_ns
        if stamp_ns is not None and self.stamp_ns is not None and stamp_ns > self.stamp_ns:
            sp = (*sp[-(PERIOD_HISTORY - 1):], stamp_ns - self.stamp_ns)
        return StreamLive(t_ns, stamp_ns if stamp_ns is not None else self.stamp_ns, sp)


@dataclass(frozen=True)
class Liveness:
    """Watchdog records of the streams seen since the driver started (absent: never seen)."""

    streams: tuple[tuple[Stream, StreamLive], ...] = ()

    def record(self, stream: Stream) -> StreamLive | None:
        for s, r in self.streams:
            if s is stream:
                return r
        return None

    def get(self, stream: Stream) -> int | None:
        """Receive time of the stream's last message (None: never seen)."""
        r = self.record(stream)
        return None if r is None else r.last_ns

    def seen(self, stream: Stream, t_ns: int, stamp_ns: int | None = None) -> Liveness:
        old = self.record(stream)
        new = StreamLive(t_ns, stamp_ns) if old is None else old.seen(t_ns, stamp_ns)
        return Liveness((*((s, r) for s, r in self.streams if s is not stream), (stream, new)))


def silence_limit_ns(cfg: DriverConfig, stream: Stream, live: Liveness) -> int:
    """The stream's silence limit: max(its configured timeout, watchdog_periods x its period).

    The period is the median spacing of its sensor stamps (unknown until two messages: the
    configured timeout alone). Capped at ``stream_startup_timeout_s``, the longest silence tolerated.
    """
    floor = {Stream.PRESENCE: cfg.presence_timeout_s, Stream.ESTIMATE: cfg.estimate_timeout_s}.get(
        stream, cfg.sensor_timeout_s)
    limit = round(floor * NS_PER_S)
    r = live.record(stream)
    period = None if r is None else r.period_ns
    if period is not None:
        limit = max(limit, round(cfg.watchdog_periods * period))
    return min(limit, round(cfg.stream_startup_timeout_s * NS_PER_S))


@dataclass(frozen=True)
class TestRun:
    """A running test."""

    __test__ = False

    test_id: str
    mode: Mode
    start_ns: int
    tracker: PeakTracker
    vehicle_id: str = ""  # the start_test request's ('' = unknown)
    tire_id: str = ""
    slip_over: int = 0  # consecutive samples at or above the cut-off
    slip_crossing: float = math.nan  # slip of the first of them
    lockup_since_ns: int | None = None
    low_speed_since_ns: int | None = None
    min_surface_speed_m_s: float = math.nan  # lowest roller surface speed while under load
    retainer_warned: bool = False
    last_estimate_ns: int | None = None


@dataclass(frozen=True)
class DriverState:
    cell: Cell = Cell.WAITING_FOR_WHEEL
    reason: str = "driver started"
    wheel_present: bool | None = None  # None until the switch reported
    motor_on: bool = False
    entered_ns: int = 0  # when the current state was entered
    started_ns: int = 0  # when the driver started (the "stream never appeared" limit counts from here)
    live: Liveness = field(default_factory=Liveness)
    roller_omega_rad_s: float = math.nan  # last roller block mean
    steady: SteadyWindow = field(default_factory=SteadyWindow)
    steady_since_ns: int | None = None  # calibration run: steady speed reached at
    pending: StartTestCmd | None = None  # test to start once the rollers are steady
    test: TestRun | None = None
    last_test_id: str = ""
    last_test_vehicle_tire: tuple[str, str] = ("", "")  # vehicle_id, tire_id of last_test_id
    tests_started: int = 0
    calibration: CalibrationObs | None = None
    awaiting_fit: bool = False
    estop_button: bool = False  # the e-stop topic's last value
    last_tick_ns: int | None = None
    last_test_end_ns: int | None = None  # when the last test was cut off (STOPPED)
    alarms: tuple[Alarm, ...] = ()
    guards: tuple[tuple[Stream, StreamGuard], ...] = ()  # sensor stream integrity
    presence_stamp_ns: int | None = None  # stamp of the last wheel-switch reading taken
    implausible: tuple[tuple[Stream, str], ...] = ()  # sensors whose last block is not plausible
    estimate_flags: int = 0  # flags of the last estimate block
    motor_changed_ns: int = 0  # when the motor command last changed
    last_command_ns: int = 0  # when the last motor command (a change or a re-assertion) was sent
    feedback_since_ns: int | None = None  # first motor/status received
    runaway: SteadyWindow = field(default_factory=SteadyWindow)  # roller speed with the motor off
    feedback: MotorFeedbackObs | None = None  # last motor/status
    last_reassert_ns: int | None = None
    used_test_ids: frozenset[str] = frozenset()


def initial_state(t_ns: int = 0) -> DriverState:
    return DriverState(entered_ns=t_ns, started_ns=t_ns, motor_changed_ns=t_ns, last_command_ns=t_ns)


def startup_actions(s: DriverState) -> list[Action]:
    """What the node publishes once at start: the motor off (latched) and the initial state."""
    return [MotorAction(False, "driver started: motor off"), _publish(s)]


# ----------------------------------------------------------------------------- helpers
def _publish(s: DriverState) -> StateAction:
    if s.test is not None:
        tid, (vid, tire) = s.test.test_id, (s.test.vehicle_id, s.test.tire_id)
    elif s.pending is not None:
        tid, (vid, tire) = s.pending.test_id, (s.pending.vehicle_id, s.pending.tire_id)
    else:
        tid, (vid, tire) = s.last_test_id, s.last_test_vehicle_tire
    return StateAction(s.cell, s.reason, bool(s.wheel_present), s.motor_on, tid, tuple(a.text for a in s.alarms),
                       vid, tire)


def _go(s: DriverState, cell: Cell, reason: str, t_ns: int, out: list[Action]) -> DriverState:
    """Transition (motor command first when the motor state changes, then the state publication)."""
    motor = cell in MOTOR_ON_STATES
    if motor != s.motor_on:
        out.append(MotorAction(motor, reason))
        s = replace(s, motor_changed_ns=t_ns, last_command_ns=t_ns, runaway=SteadyWindow())
    if cell in (Cell.SPINNING_UP, Cell.CALIBRATING) and s.cell != cell:
        s = replace(s, steady=SteadyWindow(), steady_since_ns=None)
    if cell not in (Cell.SPINNING_UP, Cell.READY):
        s = replace(s, pending=None)
    s = replace(s, cell=cell, reason=reason, motor_on=motor, entered_ns=t_ns)
    out.append(_publish(s))
    return s


def _idle_cell(s: DriverState) -> Cell:
    return Cell.IDLE if s.wheel_present else Cell.WAITING_FOR_WHEEL


WATCHED_STREAMS = (*SENSOR_STREAMS, Stream.ESTIMATE)


def _ms(ns: int) -> str:
    return f"{ns / NS_PER_S * 1e3:.0f} ms"


def _dead_streams(cfg: DriverConfig, s: DriverState, t_ns: int) -> list[str]:
    """Streams that went silent, or never appeared within ``stream_startup_timeout_s`` of the start.

    A stream's watchdog arms with its first message; its limit is ``silence_limit_ns``. The estimate
    stream is judged for silence during a test only (counted from the test's start at the earliest).
    """
    dead = []
    never_ns = round(cfg.stream_startup_timeout_s * NS_PER_S)
    for st in WATCHED_STREAMS:
        last = s.live.get(st)
        if last is None:
            if t_ns - s.started_ns > never_ns:
                dead.append(f"{st.value} never received within {cfg.stream_startup_timeout_s:g} s of the "
                            "driver's start")
            continue
        if st is Stream.ESTIMATE:
            if s.cell is not Cell.TESTING or s.test is None:
                continue
            last = max(last, s.test.start_ns)
        limit = silence_limit_ns(cfg, st, s.live)
        if t_ns - last > limit:
            dead.append(f"{st.value} silent for {_ms(t_ns - last)} > {_ms(limit)}")
    return dead


def _not_alive(cfg: DriverConfig, s: DriverState, t_ns: int) -> list[str]:
    """Why motion may not start: streams missing or silent (estimates too, in every state), sensor
    blocks or estimates not plausible, active alarms (calibrate, start_test and reset are refused)."""
    bad = []
    for st in WATCHED_STREAMS:
        last = s.live.get(st)
        if last is None:
            bad.append(f"{st.value} never received")
            continue
        limit = silence_limit_ns(cfg, st, s.live)
        if t_ns - last > limit:
            bad.append(f"{st.value} silent for {_ms(t_ns - last)} > {_ms(limit)}")
    bad += [f"{st.value} {why}" for st, why in s.implausible]
    if s.estimate_flags & STATUS_NOT_PLAUSIBLE:
        bad.append(f"estimate flagged {status_names(s.estimate_flags & STATUS_NOT_PLAUSIBLE)}")
    bad += [f"alarm: {a.text}" for a in s.alarms]
    return bad


def _end_test(s: DriverState, t_ns: int, cell: Cell, reason: str, out: list[Action]) -> DriverState:
    """Motor off, publish the result and the transition."""
    run = s.test
    if run is not None:
        tr = run.tracker
        out_res = TestResult(
            test_id=run.test_id, mode=run.mode, start_ns=run.start_ns, end_ns=t_ns,
            peak_brake_force_n=tr.peak_brake_force_n, peak_brake_force_corrected_n=tr.peak_brake_force_corrected_n,
            peak_efficiency=tr.peak_mu, peak_efficiency_corrected=tr.peak_mu_corrected,
            slip_at_peak=tr.reported_slip_at_peak, peak_mu_tire=tr.peak_mu_tire, max_slip=tr.max_slip,
            min_roller_surface_speed_m_s=run.min_surface_speed_m_s, cutoff_reason=reason,
            retainer_warning=run.retainer_warned, samples=tr.samples, vehicle_id=run.vehicle_id, tire_id=run.tire_id)
        s = replace(s, test=None, last_test_id=run.test_id, last_test_vehicle_tire=(run.vehicle_id, run.tire_id),
                    last_test_end_ns=t_ns)
        s = _go(s, cell, reason, t_ns, out)
        out.append(ResultAction(out_res))
        return s
    return _go(s, cell, reason, t_ns, out)


def _stop_everything(s: DriverState, t_ns: int, cell: Cell, reason: str, out: list[Action]) -> DriverState:
    """Go to FAULT / EMERGENCY_STOP / STOPPED from any state (ends a running test)."""
    s = replace(s, awaiting_fit=False)
    return _end_test(s, t_ns, cell, reason, out)


# ----------------------------------------------------------------------------- alarms
def _alarm(cfg: DriverConfig, s: DriverState, t_ns: int, out: list[Action], *, key: str, text: str,
           held: bool = True) -> DriverState:
    """Raise (or refresh) an alarm; ``held``: it expires ``alarm_hold_s`` after its last raise, else
    it stays until :func:`_clear_alarm`. A new alarm is logged; an alarm in motion is a FAULT."""
    until = t_ns + round(cfg.alarm_hold_s * NS_PER_S) if held else None
    old = next((a for a in s.alarms if a.key == key), None)
    s = replace(s, alarms=(*(a for a in s.alarms if a.key != key), Alarm(key, text, until)))
    if old is None or old.text != text:
        out.append(WarnAction(f"alarm: {text}"))
    if s.cell in MOTOR_ON_STATES:
        s = _stop_everything(s, t_ns, Cell.FAULT, f"alarm: {text}: motor off", out)
    return s


def _clear_alarm(s: DriverState, key: str) -> DriverState:
    if not any(a.key == key for a in s.alarms):
        return s
    return replace(s, alarms=tuple(a for a in s.alarms if a.key != key))


def _expire_alarms(s: DriverState, t_ns: int) -> DriverState:
    keep = tuple(a for a in s.alarms if a.until_ns is None or t_ns < a.until_ns)
    return s if len(keep) == len(s.alarms) else replace(s, alarms=keep)


def _reassert(s: DriverState, t_ns: int, why: str, out: list[Action]) -> DriverState:
    """Send the commanded motor state again (rate-limited)."""
    if s.last_reassert_ns is not None and t_ns - s.last_reassert_ns < REASSERT_EVERY_NS:
        return s
    out.append(MotorAction(s.motor_on, f"re-asserted motor {'on' if s.motor_on else 'off'}: {why}"))
    return replace(s, last_reassert_ns=t_ns, last_command_ns=t_ns)


def _motor_fault(cfg: DriverConfig, s: DriverState, t_ns: int, out: list[Action], *, key: str,
                 text: str) -> DriverState:
    """The motor does not obey (on, or the rollers speeding up, while commanded off): alarm, FAULT from
    any state, the motor command re-asserted off."""
    s = _alarm(cfg, s, t_ns, out, key=key, text=text)
    if s.cell is not Cell.FAULT and s.cell is not Cell.EMERGENCY_STOP:
        s = _stop_everything(s, t_ns, Cell.FAULT, f"{text}: motor re-asserted off", out)
        s = replace(s, last_reassert_ns=None)  # the first detection re-asserts at once
    return _reassert(s, t_ns, text, out)


def _guard_of(s: DriverState, st: Stream) -> StreamGuard:
    for k, g in s.guards:
        if k is st:
            return g
    return StreamGuard()


def _integrity(cfg: DriverConfig, s: DriverState, ev: SensorObs, out: list[Action]) -> tuple[DriverState, bool]:
    """Judge a sensor block against its stream; False: foreign, dropped (an alarm)."""
    b, st = ev.block, ev.stream
    if isinstance(b, PresenceSample):
        tol = round(GUARD_LIMITS.stamp_tolerance_s * NS_PER_S)
        if s.presence_stamp_ns is not None and b.stamp_ns < s.presence_stamp_ns - tol:
            why = (f"reading stamped {(s.presence_stamp_ns - b.stamp_ns) / NS_PER_S:.3f} s before the previous "
                   "one")
            return _alarm(cfg, s, ev.t_ns, out, key=f"integrity:{st.value}",
                          text=f"sensors/{st.value}: foreign message ({why})"), False
        return replace(s, presence_stamp_ns=b.stamp_ns), True
    g, verdict, _skip, why = check(_guard_of(s, st), b.stamp_ns, b.first_index, len(b), b.sample_period_s,
                                   lim=GUARD_LIMITS)
    s = replace(s, guards=(*((k, x) for k, x in s.guards if k is not st), (st, g)))
    if verdict is Verdict.ACCEPT:
        return s, True
    kind = "foreign block" if verdict is Verdict.FOREIGN else "stream re-based"
    s = _alarm(cfg, s, ev.t_ns, out, key=f"integrity:{st.value}", text=f"sensors/{st.value}: {kind} ({why})")
    return s, verdict is Verdict.SWITCH


def _plausibility(cfg: DriverConfig, s: DriverState, ev: SensorObs) -> DriverState:
    """Record whether the stream's last block is plausible (finite values, load cell in range)."""
    b, st = ev.block, ev.stream
    why = ""
    if isinstance(b, SpeedBlock) and len(b):
        if not np.all(np.isfinite(b.omega_rad_s)):
            why = "carries NaN/inf speeds"
        elif float(np.min(b.omega_rad_s)) < -cfg.standstill_speed_rad_s:
            why = f"turning backwards ({float(np.min(b.omega_rad_s)):.2f} rad/s)"
    elif isinstance(b, ForceBlock) and len(b):
        f = b.force_n
        if not np.all(np.isfinite(f)):
            why = "carries NaN/inf forces"
        elif (math.isfinite(b.range_max_n) and float(np.max(f)) >= b.range_max_n) or (
                math.isfinite(b.range_min_n) and float(np.min(f)) <= b.range_min_n):
            why = "saturated (at the end of its range)"
    old = dict(s.implausible).get(st, "")
    if why == old:
        return s
    rest = tuple((k, w) for k, w in s.implausible if k is not st)
    return replace(s, implausible=(*rest, (st, why)) if why else rest)


def _on_graph(cfg: DriverConfig, s: DriverState, ev: GraphObs, out: list[Action]) -> DriverState:
    for topic, count in ev.publishers:
        allowed = WATCHED_PUBLISHERS.get(topic)
        if allowed is None:
            continue
        key = f"publishers:{topic}"
        if count > allowed:
            s = _alarm(cfg, s, ev.t_ns, out, key=key, held=False,
                       text=f"{count} publishers on {topic} (one expected: a foreign publisher, a second plant or "
                       "controller)")
        else:
            s = _clear_alarm(s, key)
    return s


def _on_foreign_motor(cfg: DriverConfig, s: DriverState, ev: ForeignMotorObs, out: list[Action]) -> DriverState:
    s = _alarm(cfg, s, ev.t_ns, out, key="motor:foreign",
               text=f"foreign motor command (enable {str(ev.enable).lower()}: {ev.why})")
    return _reassert(s, ev.t_ns, "a foreign motor command was seen", out)


def _on_feedback(cfg: DriverConfig, s: DriverState, ev: MotorFeedbackObs, out: list[Action]) -> DriverState:
    """motor/status. It is judged only when it reflects the last command sent (the executor applies a
    command a block later and reports every 0.1 s: an older report says nothing about it)."""
    prev = s.feedback
    s = replace(s, feedback=ev, feedback_since_ns=ev.t_ns if s.feedback_since_ns is None else s.feedback_since_ns)
    if ev.session and not ev.held_by_us:
        s = _alarm(cfg, s, ev.t_ns, out, key="motor:session", held=False,
                   text=f"the motor is held by another controller session ({ev.session[:8]})")
    else:
        s = _clear_alarm(s, "motor:session")
    if prev is not None and ev.refused > prev.refused:
        # a constant text: refreshing the alarm does not republish the state (motor/status has the reason)
        s = _alarm(cfg, s, ev.t_ns, out, key="motor:refused",
                   text="the motor refused commands that are not this controller's (see motor/status)")
    if not _feedback_current(s):
        return s
    s = _clear_alarm(s, "motor:not_taken")
    if ev.on and not s.motor_on:
        return _motor_fault(cfg, s, ev.t_ns, out, key="motor:disobeys",
                            text=f"motor on (motor/status: {ev.reason}) while the controller commands off")
    if not ev.on and s.motor_on and s.cell in MOTOR_ON_STATES:
        return _stop_everything(s, ev.t_ns, Cell.FAULT, f"the motor did not switch on (motor/status: {ev.reason})",
                                out)
    return s


def _feedback_current(s: DriverState) -> bool:
    """The last motor/status reflects the last command sent (received after it, its sequence)."""
    fb = s.feedback
    return fb is not None and fb.up_to_date and fb.t_ns >= s.last_command_ns


def _check_feedback(cfg: DriverConfig, s: DriverState, t_ns: int, out: list[Action]) -> DriverState:
    """An executor that reports (motor/status) but has not taken the last command within
    ``motor_feedback_timeout_s`` (counted from the command, or from its first report)."""
    fb = s.feedback
    if fb is None or s.feedback_since_ns is None or _feedback_current(s) or (fb.session and not fb.held_by_us):
        return s  # no feedback (hardware without it), up to date, or held by another session (an alarm)
    since = max(s.last_command_ns, s.feedback_since_ns)
    if t_ns - since <= round(cfg.motor_feedback_timeout_s * NS_PER_S) or any(a.key == "motor:not_taken"
                                                                           for a in s.alarms):
        return s
    return _alarm(cfg, s, t_ns, out, key="motor:not_taken", held=False,
                  text=f"the motor did not take the last command within {cfg.motor_feedback_timeout_s:g} s "
                  f"(motor/status: {fb.reason})")


def _check_runaway(cfg: DriverConfig, s: DriverState, ev: SensorObs, w_mean: float, out: list[Action]) -> DriverState:
    """Rollers speeding up while the motor is commanded off."""
    if s.motor_on or ev.t_ns - s.motor_changed_ns < RUNAWAY_SETTLE_NS:
        return s
    win = s.runaway.add(ev.t_ns, w_mean, cfg.runaway_window_s)
    s = replace(s, runaway=win)
    if win.span_s() < SteadyWindow.MIN_COVERAGE * cfg.runaway_window_s:
        return s
    a = win.slope_rad_s2()
    if math.isfinite(a) and a > cfg.runaway_accel_rad_s2 and win.mean_rad_s() > cfg.standstill_speed_rad_s:
        return _motor_fault(cfg, s, ev.t_ns, out, key="motor:runaway",
                            text=f"rollers accelerating at {a:.1f} rad/s^2 ({w_mean:.2f} rad/s) while the motor is "
                            "commanded off")
    return s


# ----------------------------------------------------------------------------- checks
def _check_silence(cfg: DriverConfig, s: DriverState, t_ns: int, out: list[Action]) -> DriverState:
    if s.cell in (Cell.FAULT, Cell.EMERGENCY_STOP):
        return s
    dead = _dead_streams(cfg, s, t_ns)
    if dead:
        return _stop_everything(s, t_ns, Cell.FAULT, "sensor timeout: " + "; ".join(dead), out)
    return s


def _check_durations(cfg: DriverConfig, s: DriverState, t_ns: int, out: list[Action]) -> DriverState:
    elapsed_s = (t_ns - s.entered_ns) / NS_PER_S
    if s.cell is Cell.TESTING and s.test is not None and (t_ns - s.test.start_ns) / NS_PER_S >= cfg.max_test_duration_s:
        return _end_test(s, t_ns, Cell.STOPPED,
                         f"maximum test duration {cfg.max_test_duration_s:g} s reached", out)
    if s.cell is Cell.SPINNING_UP and elapsed_s >= cfg.spin_up_timeout_s:
        return _stop_everything(s, t_ns, Cell.FAULT,
                                f"spin-up: no steady roller speed within {cfg.spin_up_timeout_s:g} s", out)
    if s.cell is Cell.CALIBRATING and s.steady_since_ns is None and elapsed_s >= cfg.calibration_timeout_s:
        return _stop_everything(s, t_ns, Cell.FAULT,
                                f"calibration run: no steady roller speed within {cfg.calibration_timeout_s:g} s",
                                out)
    return s


def _start_test_now(s: DriverState, cmd: StartTestCmd, t_ns: int, cfg: DriverConfig,
                    out: list[Action]) -> DriverState:
    run = TestRun(test_id=cmd.test_id, mode=cmd.mode, start_ns=t_ns, tracker=PeakTracker(cfg.peak_window_samples),
                  vehicle_id=cmd.vehicle_id, tire_id=cmd.tire_id)
    s = replace(s, test=run, pending=None)
    mode = "tire-modelling" if cmd.mode is Mode.TIRE_MODELLING else "inspection"
    return _go(s, Cell.TESTING, f"test {cmd.test_id} started ({mode} mode)", t_ns, out)


def _on_roller(cfg: DriverConfig, s: DriverState, ev: SensorObs, block: SpeedBlock,
               out: list[Action]) -> DriverState:
    w_mean = float(block.omega_rad_s.mean()) if len(block) else math.nan  # the block's mean speed
    s = replace(s, roller_omega_rad_s=w_mean)
    s = _check_runaway(cfg, s, ev, w_mean, out)
    if s.cell not in (Cell.SPINNING_UP, Cell.CALIBRATING):
        return s
    s = replace(s, steady=s.steady.add(ev.t_ns, w_mean, cfg.steady_window_s))
    rr = cfg.roller_radius_m
    if s.cell is Cell.SPINNING_UP:
        min_w = cfg.min_roller_surface_speed_under_load_m_s / rr
        if s.steady.steady(cfg.steady_window_s, cfg.steady_accel_tol_rad_s2, min_w):
            w = s.steady.mean_rad_s()
            s = _go(s, Cell.READY, f"steady roller speed {w:.2f} rad/s ({w * rr * 3.6:.2f} km/h)", ev.t_ns, out)
            if s.pending is not None:
                s = _start_test_now(s, s.pending, ev.t_ns, cfg, out)
        return s
    # calibration run
    if s.steady_since_ns is None:
        min_w = cfg.min_calibration_surface_speed_m_s / rr
        if s.steady.steady(cfg.steady_window_s, cfg.steady_accel_tol_rad_s2, min_w):
            s = replace(s, steady_since_ns=ev.t_ns)
    if s.steady_since_ns is not None and ev.t_ns - s.steady_since_ns >= round(cfg.calibration_settle_s * NS_PER_S):
        w = s.steady.mean_rad_s()
        run_start = s.entered_ns
        s = _go(s, Cell.STOPPED, f"calibration run complete: steady {w:.2f} rad/s after "
                f"{(s.steady_since_ns - run_start) / NS_PER_S:.2f} s", ev.t_ns, out)
        s = replace(s, awaiting_fit=True)
        if cfg.request_calibration_fit:
            out.append(RequestCalibrationFit(run_start, ev.t_ns))
    return s


def _on_presence(cfg: DriverConfig, s: DriverState, t: int, present: bool, out: list[Action]) -> DriverState:
    if s.wheel_present is not None and present == s.wheel_present:
        return s
    first = s.wheel_present is None
    s = replace(s, wheel_present=present)
    what = "wheel detected on the rollers" if present else "wheel left the rollers"
    if first and not present:
        what = "no wheel on the rollers"
    c = s.cell
    if (c is Cell.STOPPED and not present and s.last_test_end_ns is not None
            and t - s.last_test_end_ns <= round(cfg.wheel_loss_attribution_s * NS_PER_S)):
        # The idler drops with the wheel, so a leaving wheel shows as a slip jump that may reach the
        # driver (through the estimator) just before the switch does: the test then stopped on that
        # slip an instant ago. Report what happened: the wheel left during the test.
        return _go(s, Cell.FAULT, f"wheel left the rollers during test {s.last_test_id} (it was cut off "
                   f"{(t - s.last_test_end_ns) / NS_PER_S * 1e3:.0f} ms before: {s.reason})", t, out)
    if c in (Cell.IDLE, Cell.WAITING_FOR_WHEEL, Cell.STOPPED):
        return _go(s, _idle_cell(s), what, t, out)
    if c is Cell.CALIBRATING and present:
        return _stop_everything(s, t, Cell.FAULT, "wheel detected during the no-wheel calibration run: "
                                "calibration aborted, motor off", out)
    if c in (Cell.SPINNING_UP, Cell.READY) and not present:
        return _go(s, Cell.WAITING_FOR_WHEEL, what + ": motor off", t, out)
    if c is Cell.TESTING and not present:
        tid = s.test.test_id if s.test is not None else ""
        return _end_test(s, t, Cell.FAULT, f"wheel left the rollers during test {tid}: test aborted, "
                         "motor off", out)
    # FAULT / EMERGENCY_STOP (or a state where the flag changes nothing): republish the flag
    out.append(_publish(s))
    return s


def _for_peaks(ev: EstimateObs, k0: int) -> EstimateObs:
    """What a test's peaks and sample count are computed from: the estimate's samples of the test
    (from index k0; a lagging estimator also delivers older ones during it), the corrected values of
    samples the estimator flags "do not use" (TRANSIENT, WARMUP) NaN (so outside every average)."""
    n = len(ev)
    sl = slice(k0, n)
    if ev.sample_status.shape[0] == n:
        bad = (ev.sample_status[sl] & STATUS_DO_NOT_USE) != 0
    else:
        bad = np.full(n - k0, bool(ev.status & STATUS_DO_NOT_USE))

    def masked(a: FloatArray) -> FloatArray:
        out = np.asarray(a, dtype=np.float64)[sl].copy()
        out[bad] = np.nan
        return out

    return replace(ev, stamp_ns=ev.stamp_ns + round(k0 * ev.sample_period_s * NS_PER_S), slip=ev.slip[sl],
                   brake_force_n=ev.brake_force_n[sl], mu=ev.mu[sl], brake_force_corrected_n=masked(
                       ev.brake_force_corrected_n), mu_corrected=masked(ev.mu_corrected), mu_tire=masked(ev.mu_tire),
                   roller_omega_rad_s=ev.roller_omega_rad_s[sl] if ev.roller_omega_rad_s.shape[0] == n
                   else ev.roller_omega_rad_s,
                   sample_status=ev.sample_status[sl] if ev.sample_status.shape[0] == n else ev.sample_status)


def _on_estimate(cfg: DriverConfig, s: DriverState, ev: EstimateObs, out: list[Action]) -> DriverState:
    if s.cell is not Cell.TESTING or s.test is None:
        return s
    # judged on the samples of the test only: a lagging estimator delivers samples stamped before
    # the test's start (READY, SPINNING_UP) during it; the cut-off below runs on those as well
    n = len(ev)
    period_ns = ev.sample_period_s * NS_PER_S
    in_test = (ev.stamp_ns + np.round(np.arange(n) * period_ns)) >= s.test.start_ns
    if ev.sample_status.shape[0] == n:
        blind = int(np.bitwise_or.reduce(ev.sample_status[in_test])) & STATUS_BLIND if in_test.any() else 0
    else:
        blind = (ev.status & STATUS_BLIND) if in_test.any() else 0
    n_nan = int(np.count_nonzero(~np.isfinite(ev.slip[in_test])))
    if blind or n_nan:
        what = "; ".join(x for x in (f"flags {status_names(blind)}" if blind else "",
                                     f"{n_nan} NaN slip sample(s)" if n_nan else "") if x)
        return _end_test(s, ev.t_ns, Cell.FAULT, f"estimate not usable during test {s.test.test_id} ({what}): "
                         "motor off, the slip cut-off would be blind", out)
    k0 = int(np.argmax(in_test)) if in_test.any() else n
    run = replace(s.test, last_estimate_ns=ev.t_ns, tracker=s.test.tracker.update(_for_peaks(ev, k0)))
    rr = cfg.roller_radius_m
    omega = ev.roller_omega_rad_s if ev.roller_omega_rad_s.shape[0] == n else np.full(n, s.roller_omega_rad_s)
    slip_l = ev.slip.tolist()
    bf_l = ev.brake_force_n.tolist()
    om_l = omega.tolist()
    cutoff = cfg.slip_cutoff
    over = run.slip_over
    crossing = run.slip_crossing
    lock_since = run.lockup_since_ns
    low_since = run.low_speed_since_ns
    vmin = run.min_surface_speed_m_s
    reason = ""
    for i in range(n):
        ti = ev.stamp_ns + round(i * period_ns)
        sl = slip_l[i]
        if run.mode is Mode.INSPECTION and math.isfinite(sl):
            if sl >= cutoff:
                crossing = sl if over == 0 else crossing
                over += 1
            else:
                over = 0
            if over >= cfg.slip_confirm_samples:
                # the reason names the slip where it crossed the cut-off (the trip is confirmed
                # slip_confirm_samples - 1 samples later; past the tire's peak slip grows ~2 %/ms)
                reason = f"slip cut-off {crossing * 100:.1f} % >= {cutoff * 100:.1f} %"
                break
        if run.mode is Mode.TIRE_MODELLING and math.isfinite(sl):
            if sl >= cfg.lockup_slip:
                lock_since = ti if lock_since is None else lock_since
                if ti - lock_since >= round(cfg.lockup_time_limit_s * NS_PER_S):
                    reason = (f"lock-up time limit {cfg.lockup_time_limit_s:g} s reached "
                              f"(slip {sl * 100:.1f} %)")
                    break
            else:
                lock_since = None
        bf = bf_l[i]
        v = om_l[i] * rr
        if math.isfinite(bf) and bf >= cfg.load_threshold_n and math.isfinite(v):
            vmin = v if not math.isfinite(vmin) else min(vmin, v)
            if v < cfg.min_roller_surface_speed_under_load_m_s:
                low_since = ti if low_since is None else low_since
                if ti - low_since >= round(cfg.min_speed_confirm_s * NS_PER_S):
                    reason = (f"roller speed {v * 3.6:.2f} km/h under load below the minimum "
                              f"{cfg.min_roller_surface_speed_under_load_m_s * 3.6:.2f} km/h")
                    break
            else:
                low_since = None
        elif math.isfinite(v):
            low_since = None
    run = replace(run, slip_over=over, slip_crossing=crossing, lockup_since_ns=lock_since, low_speed_since_ns=low_since,
                  min_surface_speed_m_s=vmin)
    mu_p = run.tracker.peak_mu_tire
    if not run.retainer_warned and math.isfinite(mu_p) and mu_p >= cfg.sin_beta:
        run = replace(run, retainer_warned=True)
        msg = (f"retainer warning: tire peak friction mu_p = {mu_p:.3f} >= sin(beta) = {cfg.sin_beta:.3f}: "
               "the vehicle may move backwards, chock the non-tested wheel")
        s = replace(s, test=run, reason=msg)
        out.append(WarnAction(msg))
        out.append(_publish(s))
    s = replace(s, test=run)
    if reason:
        return _end_test(s, ev.t_ns, Cell.STOPPED, reason, out)
    return s


def _on_calibration(s: DriverState, ev: CalibrationObs, out: list[Action]) -> DriverState:
    s = replace(s, calibration=ev if ev.valid or s.calibration is None or not s.calibration.valid else s.calibration)
    if s.awaiting_fit:
        verdict = "valid" if ev.valid else "INVALID"
        s = replace(s, awaiting_fit=False,
                    reason=f"calibration {verdict}: Jc = {ev.inertia_jc_kg_m2:.4f} kg m^2 ({ev.message})")
        out.append(_publish(s))
    return s


# ----------------------------------------------------------------------------- commands
def _refuse(s: DriverState, msg: str, out: list[Action]) -> DriverState:
    out.append(ReplyAction(False, msg))
    return s


def _on_calibrate(cfg: DriverConfig, s: DriverState, ev: CalibrateCmd, out: list[Action]) -> DriverState:
    t = ev.t_ns
    if s.cell in (Cell.FAULT, Cell.EMERGENCY_STOP):
        return _refuse(s, f"calibration refused: cell in {s.cell.name} ({s.reason}); reset first", out)
    if s.cell not in (Cell.IDLE, Cell.WAITING_FOR_WHEEL, Cell.STOPPED):
        return _refuse(s, f"calibration refused: cell busy ({s.cell.name})", out)
    if s.wheel_present is None:
        return _refuse(s, "calibration refused: the wheel-present switch has not reported yet", out)
    if s.wheel_present:
        return _refuse(s, "calibration refused: a wheel is detected on the rollers (the calibration run is "
                       "a no-wheel run; remove the wheel)", out)
    bad = _not_alive(cfg, s, t)
    if bad:
        return _refuse(s, "calibration refused: not ready for motion: " + "; ".join(bad), out)
    if cfg.calibration_requires_standstill and not abs(s.roller_omega_rad_s) <= cfg.standstill_speed_rad_s:
        return _refuse(s, f"calibration refused: rollers turning at {s.roller_omega_rad_s:.2f} rad/s; the run "
                       f"starts from rest (< {cfg.standstill_speed_rad_s:g} rad/s)", out)
    s = _go(s, Cell.CALIBRATING, "no-wheel calibration run: motor on", t, out)
    out.append(ReplyAction(True, "calibration run started"))
    return s


def _on_start(cfg: DriverConfig, s: DriverState, ev: StartTestCmd, out: list[Action]) -> DriverState:
    t = ev.t_ns
    if s.cell in (Cell.FAULT, Cell.EMERGENCY_STOP):
        return _refuse(s, f"test refused: cell in {s.cell.name} ({s.reason}); reset first", out)
    if not s.wheel_present:
        return _refuse(s, "test refused: no wheel on the rollers (the motor runs only with a wheel present)", out)
    if s.cell not in (Cell.IDLE, Cell.STOPPED, Cell.READY):
        return _refuse(s, f"test refused: cell busy ({s.cell.name})", out)
    if (ev.mode is Mode.TIRE_MODELLING and cfg.require_calibration_for_tire_modelling
            and (s.calibration is None or not s.calibration.valid)):
        return _refuse(s, "test refused: tire-modelling mode needs a valid inertia calibration (run calibrate "
                       "without the wheel first)", out)
    bad = _not_alive(cfg, s, t)
    if bad:
        return _refuse(s, "test refused: not ready for motion: " + "; ".join(bad), out)
    for what, value in (("vehicle_id", ev.vehicle_id), ("tire_id", ev.tire_id)):
        if len(value) > MAX_TAG_LEN or not value.isprintable():
            return _refuse(s, f"test refused: {what} {value[:80]!r} is not allowed (printable text, at most "
                           f"{MAX_TAG_LEN} characters; '' = unknown)", out)
    taken = s.used_test_ids | ev.taken_ids
    if ev.test_id:
        tid = ev.test_id
        if len(tid) > MAX_TEST_ID_LEN or not TEST_ID_PATTERN.fullmatch(tid):
            return _refuse(s, f"test refused: test id {tid[:80]!r} is not allowed (letters, digits and ._- only, "
                           f"starting with a letter or digit, at most {MAX_TEST_ID_LEN} characters)", out)
        if tid in taken:
            return _refuse(s, f"test refused: test id {tid!r} was already used in this session (ids are unique: "
                           "a result is never replaced)", out)
    else:
        k = s.tests_started + 1
        while f"test-{k:03d}" in taken:
            k += 1
        tid = f"test-{k:03d}"
    cmd = replace(ev, test_id=tid)
    s = replace(s, tests_started=s.tests_started + 1, used_test_ids=s.used_test_ids | {tid})
    if s.cell is Cell.READY:
        s = _start_test_now(s, cmd, t, cfg, out)
    else:
        s = replace(s, pending=cmd)
        s = _go(s, Cell.SPINNING_UP, f"spin-up for test {tid}: motor on", t, out)
    out.append(ReplyAction(True, f"test {tid} accepted"))
    return s


def _on_stop(cfg: DriverConfig, s: DriverState, ev: StopCmd, out: list[Action]) -> DriverState:
    if s.cell in MOTOR_ON_STATES:
        s = _stop_everything(s, ev.t_ns, Cell.STOPPED, ev.reason, out)
        out.append(ReplyAction(True, "stopped"))
        return s
    out.append(ReplyAction(True, f"nothing to stop ({s.cell.name})"))
    return s


def _on_estop(cfg: DriverConfig, s: DriverState, ev: EStopCmd, out: list[Action]) -> DriverState:
    if ev.source == "topic":
        s = replace(s, estop_button=ev.active)
    if not ev.active:
        out.append(ReplyAction(True, "e-stop released (reset to leave EMERGENCY_STOP)"))
        return s
    if s.cell is not Cell.EMERGENCY_STOP:
        s = _stop_everything(s, ev.t_ns, Cell.EMERGENCY_STOP, f"emergency stop ({ev.source}): motor off", out)
    out.append(ReplyAction(True, "emergency stop"))
    return s


def _on_reset(cfg: DriverConfig, s: DriverState, ev: ResetCmd, out: list[Action]) -> DriverState:
    if s.cell not in (Cell.FAULT, Cell.EMERGENCY_STOP):
        out.append(ReplyAction(True, f"nothing to reset ({s.cell.name})"))
        return s
    if s.cell is Cell.EMERGENCY_STOP and s.estop_button:
        return _refuse(s, "reset refused: the e-stop button is still pressed", out)
    bad = _not_alive(cfg, replace(s, cell=Cell.IDLE), ev.t_ns)
    if bad:
        return _refuse(s, "reset refused: not ready for motion: " + "; ".join(bad), out)
    s = _go(s, _idle_cell(s), f"reset from {s.cell.name}", ev.t_ns, out)
    out.append(ReplyAction(True, "reset"))
    return s


# ----------------------------------------------------------------------------- step
_EVENT_TYPES = (SensorObs, EstimateObs, CalibrationObs, Tick, GraphObs, ForeignMotorObs, MotorFeedbackObs,
                CalibrateCmd, StartTestCmd, StopCmd, EStopCmd, ResetCmd)

def step(cfg: DriverConfig, s: DriverState, ev: Event) -> tuple[DriverState, list[Action]]:
    """Advance the machine by one event; returns the new state and the actions to execute in order."""
    out: list[Action] = []
    if not isinstance(ev, _EVENT_TYPES):
        raise TypeError(f"unknown driver event {type(ev).__name__}")
    t = ev.t_ns
    alarms_before = tuple(a.text for a in s.alarms)
    taken = True  # the event is used (a foreign sensor block is not)
    if isinstance(ev, SensorObs):
        s, taken = _integrity(cfg, s, ev, out)
        if taken:
            s = replace(s, live=s.live.seen(ev.stream, t, ev.stamp_ns))
            s = _plausibility(cfg, s, ev)
    elif isinstance(ev, EstimateObs):
        s = replace(s, live=s.live.seen(Stream.ESTIMATE, t, ev.stamp_ns), estimate_flags=ev.flags)
    if isinstance(ev, Tick):
        s = _expire_alarms(s, t)
        # Silence is judged on watchdog ticks only. A tick that comes much later than the previous
        # one means this process was not scheduled: its queued sensor messages have not been
        # delivered yet, so that tick only re-arms the watchdog (no false sensor timeout).
        prev, s = s.last_tick_ns, replace(s, last_tick_ns=t)
        if prev is not None and t - prev <= round(cfg.watchdog_stall_s * NS_PER_S):
            s = _check_silence(cfg, s, t, out)
        s = _check_feedback(cfg, s, t, out)
    if isinstance(ev, SensorObs):
        if not taken:
            pass
        elif isinstance(ev.block, SpeedBlock) and ev.stream is Stream.ROLLER:
            s = _on_roller(cfg, s, ev, ev.block, out)
        elif isinstance(ev.block, PresenceSample):
            s = _on_presence(cfg, s, t, ev.block.present, out)
    elif isinstance(ev, EstimateObs):
        s = _on_estimate(cfg, s, ev, out)
    elif isinstance(ev, CalibrationObs):
        s = _on_calibration(s, ev, out)
    elif isinstance(ev, CalibrateCmd):
        s = _on_calibrate(cfg, s, ev, out)
    elif isinstance(ev, StartTestCmd):
        s = _on_start(cfg, s, ev, out)
    elif isinstance(ev, StopCmd):
        s = _on_stop(cfg, s, ev, out)
    elif isinstance(ev, EStopCmd):
        s = _on_estop(cfg, s, ev, out)
    elif isinstance(ev, ResetCmd):
        s = _on_reset(cfg, s, ev, out)
    elif isinstance(ev, GraphObs):
        s = _on_graph(cfg, s, ev, out)
    elif isinstance(ev, ForeignMotorObs):
        s = _on_foreign_motor(cfg, s, ev, out)
    elif isinstance(ev, MotorFeedbackObs):
        s = _on_feedback(cfg, s, ev, out)
    s = _check_durations(cfg, s, t, out)
    if tuple(a.text for a in s.alarms) != alarms_before:
        last = next((a for a in reversed(out) if isinstance(a, StateAction)), None)
        if last is None or last != _publish(s):
            out.append(_publish(s))
    return s, out


class Driver:
    """Stateful wrapper: ``Driver(config).step(event) -> actions``."""

    def __init__(self, config: DriverConfig, t_ns: int = 0) -> None:
        self.config = config
        self.state = initial_state(t_ns)

    def step(self, event: Event) -> list[Action]:
        self.state, actions = step(self.config, self.state, event)
        return actions
