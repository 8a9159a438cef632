"""Sample blocks and events exchanged by the cores (frozen dataclasses of numpy arrays, ROS-free).

A block holds consecutive samples of one sensor stream: the stamp [ns] of its first sample
(sample i is at ``rbt_common.stamps.sample_stamps_ns``), the stream index of its first sample
(gaps and duplicates are detected on it) and the sample period. The estimator consumes all of
them; the driver's watchdog and state machine observe them with their receive times. Messages
are converted to blocks by ``rbt_tools.sensor_blocks`` (the ROS side).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rbt_common.errors import BlockError

__all__ = [
    "IDLER",
    "ROLLER",
    "Block",
    "BoolArray",
    "FloatArray",
    "ForceBlock",
    "IntArray",
    "MotorEvent",
    "PresenceSample",
    "SensorBlock",
    "SpeedBlock",
    "UIntArray",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
UIntArray = npt.NDArray[np.uint32]
BoolArray = npt.NDArray[np.bool_]

ROLLER = "roller"  # SpeedBlock.sensor of the roller encoder (the estimator grid)
IDLER = "idler"  # SpeedBlock.sensor of the idler encoder

PERIOD_MIN_S = 1e-7
PERIOD_MAX_S = 10.0


def _check_common(first_index: int, period_s: float) -> None:
    if not (math.isfinite(period_s) and PERIOD_MIN_S <= period_s <= PERIOD_MAX_S):
        raise BlockError(f"sample_period_s = {period_s!r} is outside the allowed range "
                         f"[{PERIOD_MIN_S:g}, {PERIOD_MAX_S:g}] s")
    if first_index < 0:
        raise BlockError(f"first_index = {first_index} must be >= 0")


@dataclass(frozen=True)
class SpeedBlock:
    """Consecutive samples of one speed sensor (an encoder when counts_per_rev > 0)."""

    sensor: str  # ROLLER or IDLER
    stamp_ns: int
    first_index: int
    sample_period_s: float
    omega_rad_s: FloatArray
    count: IntArray  # cumulative encoder counts (ignored when counts_per_rev == 0)
    counts_per_rev: int  # 0: a speed-only sensor

    def __post_init__(self) -> None:
        _check_common(self.first_index, self.sample_period_s)
        if self.sensor not in (ROLLER, IDLER):
            raise BlockError(f"sensor = {self.sensor!r}: must be {ROLLER!r} or {IDLER!r}")
        n = len(self.omega_rad_s)
        if self.counts_per_rev > 0 and len(self.count) != n:
            raise BlockError(f"{self.sensor}: {len(self.count)} counts for {n} speed samples")
        if self.counts_per_rev < 0:
            raise BlockError(f"counts_per_rev = {self.counts_per_rev} must be >= 0")

    def __len__(self) -> int:
        return len(self.omega_rad_s)


@dataclass(frozen=True)
class ForceBlock:
    """Consecutive load-cell samples [N], positive when the wheel brakes."""

    stamp_ns: int
    first_index: int
    sample_period_s: float
    force_n: FloatArray
    range_min_n: float = math.nan  # load-cell range reported by the sensor; NaN: not reported
    range_max_n: float = math.nan

    def __post_init__(self) -> None:
        _check_common(self.first_index, self.sample_period_s)

    def __len__(self) -> int:
        return len(self.force_n)


@dataclass(frozen=True)
class PresenceSample:
    """Wheel-present switch reading at stamp_ns."""

    stamp_ns: int
    present: bool


@dataclass(frozen=True)
class MotorEvent:
    """The drive motor was switched on (enabled) or off at stamp_ns (a known input of the model).

    The estimator applies it from the first roller sample with stamp >= stamp_ns."""

    stamp_ns: int
    enabled: bool


SensorBlock = SpeedBlock | ForceBlock | PresenceSample  # what a sensor publishes
Block = SensorBlock | MotorEvent  # an input of the estimator
