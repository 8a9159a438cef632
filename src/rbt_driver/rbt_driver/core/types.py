"""States, events and actions of the cell controller (plain dataclasses, no ROS types).

Times are integer nanoseconds on the driver's clock (``t_ns``: when the node received the message
or the timer fired); sample times inside an estimate block are ``stamp_ns + i * period``. A sensor
observation wraps the shared sample block of ``rbt_common.blocks``; the block's ``stamp_ns`` is the
sensor's own time stamp (header): the watchdog learns each stream's period from the spacing of
these stamps (receive times jitter with the load).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from rbt_common.blocks import ROLLER, FloatArray, ForceBlock, SensorBlock, SpeedBlock, UIntArray
from rbt_common.stamps import ns_to_s

_EMPTY = np.zeros(0)
_EMPTY_U = np.zeros(0, dtype=np.uint32)


class Cell(enum.IntEnum):
    """Cell states; the values are the constants of rbt_msgs/msg/CellState."""

    IDLE = 0  # motor off, wheel on the rollers
    WAITING_FOR_WHEEL = 1  # motor off, no wheel
    SPINNING_UP = 2  # motor on with the wheel, waiting for steady speed
    READY = 3  # steady speed with the wheel
    CALIBRATING = 4  # no-wheel calibration run (motor on without a wheel)
    TESTING = 5  # brake test running
    STOPPED = 6  # a run or test ended normally, motor off
    FAULT = 7  # an interlock tripped, motor off, needs reset
    EMERGENCY_STOP = 8  # e-stop, motor off, needs release + reset


MOTOR_ON_STATES = frozenset({Cell.SPINNING_UP, Cell.READY, Cell.CALIBRATING, Cell.TESTING})


class Mode(enum.IntEnum):
    """Test modes; the values are the constants of rbt_msgs/srv/StartTest."""

    INSPECTION = 0  # slip cut-off active
    TIRE_MODELLING = 1  # lock-up allowed for lockup_time_limit_s


class Stream(enum.Enum):
    ROLLER = "roller_speed"
    IDLER = "idler_speed"
    LOAD_CELL = "load_cell"
    PRESENCE = "wheel_present"
    ESTIMATE = "estimate"


SENSOR_STREAMS = (Stream.ROLLER, Stream.IDLER, Stream.LOAD_CELL, Stream.PRESENCE)

#: status flags of rbt_msgs/msg/BrakeEstimate the driver acts on (the values of the message; a
#: test checks them against the .msg file)
STATUS_GAP = 2
STATUS_INVALID_INPUT = 64
STATUS_SENSOR_TIMEOUT = 128
STATUS_NEGATIVE_SPEED = 256
STATUS_WARMUP = 512
STATUS_STREAM_MISSING = 1024
STATUS_TRANSIENT = 2048
STATUS_STREAM_CONFLICT = 4096
STATUS_NAMES = {STATUS_GAP: "GAP", STATUS_INVALID_INPUT: "INVALID_INPUT", STATUS_SENSOR_TIMEOUT: "SENSOR_TIMEOUT",
                STATUS_NEGATIVE_SPEED: "NEGATIVE_SPEED", STATUS_STREAM_MISSING: "STREAM_MISSING",
                STATUS_STREAM_CONFLICT: "STREAM_CONFLICT"}
#: an estimate with one of these flags is not a basis for starting motion (a gap or a missing
#: partner sample after a gap is history: the streams' silence limits judge whether they are live)
STATUS_NOT_PLAUSIBLE = STATUS_INVALID_INPUT | STATUS_SENSOR_TIMEOUT | STATUS_STREAM_CONFLICT
#: during a test, one of these (or a NaN slip) means the slip cut-off would be blind: motor off
STATUS_BLIND = STATUS_NOT_PLAUSIBLE | STATUS_GAP | STATUS_STREAM_MISSING | STATUS_NEGATIVE_SPEED
#: the estimator says "do not use" the corrected values of such a sample: left out of a test's peaks
STATUS_DO_NOT_USE = STATUS_TRANSIENT | STATUS_WARMUP


def status_names(flags: int) -> str:
    """The names of the flags the driver acts on, '|'-joined ('' when none)."""
    return "|".join(name for bit, name in STATUS_NAMES.items() if flags & bit)


# ----------------------------------------------------------------------------- events
@dataclass(frozen=True)
class SensorObs:
    """A sensor block as the driver received it (``t_ns``: receive time)."""

    t_ns: int
    block: SensorBlock

    @property
    def stream(self) -> Stream:
        b = self.block
        if isinstance(b, SpeedBlock):
            return Stream.ROLLER if b.sensor == ROLLER else Stream.IDLER
        return Stream.LOAD_CELL if isinstance(b, ForceBlock) else Stream.PRESENCE

    @property
    def stamp_ns(self) -> int:
        """The sensor's stamp of the block's first sample."""
        return self.block.stamp_ns


@dataclass(frozen=True)
class EstimateObs:
    """One estimator block (arrays of equal length, one entry per sample)."""

    t_ns: int
    stamp_ns: int
    sample_period_s: float
    slip: FloatArray
    brake_force_n: FloatArray
    brake_force_corrected_n: FloatArray
    mu: FloatArray
    mu_corrected: FloatArray
    mu_tire: FloatArray
    roller_omega_rad_s: FloatArray = field(default_factory=lambda: _EMPTY)  # empty: use the sensor's
    sample_status: UIntArray = field(default_factory=lambda: _EMPTY_U)  # STATUS_* per sample (empty: none)
    status: int = 0  # OR of the block's STATUS_* flags

    def __len__(self) -> int:
        return int(self.slip.shape[0])

    @property
    def flags(self) -> int:
        """OR of the block's flags (the block's own and its samples')."""
        per_sample = int(np.bitwise_or.reduce(self.sample_status)) if self.sample_status.shape[0] else 0
        return int(self.status) | per_sample


