"""Per-sample outputs from the filter states: speeds, acceleration, slip, brake force, mu (raw and
inertia-corrected) and the status flags that depend on them. Shared by the causal path and the
offline smoother (which recomputes the outputs from smoothed states)."""

from __future__ import annotations

import math

import numpy as np

from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.types import (
    STATUS_INVALID_INPUT,
    STATUS_LOW_SPEED,
    STATUS_NEGATIVE_SPEED,
    STATUS_NOT_CALIBRATED,
    STATUS_SENSOR_TIMEOUT,
    BoolArray,
    FloatArray,
    UIntArray,
)


def compute_outputs(  # noqa: PLR0917
    config: EstimatorConfig, jc: float, xr: FloatArray, xi: FloatArray,
                    C_roller: FloatArray, flags_in: UIntArray,
                    idler_ok: BoolArray) -> tuple[dict[str, FloatArray], UIntArray]:
    """Per-sample outputs from filter states (shared by the causal and the smoothed path)."""
    flags = flags_in.copy()
    rows = []
    for i in range(C_roller.shape[0]):  # fixed summation order (block-split invariant)
        acc: FloatArray | None = None
        for j in range(C_roller.shape[1]):
            c = float(C_roller[i, j])
            if c == 0.0:  # exact zeros add nothing (the states are finite)
                continue
            term = xr[:, j].copy() if c == 1.0 else xr[:, j] * c
            acc = term if acc is None else np.add(acc, term, out=acc)
        rows.append(acc if acc is not None else np.zeros(len(xr)))
    omega_r, alpha, U = rows[0], rows[1], rows[2]
    omega_i = np.where(idler_ok, xi[:, 1], np.nan)
    rr = config.roller_radius_m
    bf = U / rr
    if math.isfinite(jc):
        bfc = (U - jc * alpha) / rr
    else:
        bfc = np.full(len(U), np.nan)
        flags |= STATUS_NOT_CALIBRATED
    slow = ~(omega_r > config.min_slip_speed_rad_s)
    flags[slow] |= STATUS_LOW_SPEED
    flags[omega_r < -config.min_slip_speed_rad_s] |= STATUS_NEGATIVE_SPEED
    with np.errstate(divide="ignore", invalid="ignore"):
        slip = 1.0 - (config.idler_radius_m * omega_i) / (rr * omega_r)
    slip[slow] = np.nan
    invalid = (flags & STATUS_INVALID_INPUT) != 0
    missing_force = (flags & STATUS_SENSOR_TIMEOUT) != 0
    for arr in (bf, bfc, alpha):
        arr[invalid | missing_force] = np.nan
    W = config.wheel_load_n
    return {"roller_omega_rad_s": omega_r, "idler_omega_rad_s": omega_i, "roller_alpha_rad_s2": alpha,
            "slip": slip, "brake_force_n": bf, "brake_force_corrected_n": bfc, "mu": bf / W,
            "mu_corrected": bfc / W, "mu_tire": bfc / config.normal_force_n}, flags
