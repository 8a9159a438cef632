"""Core input and output records (frozen dataclasses of numpy arrays)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from rbt_estimator.core.errors import InputError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
UIntArray = npt.NDArray[np.uint32]
BoolArray = npt.NDArray[np.bool_]

# Status flags: the values of rbt_msgs/msg/BrakeEstimate (kept identical; a test checks).
STATUS_OK = 0
STATUS_NOT_CALIBRATED = 1
STATUS_GAP = 2
STATUS_DUPLICATE = 4
STATUS_OUT_OF_ORDER = 8
STATUS_SATURATED = 16
STATUS_LOW_SPEED = 32
STATUS_INVALID_INPUT = 64
STATUS_SENSOR_TIMEOUT = 128
STATUS_NEGATIVE_SPEED = 256
STATUS_WARMUP = 512
STATUS_STREAM_MISSING = 1024

ROLLER = "roller"
IDLER = "idler"


def _check_period(period: float) -> None:
    if not (math.isfinite(period) and 1e-7 <= period <= 10.0):
        raise InputError(f"sample_period_s = {period!r} is outside the allowed range [1e-07, 10] s")


@dataclass(frozen=True)
class SpeedBlock:
    """Consecutive samples of one speed sensor (an encoder when counts_per_rev > 0)."""

    sensor: str
    stamp_ns: int
    first_index: int
    sample_period_s: float
    omega_rad_s: FloatArray
    count: IntArray
    counts_per_rev: int

    def __post_init__(self) -> None:
        _check_period(self.sample_period_s)
        if self.sensor not in (ROLLER, IDLER):
            raise InputError(f"sensor = {self.sensor!r}: must be 'roller' or 'idler'")
        n = len(self.omega_rad_s)
        if self.counts_per_rev > 0 and len(self.count) != n:
            raise InputError(f"{self.sensor}: {len(self.count)} counts for {n} speed samples")
        if self.counts_per_rev < 0:
            raise InputError(f"counts_per_rev = {self.counts_per_rev} must be >= 0")
        if self.first_index < 0:
            raise InputError(f"first_index = {self.first_index} must be >= 0")

    def __len__(self) -> int:
        return len(self.omega_rad_s)


@dataclass(frozen=True)
class ForceBlock:
    """Consecutive load-cell samples [N], positive when the wheel brakes."""

    stamp_ns: int
    first_index: int
    sample_period_s: float
    force_n: FloatArray
    range_min_n: float = math.nan  # load-cell range reported by the sensor; NaN: use the config
    range_max_n: float = math.nan

    def __post_init__(self) -> None:
        _check_period(self.sample_period_s)
        if self.first_index < 0:
            raise InputError(f"first_index = {self.first_index} must be >= 0")

    def __len__(self) -> int:
        return len(self.force_n)


@dataclass(frozen=True)
class PresenceSample:
    """Wheel-present switch reading."""

    stamp_ns: int
    present: bool


@dataclass(frozen=True)
class MotorEvent:
    """The drive motor was switched on (enabled) or off at stamp_ns (a known input of the model).

    It applies from the first roller sample with stamp >= stamp_ns (see `core.estimator`)."""

    stamp_ns: int
    enabled: bool


Block = SpeedBlock | ForceBlock | PresenceSample | MotorEvent  # an input of the estimator


@dataclass(frozen=True)
class EstimateBlock:
    """Estimator output for consecutive samples of the estimator grid (the roller's)."""

    stamp_ns: int
    first_index: int
    sample_period_s: float
    segment: int  # filter segment (increments at every filter restart)
    roller_omega_rad_s: FloatArray
    idler_omega_rad_s: FloatArray
    roller_alpha_rad_s2: FloatArray
    slip: FloatArray
    brake_force_n: FloatArray
    brake_force_corrected_n: FloatArray
    mu: FloatArray
    mu_corrected: FloatArray
    mu_tire: FloatArray
    sample_status: UIntArray
    inertia_jc_kg_m2: float
    roller_counts_per_rev: int
    idler_counts_per_rev: int
    # aligned raw inputs and filter states (for the offline smoother and for calibration)
    roller_angle_rad: FloatArray = field(repr=False)
    idler_angle_rad: FloatArray = field(repr=False)
    load_torque_nm: FloatArray = field(repr=False)
    wheel_present: BoolArray = field(repr=False)
    roller_state: FloatArray = field(repr=False)
    idler_state: FloatArray = field(repr=False)
    # per sample: index into the motor-event transient of the roller filter (-1: steady state);
    # 0 marks the sample a motor event applies from (the smoother needs it)
    transient_index: IntArray = field(repr=False, default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def status(self) -> int:
        """OR of the per-sample flags."""
        return int(np.bitwise_or.reduce(self.sample_status)) if len(self.sample_status) else 0

    def __len__(self) -> int:
        return len(self.slip)


@dataclass(frozen=True)
class CalibrationRecord:
    """A Jc identification result with provenance."""

    inertia_jc_kg_m2: float
    inertia_jc_stddev_kg_m2: float
    sample_count: int
    residual_rms_nm: float
    method: str
    valid: bool
    message: str
    stamp_ns: int
    data_source: str
    tester_configuration: str
    load_cell_offset_n: float = 0.0
    viscous_coefficient_nm_s_rad: float = 0.0
    # identified from the same no-wheel run (core/drive.py); NaN = not identified
    load_cell_sigma_n: float = math.nan  # load-cell noise, 1 sigma
    drive_free_accel_rad_s2: float = math.nan  # a0 of alpha_free(omega) = a0 - a1*omega (drive alone)
    drive_free_accel_slope_1_s: float = math.nan  # a1
    drive_free_accel_slope_stddev_1_s: float = math.nan
    drive_no_load_speed_rad_s: float = math.nan  # omega where alpha_free = 0
    # identified from braking data (a no-wheel run cannot identify it: docs/estimator.md)
    drive_inertia_kg_m2: float = math.nan
    drive_inertia_stddev_kg_m2: float = math.nan
    drive_inertia_source: str = ""

    @property
    def drive_torque_slope_nm_s_rad(self) -> float:
        """b = (J_d + Jc)*a1 [N m s/rad] at the roller (NaN until J_d is identified)."""
        return (self.drive_inertia_kg_m2 + self.inertia_jc_kg_m2) * self.drive_free_accel_slope_1_s

    @property
    def drive_stall_torque_nm(self) -> float:
        """T0 = (J_d + Jc)*a0 [N m] at the roller (NaN until J_d is identified)."""
        return (self.drive_inertia_kg_m2 + self.inertia_jc_kg_m2) * self.drive_free_accel_rad_s2

    @staticmethod
    def invalid(reason: str, stamp_ns: int, data_source: str, tester_configuration: str,
                method: str = "integral-ls") -> CalibrationRecord:
        return CalibrationRecord(math.nan, math.nan, 0, math.nan, method, False, reason, stamp_ns,
                                 data_source, tester_configuration)
