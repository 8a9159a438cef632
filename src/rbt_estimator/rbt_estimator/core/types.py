"""Core input and output records (frozen dataclasses of numpy arrays).

The input blocks (SpeedBlock, ForceBlock, PresenceSample, MotorEvent) are the shared ones of
``rbt_common.blocks``, re-exported here; this module adds the estimator's outputs and flags.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from rbt_common.blocks import (
    IDLER,
    ROLLER,
    Block,
    BoolArray,
    FloatArray,
    ForceBlock,
    IntArray,
    MotorEvent,
    PresenceSample,
    SpeedBlock,
    UIntArray,
)

__all__ = [
    "IDLER",
    "JC_PLAUSIBLE_KG_M2",
    "ROLLER",
    "STATUS_DRIVE_UNIDENTIFIED",
    "STATUS_DUPLICATE",
    "STATUS_GAP",
    "STATUS_INVALID_INPUT",
    "STATUS_LOW_SPEED",
    "STATUS_NEGATIVE_SPEED",
    "STATUS_NOT_CALIBRATED",
    "STATUS_NOT_MEASURED",
    "STATUS_OK",
    "STATUS_OUT_OF_ORDER",
    "STATUS_SATURATED",
    "STATUS_SENSOR_TIMEOUT",
    "STATUS_STREAM_CONFLICT",
    "STATUS_STREAM_MISSING",
    "STATUS_TRANSIENT",
    "STATUS_WARMUP",
    "Block",
    "BoolArray",
    "CalibrationRecord",
    "EstimateBlock",
    "FloatArray",
    "ForceBlock",
    "IntArray",
    "MotorEvent",
    "PresenceSample",
    "SpeedBlock",
    "UIntArray",
]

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
STATUS_TRANSIENT = 2048  # the model is wrong for a moment (large innovation, motor event): core/tare.py
#: the drive inertia is not identified yet: the kinematic filter runs (core/calibration.py)
STATUS_DRIVE_UNIDENTIFIED = 8192
STATUS_STREAM_CONFLICT = 4096  # a block inconsistent with its stream was dropped: core/align.py

#: flags of a sample whose inputs were not measured as such (identification skips it)
STATUS_NOT_MEASURED = STATUS_INVALID_INPUT | STATUS_GAP | STATUS_STREAM_MISSING | STATUS_SENSOR_TIMEOUT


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
    # per sample: the drive-off model produced it (after a motor switch-off: no torque-speed slope)
    drive_off: BoolArray = field(repr=False, default_factory=lambda: np.zeros(0, dtype=bool))
    # load-cell zero subtracted from every sample of the block (tare at standstill: core/tare.py) [N]
    load_cell_zero_n: float = 0.0

    @property
    def status(self) -> int:
        """OR of the per-sample flags."""
        return int(np.bitwise_or.reduce(self.sample_status)) if len(self.sample_status) else 0

    def __len__(self) -> int:
        return len(self.slip)


#: plausible range [kg m^2] of the roller-set inertia Jc of a brake tester (docs/estimator.md):
#: the paper's tester has 3.825 (Muthoriq et al. 2023, Eq. 43), the lane B tester 2.55; a roller
#: set 1000x lighter or heavier than that is a unit mistake or a corrupted record, not a tester
JC_PLAUSIBLE_KG_M2 = (1.0e-3, 1.0e3)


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
    drive_line_min_speed_rad_s: float = math.nan  # lowest speed the line was fitted at (not extrapolated)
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

    def problem(self) -> str | None:
        """Why a record marked valid cannot be used (None: it can; an invalid record has none):
        Jc not a finite number in :data:`JC_PLAUSIBLE_KG_M2`, or a negative spread."""
        if not self.valid:
            return None
        lo, hi = JC_PLAUSIBLE_KG_M2
        jc = self.inertia_jc_kg_m2
        if isinstance(jc, bool) or not isinstance(jc, int | float) or not (math.isfinite(jc) and lo <= jc <= hi):
            return (f"inertia_jc_kg_m2 = {jc!r}: implausible Jc, a valid record needs a finite number in "
                    f"[{lo:g}, {hi:g}] kg m^2")
        sd = self.inertia_jc_stddev_kg_m2
        if isinstance(sd, bool) or not isinstance(sd, int | float) or sd < 0.0:
            return f"inertia_jc_stddev_kg_m2 = {sd!r}: must be a number >= 0 (NaN: unknown)"
        return None

    @staticmethod
    def invalid(reason: str, stamp_ns: int, data_source: str, tester_configuration: str,
                method: str = "integral-ls") -> CalibrationRecord:
        return CalibrationRecord(math.nan, math.nan, 0, math.nan, method, False, reason, stamp_ns,
                                 data_source, tester_configuration)
