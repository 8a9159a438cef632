"""Jc identification on a no-wheel spin-up (paper Eqs. 45-46, integrated over time).

With no wheel, Eq. 38 reads L*F_l = Jc*alpha (+ a load-cell offset L*F0, + an optional viscous
term c*omega of bearings between roller and housing). Differentiating a quantised speed is what
makes the paper's fit noisy and biased (docs/model.md). Integral (modulating-function) form: for a
test function phi that vanishes with its first derivative at both ends of a window,

    sum phi*L*F_l dt = Jc * sum phi''*theta dt + L*F0 * sum phi dt - c * sum phi'*theta dt

(integration by parts twice; done exactly in discrete form, with the central second difference
of the angle standing for alpha: a continuous-time quadrature instead leaves an error
proportional to the speed that masquerades as a load-cell offset), so the fit needs only the
encoder angle - integrated against a
smooth weight, which averages the quantisation - and no speed or acceleration at all; it is exact
for any speed trajectory (no jerk bias at the motor switch-on). phi = (tau*(1-tau))^2 on adjacent
windows: no sample carries weight in two windows, so the window errors are independent and the
least-squares covariance is a valid 1-sigma. Windows start at the motor switch-on (the torque
step) so that the step falls where phi = 0.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal

from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.errors import IdentificationError
from rbt_estimator.core.types import JC_PLAUSIBLE_KG_M2, CalibrationRecord

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

METHOD = "integral-ls"
# Regressor columns must not be this close to collinear (condition number of the scaled matrix).
MAX_CONDITION = 1.0e4
# Minimum number of windows beyond the number of unknowns (for a residual-based sigma).
MIN_DOF = 3
# Shortest integration window a short run may shrink the configured one to.
MIN_WINDOW_S = 0.1
# Rest samples needed before the switch-on to locate it, and the step threshold in load-cell sigmas.
MIN_REST_SAMPLES = 5
ONSET_SIGMAS = 8.0


@dataclass(frozen=True)
class InertiaSamples:
    """Aligned samples on the roller grid used by the fit."""

    sample_period_s: float
    angle_rad: FloatArray
    torque_nm: FloatArray  # L * F_l
    usable: BoolArray  # no wheel, not saturated, finite, measured (not gap-filled)
    wheel_present: BoolArray
    saturated: BoolArray
    # samples a window may not straddle (None: found from the data, see _torque_steps)
    event: BoolArray | None = None


def _runs(mask: BoolArray, cuts: BoolArray | None = None) -> list[tuple[int, int]]:
    """Half-open [start, stop) index ranges where mask is true; a run also ends before a cut sample."""
    mask = mask.astype(bool)
    if cuts is not None and np.any(cuts):
        mask = mask.copy()
        starts_at = np.flatnonzero(cuts)
        # a cut starts a new run: separate it from the sample before by a False gap of zero width
        out: list[tuple[int, int]] = []
        bounds = [0, *starts_at.tolist(), len(mask)]
        for a, b in itertools.pairwise(bounds):
            out.extend((a + s_, a + e_) for s_, e_ in _runs(mask[a:b]))
        return out
    m = np.concatenate(([False], mask, [False]))
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def _noise_variance(samples: InertiaSamples, usable: BoolArray, phi: FloatArray, ddphi: FloatArray,  # noqa: PLR0917
                    dt: float, jc: float) -> float:
    """Variance of one window's equation error from the measured noise (the fit's lower bound)."""
    tq = samples.torque_nm[usable]
    d = np.diff(tq)
    if len(d) < 10:
        return 0.0
    sigma_u = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)
    th = samples.angle_rad[usable]
    steps = np.abs(np.diff(th))
    q = float(np.min(steps[steps > 0])) if np.any(steps > 0) else 0.0  # the count quantum
    return (sigma_u**2 * float(phi @ phi) + (jc * q) ** 2 / 12.0 * float(ddphi @ ddphi)) * dt * dt


def identify_jc(samples: InertiaSamples, config: EstimatorConfig) -> tuple[float, float, float, float, float, int]:
    """Fit Jc; returns (jc, sigma, residual_rms_nm, offset_n, viscous, samples used).

    Raises IdentificationError (reason: wheel_present, saturated, too_few_samples,
    too_little_acceleration, not_identifiable) when the data cannot identify Jc.
    """
    dt = samples.sample_period_s
    n = len(samples.angle_rad)
    if n == 0:
        raise IdentificationError("too_few_samples", "no samples to identify Jc from")
    usable = samples.usable & np.isfinite(samples.angle_rad) & np.isfinite(samples.torque_nm)
    n_usable = int(np.count_nonzero(usable))
    # the window: calib_window_s, shortened on a short run so that it still yields enough windows
    # for the fit and its residual sigma (MIN_DOF beyond the unknowns, plus one for the alignment),
    # never below MIN_WINDOW_S
    cols_needed = 1 + int(config.calib_fit_offset) + int(config.calib_fit_viscous) + MIN_DOF + 1
    # windows are cut only where the caller says (samples.event): not at the motor events, whose
    # stamps may arrive late (a late switch-on inside the spin-up cut it short and refused it), nor at
    # load-cell jumps (a fast induction-motor run-up jumps at every sample); the switch-on is the
    # onset the windows are aligned to, and the residual-variance floor keeps the sigma honest
    steps = samples.event
    longest = max((b - a for a, b in _runs(usable, steps)), default=0)
    w_cap = max(round(MIN_WINDOW_S / dt), longest // cols_needed)
    w = max(2, min(round(config.calib_window_s / dt), w_cap))
    if n_usable < config.calib_min_samples:
        wheel = int(np.count_nonzero(samples.wheel_present))
        sat = int(np.count_nonzero(samples.saturated & ~samples.wheel_present))
        if wheel >= n - config.calib_min_samples and wheel > 0:
            raise IdentificationError(
                "wheel_present", f"a wheel is on the rollers in {wheel} of {n} samples: Jc is identified "
                "on a spin-up without a wheel (remove the wheel and restart the motor)")
        if sat > 0:
            raise IdentificationError(
                "saturated", f"the load cell is saturated in {sat} of {n} samples: the force is only a "
                "bound there; use a load cell with a larger range or a softer spin-up")
        raise IdentificationError(
            "too_few_samples", f"{n_usable} usable samples, at least {int(config.calib_min_samples)} "
            "needed (a full no-wheel spin-up from rest)")
    tau = (np.arange(w + 1, dtype=np.float64)) / w
    phi = (tau * (1.0 - tau)) ** 2
    # discrete summation by parts (exact for sequences; phi is zero outside [1, w-1]):
    # sum phi_k (theta_{k+1} - 2 theta_k + theta_{k-1}) = sum theta_k (phi_{k+1} - 2 phi_k + phi_{k-1})
    padded = np.concatenate(([0.0], phi, [0.0]))
    ddphi = (padded[2:] - 2.0 * padded[1:-1] + padded[:-2]) / (dt * dt)
    dphi = (padded[2:] - padded[:-2]) / (2.0 * dt)
    sigma_u = config.load_cell_sigma_n * config.lever_arm_m
    rows: list[tuple[float, float, float, float]] = []
    used = 0
    a_lp = config.load_cell_lowpass_pole
    for start, stop in _runs(usable, steps):
        theta = samples.angle_rad[start:stop]
        if a_lp > 0.0 and len(theta):
            # the load cell reads through the amplifier's low-pass H: L*F = H[Jc*alpha + ...]; H is
            # linear, so the same H on the angle keeps the balance exact (a 200 Hz amplifier otherwise
            # biased Jc by +0.6 % on a fast induction-motor spin-up)
            theta = theta[0] + signal.lfilter([1.0 - a_lp], [1.0, -a_lp], theta - theta[0])
        tq = samples.torque_nm[start:stop]
        m = stop - start
        if m < w + 1:
            continue
        # align the first window with the motor switch-on (the torque step), if the run starts at rest
        a = 0
        moving = np.flatnonzero(theta != theta[0])
        if len(moving) and moving[0] >= MIN_REST_SAMPLES:
            rest = float(np.median(tq[: moving[0]]))
            step = np.flatnonzero(np.abs(tq - rest) > ONSET_SIGMAS * sigma_u)
            if len(step):
                a = max(0, int(step[0]) - 1)
        while a + w < m:
            th = theta[a : a + w + 1] - theta[a]
            rows.append((float(phi @ tq[a : a + w + 1]) * dt, float(ddphi @ th) * dt, float(np.sum(phi)) * dt,
                         -float(dphi @ th) * dt))
            used += w
            a += w
    cols = 1 + int(config.calib_fit_offset) + int(config.calib_fit_viscous)
    if len(rows) < cols + MIN_DOF or used < config.calib_min_samples:
        raise IdentificationError(
            "too_few_samples", f"{len(rows)} integration windows ({used} samples) from the usable data, "
            f"at least {cols + MIN_DOF} windows and {int(config.calib_min_samples)} samples needed")
    arr = np.asarray(rows)
    y = arr[:, 0]
    # speed change seen by the fit: sum |phi''*theta| ~ |alpha|*T/30 per window -> report as rad/s
    delta_omega_scale = 30.0
    X_cols = [arr[:, 1]]
    if config.calib_fit_offset:
        X_cols.append(arr[:, 2])
    if config.calib_fit_viscous:
        X_cols.append(arr[:, 3])
    X = np.column_stack(X_cols)
    delta_omega = float(np.sum(np.abs(arr[:, 1]))) * delta_omega_scale
    if delta_omega < config.calib_min_delta_omega_rad_s:
        raise IdentificationError(
            "too_little_acceleration", f"the roller speed changes by only {delta_omega:.3g} rad/s over the "
            f"usable data (at least {config.calib_min_delta_omega_rad_s:g} rad/s needed): start the motor "
            "from rest without a wheel")
    scale = np.linalg.norm(X, axis=0)
    if np.any(scale == 0.0) or np.linalg.cond(X / scale) > MAX_CONDITION:
        raise IdentificationError(
            "not_identifiable", "the speed change is collinear with the offset/viscous terms: a spin-up "
            "from rest is needed (or disable calib_fit_offset / calib_fit_viscous)")
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ coef
    dof = len(y) - X.shape[1]
    s2 = float(resid @ resid) / dof
    # with few windows the residual variance is itself uncertain (chi^2 with dof degrees): it is
    # bounded below by what the measured noise predicts for every window - the load cell's white
    # noise against phi and the encoder's quantisation against phi'' (times Jc)
    s2 = max(s2, _noise_variance(samples, usable, phi, ddphi, dt, float(np.linalg.lstsq(X, y, rcond=None)[0][0])))
    cov = s2 * np.linalg.inv(X.T @ X)
    jc = float(coef[0])
    sigma = math.sqrt(float(cov[0, 0]))
    if not (math.isfinite(jc) and jc > 0.0 and math.isfinite(sigma)):
        raise IdentificationError("not_identifiable", f"the fit gives Jc = {jc:g} kg m^2, not a physical value")
    lo, hi = JC_PLAUSIBLE_KG_M2
    if not lo <= jc <= hi:
        raise IdentificationError("not_identifiable", f"the fit gives Jc = {jc:g} kg m^2, outside the plausible "
                                  f"[{lo:g}, {hi:g}] kg m^2 of a roller set")
    resid_rms_nm = float(np.sqrt(np.mean((resid / arr[:, 2]) ** 2)))  # per-window mean torque
    offset_n = float(coef[1]) / config.lever_arm_m if config.calib_fit_offset else 0.0
    viscous = float(coef[-1]) if config.calib_fit_viscous else 0.0
    return jc, sigma, resid_rms_nm, offset_n, viscous, used


def calibrate(samples: InertiaSamples, config: EstimatorConfig, stamp_ns: int, data_source: str) -> CalibrationRecord:
    """Run `identify_jc` and wrap the result (or the refusal) in a calibration record."""
    try:
        jc, sigma, rms, offset_n, viscous, used = identify_jc(samples, config)
    except IdentificationError as exc:
        return CalibrationRecord.invalid(f"{exc.reason}: {exc}", stamp_ns, data_source, config.digest())
    msg = (f"Jc = {jc:.5f} +- {sigma:.5f} kg m^2 (1 sigma) from {used} samples; "
           f"residual {rms:.3g} N m; load-cell offset {offset_n:.3g} N")
    return CalibrationRecord(jc, sigma, used, rms, METHOD, True, msg, stamp_ns, data_source, config.digest(),
                             offset_n, viscous)
