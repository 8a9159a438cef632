"""What the estimator learns of the cell from measured data, and how the filter uses it.

- :func:`calibrate_run` — a no-wheel spin-up (the calibration run): Jc (core/inertia.py), the
  load-cell zero and noise, the drive's free-acceleration line (core/drive.py). One record.
- :func:`identify_drive` — braking data of a wheel test: the drive-side inertia J_d (not
  identifiable without a wheel; core/drive.py explains why), added to the record.
- :func:`with_calibration` — the filter configuration for a record: the identified load-cell
  noise, and the drive model J_d, b = (J_d + Jc)*a1 once J_d is known (the kinematic filter before).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import replace

import numpy as np
from rbt_common.stamps import sample_stamps_ns

from rbt_estimator.core import drive
from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.errors import IdentificationError
from rbt_estimator.core.estimator import inertia_samples, run_batch, smooth
from rbt_estimator.core.inertia import calibrate
from rbt_estimator.core.types import Block, BoolArray, CalibrationRecord, EstimateBlock, MotorEvent

__all__ = ["calibrate_run", "identify_drive", "needs_redesign", "with_calibration"]

#: a newly identified drive inertia within this fraction (or 2 sigma) of the one in use keeps the filter
REDESIGN_RELATIVE = 0.02


def calibrate_run(blocks: Sequence[EstimateBlock], config: EstimatorConfig, stamp_ns: int,
                  data_source: str) -> CalibrationRecord:
    """Jc, load-cell zero and noise, and the drive's free acceleration of one no-wheel run."""
    rec = calibrate(inertia_samples(blocks, config), config, stamp_ns, data_source)
    if not rec.valid:
        return rec
    sigma_n, _ = drive.load_cell_noise(blocks, config.lever_arm_m)
    zero_nm = rec.load_cell_offset_n * config.lever_arm_m
    notes = [rec.message]
    if math.isfinite(sigma_n):
        notes.append(f"load-cell noise {sigma_n:.3g} N")
    try:
        free = drive.free_acceleration(smooth(config, blocks, rec.inertia_jc_kg_m2), rec.inertia_jc_kg_m2, zero_nm,
                                       config.lever_arm_m)
    except IdentificationError as exc:
        notes.append(f"drive characteristic not identified ({exc.reason}: {exc})")
        return replace(rec, load_cell_sigma_n=sigma_n, message="; ".join(notes))
    notes.append(f"drive free acceleration {free.a0_rad_s2:.4g} - {free.a1_1_s:.4g} (+- {free.a1_stddev_1_s:.2g})"
                 f" * omega rad/s^2, no-load speed {free.omega_max_rad_s:.4g} rad/s")
    return replace(rec, load_cell_sigma_n=sigma_n, drive_free_accel_rad_s2=free.a0_rad_s2,
                   drive_free_accel_slope_1_s=free.a1_1_s, drive_free_accel_slope_stddev_1_s=free.a1_stddev_1_s,
                   drive_no_load_speed_rad_s=free.omega_max_rad_s,
                   drive_line_min_speed_rad_s=free.omega_min_rad_s, message="; ".join(notes))


def _free(rec: CalibrationRecord) -> drive.FreeAcceleration:
    return drive.FreeAcceleration(rec.drive_free_accel_rad_s2, rec.drive_free_accel_slope_1_s, math.nan,
                                  rec.drive_free_accel_slope_stddev_1_s, 0, rec.drive_line_min_speed_rad_s,
                                  rec.drive_no_load_speed_rad_s)


def _motor_on(blocks: Sequence[EstimateBlock], inputs: Sequence[Block]) -> BoolArray | None:
    """The motor state at every estimated sample from the inputs' motor commands (None: no commands).

    A command applies from the first sample stamped at or after it (as the filter's events)."""
    events = sorted(((b.stamp_ns, b.enabled) for b in inputs if isinstance(b, MotorEvent)), key=lambda e: e[0])
    if not events:
        return None
    t = np.concatenate([sample_stamps_ns(b.stamp_ns, len(b), b.sample_period_s) for b in blocks])
    stamps = np.array([e[0] for e in events], dtype=np.int64)
    states = np.array([e[1] for e in events], dtype=bool)
    j = np.searchsorted(stamps, t, side="right") - 1
    return np.asarray(np.where(j >= 0, states[np.maximum(j, 0)], True), dtype=np.bool_)