@dataclass(frozen=True)
class CalibrationObs:
    """An InertiaCalibration record (from the ``calibration`` topic or the calibrate service)."""

    t_ns: int
    valid: bool
    inertia_jc_kg_m2: float
    message: str


@dataclass(frozen=True)
class Tick:
    """Watchdog timer."""

    t_ns: int


@dataclass(frozen=True)
class CalibrateCmd:
    t_ns: int


@dataclass(frozen=True)
class StartTestCmd:
    t_ns: int
    test_id: str
    mode: Mode
    taken_ids: frozenset[str] = frozenset()  # ids that already have a result (the node's results_dir)
    vehicle_id: str = ""  # what is tested ('' = unknown): passed through to cell/state and the result
    tire_id: str = ""


@dataclass(frozen=True)
class StopCmd:
    t_ns: int
    reason: str = "stop requested"


@dataclass(frozen=True)
class EStopCmd:
    """E-stop: ``active`` True presses it (topic or service), False releases the topic's button."""

    t_ns: int
    active: bool
    source: str = "service"


@dataclass(frozen=True)
class ResetCmd:
    t_ns: int


@dataclass(frozen=True)
class GraphObs:
    """How many publishers each watched topic has (the node counts them on the ROS graph)."""

    t_ns: int
    publishers: tuple[tuple[str, int], ...]  # (topic relative to the namespace, count)


@dataclass(frozen=True)
class ForeignMotorObs:
    """A motor command on ``motor/command`` that this controller did not send (or a replay of one)."""

    t_ns: int
    enable: bool
    why: str  # e.g. "session 1a2b3c4d, not ours", "our sequence 12 received twice (a replay)"


@dataclass(frozen=True)
class MotorFeedbackObs:
    """``motor/status`` of the executor (plant or device): what the motor does."""

    t_ns: int
    on: bool
    held_by_us: bool  # the session holding the motor is this controller's
    session: str
    refused: int  # motor messages the executor refused so far
    reason: str
    up_to_date: bool = True  # it reflects this controller's last motor command (held by us, its sequence)


Command = CalibrateCmd | StartTestCmd | StopCmd | EStopCmd | ResetCmd
Event = (SensorObs | EstimateObs | CalibrationObs | Tick | GraphObs | ForeignMotorObs | MotorFeedbackObs
         | Command)


# ----------------------------------------------------------------------------- actions
@dataclass(frozen=True)
class MotorAction:
    enable: bool
    reason: str


@dataclass(frozen=True)
class StateAction:
    """Publish cell/state (on every transition, and when the wheel flag or a warning changes)."""

    state: Cell
    reason: str
    wheel_present: bool
    motor_on: bool
    test_id: str
    alarms: tuple[str, ...] = ()
    vehicle_id: str = ""  # of the test in test_id (its start_test request; '' = unknown)
    tire_id: str = ""


@dataclass(frozen=True)
class TestResult:
    """Result of one test (published on test/result)."""

    __test__ = False  # not a pytest test class

    test_id: str
    mode: Mode
    start_ns: int
    end_ns: int
    peak_brake_force_n: float
    peak_brake_force_corrected_n: float
    peak_efficiency: float
    peak_efficiency_corrected: float
    slip_at_peak: float
    peak_mu_tire: float
    max_slip: float
    min_roller_surface_speed_m_s: float
    cutoff_reason: str
    retainer_warning: bool
    samples: int
    vehicle_id: str = ""  # the start_test request's ('' = unknown)
    tire_id: str = ""

    @property
    def duration_s(self) -> float:
        return ns_to_s(self.end_ns - self.start_ns)


@dataclass(frozen=True)
class ResultAction:
    result: TestResult


@dataclass(frozen=True)
class ReplyAction:
    """Answer to a command event."""

    accepted: bool
    message: str


@dataclass(frozen=True)
class RequestCalibrationFit:
    """Ask the estimator to fit Jc on the calibration run that just ended."""

    run_start_ns: int
    run_end_ns: int


@dataclass(frozen=True)
class WarnAction:
    message: str


Action = MotorAction | StateAction | ResultAction | ReplyAction | RequestCalibrationFit | WarnAction
