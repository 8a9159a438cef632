"""The drive's characteristic and the load-cell noise, identified from measured data.

The filter's drive model is J_d*alpha = T_drive - U, with U = L*F_l the load-cell torque and the
drive torque T_drive = T0 - b*omega (plus a slowly varying rest the filter tracks). What the
model needs — J_d, T0, b and the load-cell noise — is identified here; nothing is taken from the
plant's motor keys.

**No-wheel spin-up (calibration run).** With no wheel, U - U0 = Jc*alpha (paper Eq. 38 with
F_x = 0; U0 the load-cell zero), so the roller acceleration is *measured by the load cell*,
alpha = (U - U0)/Jc, without differentiating the encoder. Against the encoder speed it gives the
drive's free-acceleration line

    alpha_free(omega) = T_drive(omega) / (J_d + Jc) = a0 - a1*omega,

fitted by least squares over the spin-up past its steepest point (where the speed passes through
the test's operating range). ``a0`` [rad/s^2] and ``a1`` [1/s] are the stall-acceleration and
slope of the drive normalised by the total inertia. **J_d itself cannot be identified on a
no-wheel run**: the drive torque is not measured, and scaling T_drive and J_d together leaves every
no-wheel signal unchanged (the rollers and the drive turn as one body; the load cell only sees
Jc*alpha). It is identifiable as soon as something other than the drive loads the rollers:

**Braking data.** With a wheel braking, T_drive(omega) = (J_d + Jc)*alpha_free(omega) and
J_d*alpha = T_drive - U give, per sample,

    J_d * (alpha - alpha_free(omega)) = Jc*alpha_free(omega) - U,

a one-parameter least-squares problem, well conditioned while the brake pulls the roller speed
down (alpha far below alpha_free). alpha there comes from the kinematic (drive-free) smoother.
Then T0 = (J_d + Jc)*a0 and b = (J_d + Jc)*a1.

**Load-cell noise** is estimated from the sample-to-sample differences of the run (robust to the signal).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rbt_estimator.core.errors import IdentificationError
from rbt_estimator.core.types import STATUS_NOT_MEASURED, STATUS_SATURATED, EstimateBlock

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: time over which the errors of filtered samples are correlated (for honest sigmas)
CORRELATION_TIME_S = 0.01
#: fewest rest samples for a load-cell noise estimate (sigma to ~10 % at 1 sigma)
MIN_REST_SAMPLES = 50
#: fewest spin-up samples for the free-acceleration line (a stiff induction motor passes its linear
#: range in a few ms; the load cell measures alpha there to ~1 %)
MIN_LINE_SAMPLES = 5
#: the line is fitted where alpha_free is below this fraction of its maximum (past the steepest point):
#: the part of the curve nearest the no-load speed, where a test runs (an induction motor is linear there)
LINE_MAX_FRACTION = 0.5
#: ... and above this fraction (near the no-load speed the relative error of alpha grows)
LINE_MIN_FRACTION = 0.05
#: braking samples: |alpha - alpha_free| above this many rad/s^2 (the braking excitation)
MIN_BRAKING_DEFICIT_RAD_S2 = 1.0
#: fewest samples at the steady no-load speed
MIN_STEADY_SAMPLES = 20
#: fewest braking samples for J_d
MIN_BRAKING_SAMPLES = 100
#: J_d is accepted when its relative 1-sigma uncertainty is below this
MAX_RELATIVE_SIGMA = 0.05
_BAD = STATUS_NOT_MEASURED | STATUS_SATURATED


@dataclass(frozen=True)
class FreeAcceleration:
    """alpha_free(omega) = a0 - a1*omega of the drive alone (no wheel), with 1-sigma errors."""

    a0_rad_s2: float
    a1_1_s: float
    a0_stddev_rad_s2: float
    a1_stddev_1_s: float
    samples: int
    omega_min_rad_s: float
    omega_max_rad_s: float  # the steady no-load speed (alpha_free = 0)

    def at(self, omega_rad_s: FloatArray) -> FloatArray:
        return self.a0_rad_s2 - self.a1_1_s * omega_rad_s


@dataclass(frozen=True)
class DriveInertia:
    inertia_kg_m2: float
    stddev_kg_m2: float
    samples: int


def _inflation(sample_period_s: float) -> float:
    """Neighbouring samples' errors are correlated (filtered signals are not white): sigmas of the
    one-parameter fits are inflated by sqrt(samples per CORRELATION_TIME_S) - a conservative sigma."""
    return math.sqrt(max(1.0, CORRELATION_TIME_S / sample_period_s))


def _slope_sigma(resid: FloatArray, x: FloatArray, inflate: float) -> float:
    """1-sigma of the least-squares slope of y = k*x from its residuals."""
    return math.sqrt(float(resid @ resid) / max(1, len(x) - 1) / float(x @ x)) * inflate


def _concat(blocks: Sequence[EstimateBlock], name: str) -> FloatArray:
    return np.concatenate([np.asarray(getattr(b, name), dtype=np.float64) for b in blocks]) if blocks else \
        np.zeros(0)


def _good(blocks: Sequence[EstimateBlock]) -> BoolArray:
    status = np.concatenate([b.sample_status for b in blocks]) if blocks else np.zeros(0, np.uint32)
    return np.asarray((status & _BAD) == 0, dtype=np.bool_)


def load_cell_noise(blocks: Sequence[EstimateBlock], lever_arm_m: float) -> tuple[float, int]:
    """(load-cell sigma [N], samples) of a run, robust to the signal: from sample-to-sample differences.

    sigma = 1.4826 * MAD(diff(F)) / sqrt(2): the force itself changes little from one sample to the
    next except at steps, which the median ignores (white noise: diff has variance 2 sigma^2).
    """
    torque = _concat(blocks, "load_torque_nm")
    good = _good(blocks) & np.isfinite(torque)
    f = torque / lever_arm_m
    ok = good[1:] & good[:-1]
    d = np.diff(f)[ok]
    if len(d) < MIN_REST_SAMPLES:
        return math.nan, len(d)
    mad = float(np.median(np.abs(d - np.median(d))))
    return 1.4826 * mad / math.sqrt(2.0), len(d)


def free_acceleration(blocks: Sequence[EstimateBlock], jc_kg_m2: float, zero_nm: float,
                      lever_arm_m: float) -> FreeAcceleration:
    """Fit alpha_free(omega) on a no-wheel spin-up (the blocks of the calibration run); ``zero_nm`` is
    the Jc fit's offset of the untared torque (selection.untared_torque_nm)."""
    from rbt_estimator.core.selection import untared_torque_nm

    omega = _concat(blocks, "roller_omega_rad_s")
    torque = untared_torque_nm(blocks, lever_arm_m)
    wheel = np.concatenate([b.wheel_present for b in blocks]) if blocks else np.zeros(0, bool)
    good = _good(blocks) & ~wheel & np.isfinite(omega) & np.isfinite(torque)
    alpha = (torque - zero_nm) / jc_kg_m2
    if not np.any(good):
        raise IdentificationError("too_few_samples", "no usable no-wheel samples for the drive characteristic")
    # the spin-up past its steepest point; the steady no-load speed omega_inf (alpha_free = 0 there,
    # for any motor) anchors the line, whose slope is fitted on the part nearest omega_inf
    a = np.where(good, alpha, -np.inf)
    k_peak = int(np.argmax(a))
    peak = float(a[k_peak])
    if not peak > 0.0:
        raise IdentificationError("too_little_acceleration", "the rollers never accelerate: no spin-up")
    idx = np.arange(len(alpha))
    low = good & (idx > k_peak) & (np.abs(alpha) < LINE_MIN_FRACTION * peak)
    # the steady speed: the first run of at least MIN_STEADY_SAMPLES consecutive low-alpha samples
    # (noise makes single samples cross the threshold early); a later motor-off ends the run
    edges = np.diff(np.concatenate(([0], low.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs = [(int(a_), int(b_)) for a_, b_ in zip(starts, stops, strict=True) if b_ - a_ >= MIN_STEADY_SAMPLES]
    if not runs:
        raise IdentificationError("too_few_samples", f"no {MIN_STEADY_SAMPLES} consecutive samples at a steady "
                                  "speed after the spin-up (keep the motor on until the speed is steady)")
    k_steady, k_end = max(runs, key=lambda r: r[1] - r[0])
    half = (k_steady + k_end) // 2
    omega_inf = float(np.median(omega[half:k_end]))
    # the speed along the spin-up from the load cell's alpha, integrated back from an anchor in the
    # settled half of the steady run (the encoder speed's median there is exact): a fast drive passes
    # its linear range in milliseconds, where any encoder filter lags or overshoots (seen: +0.24 rad/s
    # for 60 ms after an induction motor's run-up)
    k_anchor = half
    alpha_filled = np.where(good, alpha, 0.0)
    tail = np.concatenate((np.cumsum(alpha_filled[k_anchor:0:-1])[::-1], [0.0]))  # sum_{j=k+1..anchor}
    omega_line = np.full(len(alpha), np.nan)
    omega_line[:k_anchor + 1] = omega_inf - blocks[0].sample_period_s * tail
    sel = good & (idx >= k_peak) & (idx < k_anchor) & (alpha <= LINE_MAX_FRACTION * peak) & \
        (alpha >= LINE_MIN_FRACTION * peak) & np.isfinite(omega_line)
    n = int(np.count_nonzero(sel))
    if n < MIN_LINE_SAMPLES:
        raise IdentificationError("too_few_samples", f"{n} spin-up samples for the drive characteristic, "
                                  f"at least {MIN_LINE_SAMPLES} needed")
    x = omega_inf - omega_line[sel]
    y = alpha[sel]
    a1 = float(x @ y / (x @ x))
    resid = y - a1 * x
    inflate = _inflation(blocks[0].sample_period_s)
    a1_sigma = _slope_sigma(resid, x, inflate)
    if not (math.isfinite(a1) and a1 > 0.0):
        raise IdentificationError("not_identifiable", f"drive slope {a1:g} 1/s: the drive does not slow with speed")
    omega_sigma = float(np.std(omega[k_steady:k_end])) / math.sqrt(k_end - k_steady) * inflate
    a0 = a1 * omega_inf
    a0_sigma = math.hypot(a1_sigma * omega_inf, a1 * omega_sigma)
    return FreeAcceleration(a0, a1, a0_sigma, a1_sigma, n, float(np.min(omega_line[sel])), omega_inf)


def drive_inertia(blocks: Sequence[EstimateBlock], alpha_rad_s2: FloatArray, jc_kg_m2: float,
                  free: FreeAcceleration, motor_on: BoolArray | None = None) -> DriveInertia:
    """Least-squares J_d from braking data (blocks with the kinematic smoother's alpha).

    ``motor_on`` marks samples at which the drive is on (None: all); only those are used, and only
    within the speed range the free-acceleration line was fitted on (it is not extrapolated).
    """
    omega = _concat(blocks, "roller_omega_rad_s")
    torque = _concat(blocks, "load_torque_nm")
    if len(alpha_rad_s2) != len(omega):
        raise ValueError("alpha and blocks differ in length")
    af = free.at(omega)
    deficit = alpha_rad_s2 - af
    lo = free.omega_min_rad_s
    sel = (_good(blocks) & np.isfinite(alpha_rad_s2) & np.isfinite(torque) & (omega >= lo)
           & (omega <= free.omega_max_rad_s) & (np.abs(deficit) > MIN_BRAKING_DEFICIT_RAD_S2))
    if motor_on is not None:
        sel &= motor_on
    n = int(np.count_nonzero(sel))
    if n < MIN_BRAKING_SAMPLES:
        raise IdentificationError("too_few_samples", f"{n} braking samples in the drive's speed range, at least "
                                  f"{MIN_BRAKING_SAMPLES} needed to identify the drive inertia")
    x = deficit[sel]
    y = jc_kg_m2 * af[sel] - torque[sel]
    jd = float(x @ y / (x @ x))
    resid = y - jd * x
    sigma = _slope_sigma(resid, x, _inflation(blocks[0].sample_period_s))
    if not (math.isfinite(jd) and jd > 0.0):
        raise IdentificationError("not_identifiable", f"the braking data give J_d = {jd:g} kg m^2, not physical")
    if sigma > MAX_RELATIVE_SIGMA * jd:
        raise IdentificationError("not_identifiable", f"J_d = {jd:.4g} +- {sigma:.2g} kg m^2: too uncertain "
                                  f"(more than {MAX_RELATIVE_SIGMA:.0%}); a harder brake application is needed")
    return DriveInertia(jd, sigma, n)