def identify_drive(record: CalibrationRecord, config: EstimatorConfig, test_blocks: Iterable[Block],
                   source: str, motor_on_only: bool = True) -> CalibrationRecord:
    """The record with J_d identified on a wheel test's input blocks (unchanged + reason if not).

    Runs the kinematic filter (no drive model) and its smoother on the test to get alpha, then
    the one-parameter least squares of core/drive.py over the braking samples. The sigma includes
    the effect of the free-acceleration slope's own uncertainty. With ``motor_on_only`` the
    samples at which the motor commands of the blocks (MotorEvent) say the motor is off are left
    out (the model T_drive = (J_d + Jc)*alpha_free holds only while the drive is on; before the
    first command the motor counts as on).
    """
    if not (record.valid and math.isfinite(record.drive_free_accel_slope_1_s)):
        raise IdentificationError("not_identifiable", "the calibration record has no drive characteristic")
    blocks = list(test_blocks)
    kin = with_calibration(config, record).replace(drive_inertia_kg_m2=0.0, drive_damping_nm_s_rad=0.0)
    est = run_batch(kin, blocks, record.inertia_jc_kg_m2)
    sm = smooth(kin, est)
    if not sm:
        raise IdentificationError("too_few_samples", "no samples in the test data")
    alpha = np.concatenate([b.roller_alpha_rad_s2 for b in sm])
    motor_on = _motor_on(sm, blocks) if motor_on_only else None
    # the line is used only over the speeds it was fitted on (an induction motor's curve bends below)
    jc = record.inertia_jc_kg_m2
    di = drive.drive_inertia(sm, alpha, jc, _free(record), motor_on)
    spread = []
    for k in (-1.0, 1.0):
        a1 = record.drive_free_accel_slope_1_s + k * record.drive_free_accel_slope_stddev_1_s
        alt = replace(record, drive_free_accel_slope_1_s=a1,
                      drive_free_accel_rad_s2=a1 * record.drive_no_load_speed_rad_s)
        try:
            spread.append(drive.drive_inertia(sm, alpha, jc, _free(alt), motor_on).inertia_kg_m2)
        except IdentificationError:
            spread.append(math.nan)
    slope_term = 0.5 * abs(spread[1] - spread[0]) if all(math.isfinite(v) for v in spread) else math.inf
    sigma = math.hypot(di.stddev_kg_m2, slope_term)
    return replace(record, drive_inertia_kg_m2=di.inertia_kg_m2, drive_inertia_stddev_kg_m2=sigma,
                   drive_inertia_source=f"{source} ({di.samples} braking samples)")


def with_calibration(config: EstimatorConfig, record: CalibrationRecord | None) -> EstimatorConfig:
    """The filter configuration for what a record identified (unchanged fields where it did not)."""
    if record is None or not record.valid:
        return config
    changes: dict[str, float] = {}
    if math.isfinite(record.load_cell_sigma_n) and record.load_cell_sigma_n > 0.0:
        changes["load_cell_sigma_n"] = record.load_cell_sigma_n
    jd = record.drive_inertia_kg_m2
    b = record.drive_torque_slope_nm_s_rad
    if math.isfinite(jd) and jd > 0.0 and math.isfinite(b) and b >= 0.0:
        changes["drive_inertia_kg_m2"] = jd
        changes["drive_damping_nm_s_rad"] = b
    return config.replace(**changes) if changes else config


def needs_redesign(current: EstimatorConfig, new: EstimatorConfig, drive_inertia_stddev_kg_m2: float) -> bool:
    """Whether a running filter must be redesigned for ``new``: not when only the drive inertia moved,
    and by less than 2 sigma or REDESIGN_RELATIVE of the one in use."""
    if new == current:
        return False
    same_model = (current.use_drive_model and new.use_drive_model
                  and new.load_cell_sigma_n == current.load_cell_sigma_n)
    tolerance = max(2.0 * drive_inertia_stddev_kg_m2, REDESIGN_RELATIVE * current.drive_inertia_kg_m2)
    return not (same_model and abs(new.drive_inertia_kg_m2 - current.drive_inertia_kg_m2) <= tolerance)
