# ruff: noqa: PLR0917
# (the measure builders take explicit arrays and settings)
"""The axle test (ROS-free): the left and right station of one axle, paired by time.

An axle is tested on two roller sets at once (namespaces ``.../left`` and ``.../right``, one
station each, each with its own cell configuration and calibration). The tests of the two
stations of one bag are paired by time (:func:`pair_windows`); for each pair this module
computes, from the estimator's per-sample output (corrected and uncorrected), the measures an
inspector reports, each with a 1-sigma uncertainty (docs/axle.md gives the definitions, the rules
they come from and the measured accuracy):

* **brake force** of each wheel: its sustained maximum (the largest 20 ms mean, fit.pipeline
  SUSTAIN_S) up to the wheel's own lock-up / slip cut-off (slip >= ``cutoff_slip``);
* **imbalance** at equal times (German HU form): ``max_t |F_L(t) - F_R(t)| / max(F_L(t), F_R(t))``
  over the brake application (from the onset until the first wheel reaches the cut-off or the
  brake is released: the sum of the forces falls below ``release_fraction`` of its maximum so
  far, traced back to where it began to fall faster than ``release_rate_per_s``), both forces
  smoothed by the same centred ``smoothing_s`` mean, evaluated where the larger force is at least
  ``imbalance_floor_fraction_of_w`` of the larger wheel load;
* **peak ratio** (EU 2014/45 / MOT form, "a wheel below 70 % of the other"): lower / higher of the
  two wheels' brake forces;
* **efficiency** against the axle weight: ``(F_L + F_R) / (W_L + W_R)`` (W from each cell);
* **drag with the brake released** ``F_0`` (mean force over ``binding_window_s`` of steady
  rolling before the pedal) = rolling resistance + binding; the split is not identifiable from
  one station (both are constant drags at the wheel): ``rolling_resistance`` chooses how
  (``lower_wheel``: the wheel with the lower F_0/W has no binding, its F_0/W is the tires'
  rolling-resistance coefficient; ``coefficient``: f_r given; ``none``: binding = F_0);
* **ovality** of each wheel: the brake force's once-per-revolution fluctuation, fitted over each
  complete wheel revolution (``F = b0 + b1 tau + c1 sin theta + c2 cos theta``, theta the wheel
  angle = idler angle r_id / r_w, which needs the wheel's rolling radius ``wheel_radius_m``, an
  input of the test like the wheel load): peak-to-peak ``2 A``, fluctuation ``2 A / b0`` and the
  disc's ovality ``A / (b0 - F_0)`` (the drags do not fluctuate).

Uncertainties (1 sigma): load-cell noise through each mean (``(L/r_r) sigma_lc / sqrt(n)``, the
calibration's identified noise), the calibration's Jc sigma through the inertia term
(``alpha sigma_Jc / r_r``), the ovality fit's covariance with the residuals' correlation. A
maximum over many samples is biased upward by the noise it picks; the sigma is that of the value
at the selected sample, not of the selection (docs/axle.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import yaml
from rbt_common.fields import spec, validate

from rbt_estimator.fit.points import BAD_POINT_FLAGS, TestWindow

if TYPE_CHECKING:  # fit.pipeline holds the options with an AxleConfig: no import cycle at run time
    from rbt_estimator.fit.pipeline import StationRun

__all__ = [
    "ROLLING_RESISTANCE_METHODS",
    "AxleConfig",
    "AxleTruth",
    "WheelTrace",
    "axle_pairs",
    "axle_truth_from_metadata",
    "compute_axle",
    "fit_ovality",
    "imbalance_trace",
    "moving_mean",
    "pair_windows",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

ROLLING_RESISTANCE_METHODS = ("lower_wheel", "coefficient", "none")
#: fraction of a window's samples that must be valid for a mean or a revolution's fit
MIN_COVERAGE = 0.9
#: a smoothed value needs this fraction of its window valid
MIN_SMOOTH_COVERAGE = 0.8
#: samples over which the fall of the force sum is measured when a release is traced back (10 ms
#: at 1 kHz: the 0.1 s smoothed sum's noise, 20.8 N sqrt(2 / 100) = 3 N, is below a 0.5/s fall of
#: a 1 kN sum over that span, 5 N)
RELEASE_SLOPE_SAMPLES = 10
#: rollers below this speed [rad/s] are not rolling (the drag window needs them turning)
MIN_ROLLING_SPEED_RAD_S = 0.5


@dataclass(frozen=True)
class AxleConfig:
    """Settings of the axle measures (SI; validated). docs/axle.md explains each."""

    #: the noise of the imbalance where it is steepest, at the floor: (L/r_r) sigma_lc sqrt(2 / m) / floor =
    #: 20.8 N * sqrt(2 / 100) / 700 N = 0.4 percentage points for the paper's tester (5 N load-cell noise)
    smoothing_s: float = spec("s", "centred mean of each brake force before the equal-time comparison", 0.0, 1.0,
                              default=0.1)
    imbalance_floor_fraction_of_w: float = spec(
        "-", "imbalance evaluated where the larger force >= this fraction of the larger wheel load", 0.0, 2.0,
        default=0.15)
    cutoff_slip: float = spec("-", "a wheel's evaluation ends where its slip reaches this (lock-up / cut-off)",
                              0.01, 1.0, default=0.3)
    binding_window_s: float = spec("s", "released-brake window before the pedal", 0.05, 30.0, default=2.0)
    binding_guard_s: float = spec("s", "gap between that window and the brake onset", 0.0, 5.0, default=0.1)
    #: the wheel's own inertia enters the drag as J_w' (r_r/r_w) alpha / r_w: 0.05 rad/s^2 is 0.2 N for the
    #: paper's wheel (J_w' = 4.5 kg m^2), half the load cell's resolution at the tire (0.1 N L/r_r)
    steady_alpha_rad_s2: float = spec("rad/s^2", "largest mean roller acceleration in the released-brake window",
                                      0.0, 100.0, default=0.05)
    ovality_floor_fraction_of_w: float = spec("-", "a revolution's mean force must reach this fraction of W",
                                              0.0, 2.0, default=0.05)
    pair_min_overlap_s: float = spec("s", "left and right tests overlapping at least this long are one axle test",
                                     0.0, 60.0, default=0.1)
    release_fraction: float = spec("-", "the application ends when the force sum falls below this fraction of its "
                                   "maximum so far (the brake is released)", 0.0, 1.0, default=0.8)
    #: an oval disc swings the sum by 2 pi f A: 0.23 of the maximum per second for the shipped
    #: 15 % + 5 % discs at 0.5 revolutions/s; a pedal let go in 0.3-1 s falls 1-3 per second
    release_rate_per_s: float = spec("1/s", "the release starts where the force sum falls faster than this fraction "
                                     "of its maximum per second", 0.0, 100.0, default=0.5)
    rolling_resistance: str = "lower_wheel"
    #: f_r for ``rolling_resistance = coefficient`` (None: not given)
    rolling_resistance_coeff: float | None = None
    #: the tested wheels' rolling radius r_w [m] (None: not given; ovality is then not measured)
    wheel_radius_m: float | None = None

    def __post_init__(self) -> None:
        validate(self, "axle.")
        if self.rolling_resistance not in ROLLING_RESISTANCE_METHODS:
            raise ValueError(f"axle.rolling_resistance = {self.rolling_resistance!r}: one of "
                             f"{list(ROLLING_RESISTANCE_METHODS)}")
        c = self.rolling_resistance_coeff
        if c is not None and not (isinstance(c, int | float) and math.isfinite(c) and 0.0 <= c <= 0.5):
            raise ValueError(f"axle.rolling_resistance_coeff = {c!r}: must be in [0, 0.5]")
        if self.rolling_resistance == "coefficient" and c is None:
            raise ValueError("axle.rolling_resistance = coefficient needs axle.rolling_resistance_coeff")
        r = self.wheel_radius_m
        if r is not None and not (isinstance(r, int | float) and math.isfinite(r) and 0.05 <= r <= 2.0):
            raise ValueError(f"axle.wheel_radius_m = {r!r}: must be in [0.05, 2] m")


@dataclass(frozen=True)
class AxleTruth:
    """What a simulated bag records of the axle (``rbt.axle_yaml`` and each station's plant)."""

    binding_torque_nm: float
    ovality_amplitude: float
    ovality_phase_rad: float
    brake_gain: float
    tire_radius_m: float
    wheel_load_n: float
    rolling_resistance_coeff: float

    @property
    def binding_force_n(self) -> float:
        return self.binding_torque_nm / self.tire_radius_m

    @property
    def rolling_resistance_n(self) -> float:
        return self.rolling_resistance_coeff * self.wheel_load_n


def axle_truth_from_metadata(custom: Mapping[str, str], side: str) -> AxleTruth | None:
    """The simulated brake of one side (None when the station metadata holds no ``rbt.axle_yaml``
    or no plant model): only for the comparison with the truth, never for a measurement."""
    try:
        ax = (yaml.safe_load(custom.get("rbt.axle_yaml", "")) or {}).get("axle", {}).get(side)
        plant = yaml.safe_load(custom.get("rbt.plant_yaml", "")) or {}
        veh = plant["/**"]["ros__parameters"]["plant"]["vehicle"]
        return AxleTruth(float(ax["binding_torque_nm"]), float(ax["ovality"]["amplitude"]),
                         float(ax["ovality"]["phase_rad"]), float(ax["brake_gain"]), float(veh["tire_radius_m"]),
                         float(veh["wheel_load_n"]), float(veh["rolling_resistance_coeff"]))
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError):
        return None


# ------------------------------------------------------------------------------------- helpers
def moving_mean(y: FloatArray, ok: BoolArray, n: int) -> FloatArray:
    """Centred mean over ``n`` samples (odd; valid samples only); NaN where fewer than
    MIN_SMOOTH_COVERAGE of the window are valid."""
    if n <= 1:
        return np.where(ok & np.isfinite(y), y, np.nan)
    half = n // 2
    good = ok & np.isfinite(y)
    v = np.concatenate(([0.0], np.cumsum(np.where(good, y, 0.0))))
    c = np.concatenate(([0], np.cumsum(good.astype(np.int64))))
    idx = np.arange(len(y))
    lo, hi = np.maximum(idx - half, 0), np.minimum(idx + half + 1, len(y))
    cnt = c[hi] - c[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (v[hi] - v[lo]) / cnt
    return np.where(cnt >= MIN_SMOOTH_COVERAGE * (2 * half + 1), out, np.nan)


def _sustained_max(y: FloatArray, ok: BoolArray, n: int) -> tuple[float, int]:
    """(largest mean over n consecutive valid samples, index of that window's centre); (nan, -1) if none."""
    good = ok & np.isfinite(y)
    if n < 1 or len(y) < n:
        return math.nan, -1
    v = np.concatenate(([0.0], np.cumsum(np.where(good, y, 0.0))))
    c = np.concatenate(([0], np.cumsum(good.astype(np.int64))))
    means = (v[n:] - v[:-n]) / n
    full = (c[n:] - c[:-n]) == n
    if not np.any(full):
        return math.nan, -1
    means = np.where(full, means, -np.inf)
    k = int(np.argmax(means))
    return float(means[k]), k + n // 2


def _correlation_factor(r: FloatArray) -> float:
    """1 + 2 sum of the residuals' autocorrelation up to its first non-positive lag (variance
    inflation of a mean of correlated samples)."""
    r = r - np.mean(r)
    n = len(r)
    var = float(np.dot(r, r))
    if n < 8 or var <= 0.0:
        return 1.0
    spec_ = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(spec_ * np.conj(spec_))[: n // 4] / var
    s = 0.0
    for rho in ac[1:]:
        if rho <= 0.0:
            break
        s += float(rho)
    return 1.0 + 2.0 * s


def _nan_to_none(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


# --------------------------------------------------------------------------------- the traces
@dataclass(frozen=True)
class WheelTrace:
    """One wheel's samples on the axle's common time grid (``t_s`` from the axle's origin)."""

    side: str
    t_s: FloatArray
    force_corrected_n: FloatArray
    force_n: FloatArray
    slip: FloatArray
    alpha_rad_s2: FloatArray
    roller_omega_rad_s: FloatArray
    idler_angle_rad: FloatArray
    ok: BoolArray
    wheel_present: BoolArray
    wheel_load_n: float
    roller_radius_m: float
    idler_radius_m: float
    #: per-sample load-cell noise in brake-force units, (L/r_r) sigma_lc [N]
    force_sigma_n: float
    inertia_jc_stddev_kg_m2: float
    truth_force_n: FloatArray | None = None
    truth_slip: FloatArray | None = None


def _idler_angle(series_t_s: FloatArray, omega: FloatArray) -> FloatArray:
    """Idler angle from the series start: trapezoid of the estimated idler speed (NaN as 0: the
    idler is at rest without a wheel)."""
    w = np.nan_to_num(omega, nan=0.0)
    dt = np.diff(series_t_s)
    return np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)))


def _trace(run: StationRun, origin_ns: int, grid_s: FloatArray | None) -> WheelTrace:
    s = run.series
    t = (s.t0_ns - origin_ns) / 1e9 + s.t_s
    ok = ((s.status & np.uint32(BAD_POINT_FLAGS)) == 0) & np.isfinite(s.brake_force_n)
    cell = run.cell.cell if run.cell is not None else None
    rr = cell.roller_radius_m if cell is not None else math.nan
    rid = cell.idler_radius_m if cell is not None else math.nan
    lever = cell.lever_arm_m if cell is not None else math.nan
    c = run.calibration
    sigma_lc = c.load_cell_sigma_n if c is not None and math.isfinite(c.load_cell_sigma_n) else math.nan
    jc_sd = c.inertia_jc_stddev_kg_m2 if c is not None and math.isfinite(c.inertia_jc_stddev_kg_m2) else 0.0
    angle = _idler_angle(s.t_s, s.idler_omega_rad_s)
    truth_f = run.truth.get("friction_force") if run.truth is not None else None
    truth_s = run.truth.get("slip") if run.truth is not None else None
    arrays: dict[str, Any] = {"force_corrected_n": s.brake_force_corrected_n, "force_n": s.brake_force_n,
                              "slip": s.slip, "alpha_rad_s2": s.roller_alpha_rad_s2,
                              "roller_omega_rad_s": s.roller_omega_rad_s, "idler_angle_rad": angle}
    if truth_f is not None:
        arrays["truth_force_n"] = truth_f
        arrays["truth_slip"] = truth_s
    if grid_s is None:
        grid = t
        out = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
        okg, present = ok, s.wheel_present.astype(bool)
    else:
        grid = grid_s
        out = {k: np.interp(grid, t, np.asarray(v, dtype=np.float64), left=np.nan, right=np.nan)
               for k, v in arrays.items()}
        okg = np.interp(grid, t, ok.astype(np.float64), left=0.0, right=0.0) > 0.999
        present = np.interp(grid, t, s.wheel_present.astype(np.float64), left=0.0, right=0.0) > 0.5
    return WheelTrace(side=run.side, t_s=grid, ok=okg, wheel_present=present, wheel_load_n=s.wheel_load_n,
                      roller_radius_m=rr, idler_radius_m=rid,
                      force_sigma_n=lever / rr * sigma_lc if math.isfinite(sigma_lc) else math.nan,
                      inertia_jc_stddev_kg_m2=jc_sd, **out)


# ------------------------------------------------------------------------------------ pairing
def _window_span(run: StationRun, w: TestWindow, origin_ns: int) -> tuple[float, float]:
    s = run.series
    off = (s.t0_ns - origin_ns) / 1e9
    return off + float(s.t_s[w.start]), off + float(s.t_s[w.stop - 1])


def pair_windows(left: StationRun, right: StationRun, min_overlap_s: float = 0.1
                 ) -> list[tuple[TestWindow, TestWindow]]:
    """Left and right tests of one axle: each left test with the right test it overlaps longest in
    time (at least ``min_overlap_s``), each right test used once; in time order."""
    origin = min(left.series.t0_ns, right.series.t0_ns)
    rs = [(w, _window_span(right, w, origin)) for w in right.windows]
    used: set[int] = set()
    out: list[tuple[TestWindow, TestWindow]] = []
    for wl in left.windows:
        a, b = _window_span(left, wl, origin)
        best, best_ov = -1, min_overlap_s
        for j, (_wr, (c, d)) in enumerate(rs):
            ov = min(b, d) - max(a, c)
            if j not in used and ov >= best_ov:
                best, best_ov = j, ov
        if best >= 0:
            used.add(best)
            out.append((wl, rs[best][0]))
    return out


def axle_pairs(runs: list[StationRun]) -> list[tuple[StationRun, StationRun]]:
    """The (left, right) stations of one bag: namespaces ``<prefix>/left`` and ``<prefix>/right``."""
    by_prefix: dict[str, dict[str, StationRun]] = {}
    for r in runs:
        if r.side in ("left", "right"):
            prefix = r.namespace.rstrip("/").rsplit("/", 1)[0]
            by_prefix.setdefault(prefix, {})[r.side] = r
    return [(d["left"], d["right"]) for _p, d in sorted(by_prefix.items()) if "left" in d and "right" in d]


# ----------------------------------------------------------------------------------- measures
def _cut_time(tr: WheelTrace, a: int, b: int, cutoff: float, slip: FloatArray | None = None) -> int:
    """Index of the first sample in [a, b) with slip >= cutoff (b when none)."""
    sl = tr.slip if slip is None else slip
    hit = np.flatnonzero(np.nan_to_num(sl[a:b], nan=0.0) >= cutoff)
    return a + int(hit[0]) if len(hit) else b


def imbalance_trace(fl: FloatArray, fr: FloatArray, floor_n: float) -> FloatArray:
    """``|F_L - F_R| / max(F_L, F_R)`` where the larger force is >= floor_n (NaN elsewhere)."""
    hi = np.fmax(fl, fr)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.abs(fl - fr) / hi
    return np.where(np.isfinite(fl) & np.isfinite(fr) & (hi >= floor_n) & (hi > 0.0), v, np.nan)


def _release_index(total: FloatArray, a: int, b: int, fraction: float, rate_per_sample: float) -> int:
    """Where the release of the brake starts in [a, b): the first sample below ``fraction`` of the
    running maximum of ``total`` since a, walked back over the samples before it at which the total
    falls faster than ``rate_per_sample`` of that maximum per sample (a pedal let go, not the slow
    swing of an oval disc); b when the total never falls that far."""
    seg = total[a:b]
    if not len(seg) or fraction <= 0.0:
        return b
    run = np.fmax.accumulate(np.nan_to_num(seg, nan=-np.inf))
    hit = np.flatnonzero(np.isfinite(seg) & (run > 0.0) & (seg < fraction * run))
    if not len(hit):
        return b
    k = int(hit[0])
    span = RELEASE_SLOPE_SAMPLES
    while k > span and np.isfinite(seg[k - span]) and (seg[k] - seg[k - span]) < -rate_per_sample * span * run[k]:
        k -= 1
    return a + k


def _imbalance_sigma(fl: float, fr: float, sl: float, sr: float) -> float:
    """1 sigma of |fl - fr| / max(fl, fr) for independent force sigmas sl, sr."""
    hi, lo = (fl, fr) if fl >= fr else (fr, fl)
    s_hi, s_lo = (sl, sr) if fl >= fr else (sr, sl)
    if hi <= 0.0:
        return math.nan
    return math.sqrt((s_lo / hi) ** 2 + (lo * s_hi / hi**2) ** 2)


def _ratio_sigma(lo: float, hi: float, s_lo: float, s_hi: float) -> float:
    return math.sqrt((s_lo / hi) ** 2 + (lo * s_hi / hi**2) ** 2) if hi > 0.0 else math.nan


@dataclass
class _Quantity:
    """Forces of one kind (corrected, uncorrected or truth) of both wheels on the grid."""

    name: str
    fl: FloatArray
    fr: FloatArray
    jc_term: bool  # does the inertia correction's Jc sigma enter


def fit_ovality(t_s: FloatArray, force_n: FloatArray, ok: BoolArray, theta_rad: FloatArray,
                drag_n: float | None, floor_n: float) -> list[dict[str, Any]]:
    """The once-per-revolution fluctuation over each complete wheel revolution of the samples.

    ``theta_rad`` is the wheel angle; each revolution [2 pi k, 2 pi (k + 1)) from the first
    sample's angle is fitted with ``F = b0 + b1 (t - t_mid) + c1 sin theta + c2 cos theta``
    (least squares, valid samples; a revolution with less than MIN_COVERAGE valid samples or a
    mean force below ``floor_n`` is skipped). ``drag_n``: the released-brake force F_0 (for the
    disc's ovality A / (b0 - F_0)).
    """
    out: list[dict[str, Any]] = []
    if len(theta_rad) < 8 or not np.all(np.isfinite(theta_rad)):
        return out
    th0 = float(theta_rad[0])
    k_rev = np.floor((theta_rad - th0) / (2.0 * math.pi)).astype(np.int64)
    for k in range(int(k_rev[-1])):  # the last one is incomplete
        idx = np.flatnonzero(k_rev == k)
        if len(idx) < 16:
            continue
        good = ok[idx] & np.isfinite(force_n[idx])
        if np.count_nonzero(good) < MIN_COVERAGE * len(idx):
            continue
        ii = idx[good]
        tt, th, y = t_s[ii], theta_rad[ii], force_n[ii]
        t_mid = 0.5 * (float(t_s[idx[0]]) + float(t_s[idx[-1]]))
        X = np.column_stack([np.ones(len(ii)), tt - t_mid, np.sin(th), np.cos(th)])
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        b0, _b1, c1, c2 = (float(v) for v in coef)
        if b0 < floor_n:
            continue
        r = y - X @ coef
        dof = max(len(ii) - 4, 1)
        s2 = float(np.dot(r, r)) / dof * _correlation_factor(r)
        cov = s2 * np.linalg.inv(X.T @ X)
        amp = math.hypot(c1, c2)
        g = np.array([0.0, 0.0, c1 / amp, c2 / amp]) if amp > 0.0 else np.zeros(4)
        s_amp = math.sqrt(max(float(g @ cov @ g), 0.0))
        s_b0 = math.sqrt(max(float(cov[0, 0]), 0.0))
        fl = 2.0 * amp / b0
        s_fl = fl * math.sqrt((s_amp / amp) ** 2 + (s_b0 / b0) ** 2) if amp > 0.0 else math.nan
        rev: dict[str, Any] = {
            "revolution": k, "start_s": float(t_s[idx[0]]), "stop_s": float(t_s[idx[-1]]),
            "mean_force_n": b0, "mean_force_sigma_n": s_b0, "amplitude_n": amp, "amplitude_sigma_n": s_amp,
            "peak_to_peak_n": 2.0 * amp, "peak_to_peak_sigma_n": 2.0 * s_amp,
            "fluctuation": fl, "fluctuation_sigma": s_fl,
            "phase_rad": math.atan2(c2, c1), "n_samples": len(ii)}
        if drag_n is not None and math.isfinite(drag_n) and b0 - drag_n > 0.0:
            a = amp / (b0 - drag_n)
            rev["disc_ovality"] = a
            rev["disc_ovality_sigma"] = a * math.sqrt((s_amp / amp) ** 2 + (s_b0 / (b0 - drag_n)) ** 2) \
                if amp > 0.0 else math.nan
        else:
            rev["disc_ovality"] = None
            rev["disc_ovality_sigma"] = None
        out.append(rev)
    return out


@dataclass
class _Side:
    tr: WheelTrace
    start: int  # the wheel's test window on the grid
    stop: int
    cut: int  # first sample at or beyond the slip cut-off (or stop)


def _drag(tr: WheelTrace, onset: int, cfg: AxleConfig, dt: float, force: FloatArray) -> dict[str, Any]:
    """Mean force over the released-brake window before the pedal (rolling resistance + binding)."""
    n_win = round(cfg.binding_window_s / dt)
    b = onset - round(cfg.binding_guard_s / dt)
    a = b - n_win
    base: dict[str, Any] = {"window_s": cfg.binding_window_s, "guard_s": cfg.binding_guard_s}
    if a < 0:
        return {**base, "value_n": None, "sigma_n": None,
                "reason": f"less than {cfg.binding_window_s + cfg.binding_guard_s:g} s of data before the brake onset"}
    sl = slice(a, b)
    good = tr.ok[sl] & np.isfinite(force[sl]) & tr.wheel_present[sl] \
        & (np.nan_to_num(tr.roller_omega_rad_s[sl]) > MIN_ROLLING_SPEED_RAD_S)
    n = int(np.count_nonzero(good))
    base.update({"start_s": float(tr.t_s[a]), "stop_s": float(tr.t_s[b - 1]), "n_samples": n})
    if n < MIN_COVERAGE * n_win:
        return {**base, "value_n": None, "sigma_n": None,
                "reason": "the wheel was not rolling on turning rollers with valid samples throughout the window"}
    mean_alpha = float(np.mean(tr.alpha_rad_s2[sl][good]))
    base["mean_roller_alpha_rad_s2"] = mean_alpha
    if abs(mean_alpha) > cfg.steady_alpha_rad_s2:
        return {**base, "value_n": None, "sigma_n": None,
                "reason": f"the rollers were not at steady speed (mean alpha {mean_alpha:.3g} rad/s^2 > "
                          f"{cfg.steady_alpha_rad_s2:g}): the wheel's own inertia would enter"}
    value = float(np.mean(force[sl][good]))
    sigma = tr.force_sigma_n / math.sqrt(n) if math.isfinite(tr.force_sigma_n) else math.nan
    return {**base, "value_n": value, "sigma_n": _nan_to_none(sigma)}


def _split_drag(f0: dict[str, float | None], s0: dict[str, float | None], w: dict[str, float],
                cfg: AxleConfig) -> dict[str, dict[str, Any]]:
    """Rolling resistance and binding of each side from the released-brake forces F_0 (see the
    module docstring: the split is an assumption, ``cfg.rolling_resistance`` says which)."""
    sides = ("left", "right")
    sig = {s: (v if v is not None else math.nan) for s, v in s0.items()}
    method = cfg.rolling_resistance
    out: dict[str, dict[str, Any]] = {}
    if method == "lower_wheel":
        vals = {s: f0[s] for s in sides}
        if any(v is None for v in vals.values()):
            return {s: {"rolling_resistance_n": None, "binding_n": None, "binding_sigma_n": None,
                        "reason": "the lower-wheel split needs the released-brake force of both wheels"}
                    for s in sides}
        f = {s: float(v) for s, v in vals.items() if v is not None}
        coeffs = {s: f[s] / w[s] for s in sides}
        ref = min(sides, key=lambda k: coeffs[k])
        fr, s_fr = coeffs[ref], sig[ref] / w[ref]
        for s in sides:
            rr_n = fr * w[s]
            if s == ref:
                out[s] = {"rolling_resistance_n": rr_n, "rolling_resistance_sigma_n": _nan_to_none(sig[s]),
                          "binding_n": 0.0, "binding_sigma_n": None,
                          "binding_note": "0 by the lower-wheel assumption (this wheel's drag defines f_r)"}
            else:
                out[s] = {"rolling_resistance_n": rr_n, "rolling_resistance_sigma_n": _nan_to_none(w[s] * s_fr),
                          "binding_n": f[s] - rr_n,
                          "binding_sigma_n": _nan_to_none(math.sqrt(sig[s] ** 2 + (w[s] * s_fr) ** 2))}
            out[s]["rolling_resistance_coeff"] = fr
        return out
    for s in sides:
        v = f0[s]
        if v is None:
            out[s] = {"rolling_resistance_n": None, "binding_n": None, "binding_sigma_n": None,
                      "reason": "no released-brake force"}
        elif method == "coefficient" and cfg.rolling_resistance_coeff is not None:
            rr_n = cfg.rolling_resistance_coeff * w[s]
            out[s] = {"rolling_resistance_n": rr_n, "rolling_resistance_coeff": cfg.rolling_resistance_coeff,
                      "binding_n": v - rr_n, "binding_sigma_n": _nan_to_none(sig[s])}
        else:
            out[s] = {"rolling_resistance_n": None, "binding_n": v, "binding_sigma_n": _nan_to_none(sig[s]),
                      "binding_note": "rolling resistance included (rolling_resistance = none)"}
    return out


@dataclass
class AxleResult:
    """A computed axle test: the JSON-able summary and the arrays of its plots."""

    summary: dict[str, Any]
    arrays: dict[str, Any] = field(default_factory=dict)


def compute_axle(left: StationRun, right: StationRun, wl: TestWindow, wr: TestWindow, cfg: AxleConfig,
                 index: int = 1, truth: Mapping[str, AxleTruth | None] | None = None) -> AxleResult:
    """The measures of one axle test (see the module docstring); ``truth``: the simulated brakes."""
    from rbt_estimator.fit.pipeline import SUSTAIN_S
    origin = min(left.series.t0_ns, right.series.t0_ns)
    trl = _trace(left, origin, None)
    trr = _trace(right, origin, trl.t_s)
    dt = float(np.median(np.diff(trl.t_s))) if len(trl.t_s) > 1 else 1e-3
    # each wheel's window on the common grid (the left's grid)
    (la, lb), (ra, rb) = _window_span(left, wl, origin), _window_span(right, wr, origin)

    def idx(t: float) -> int:
        return int(np.searchsorted(trl.t_s, t - 0.5 * dt))

    sides = {"left": _Side(trl, idx(la), idx(lb) + 1, 0), "right": _Side(trr, idx(ra), idx(rb) + 1, 0)}
    for sd in sides.values():
        sd.cut = _cut_time(sd.tr, sd.start, sd.stop, cfg.cutoff_slip)
    onset = min(sides["left"].start, sides["right"].start)
    end = min(sides["left"].cut, sides["right"].cut, max(sides["left"].stop, sides["right"].stop))
    w = {"left": trl.wheel_load_n, "right": trr.wheel_load_n}
    floor = cfg.imbalance_floor_fraction_of_w * max(w.values())
    m = max(1, round(cfg.smoothing_s / dt)) | 1  # odd
    ok_both = trl.ok & trr.ok
    # the application ends at the first cut-off or where the brake is released, found on the measured
    # forces (corrected when there are any); every quantity, the truth too, is evaluated on these samples
    ref = [(trl.force_corrected_n, trr.force_corrected_n), (trl.force_n, trr.force_n)]
    fl_ref, fr_ref = next(((a, b) for a, b in ref if np.any(np.isfinite(a[onset:end]))), ref[1])
    end = _release_index(moving_mean(fl_ref, ok_both, m) + moving_mean(fr_ref, ok_both, m), onset, end,
                         cfg.release_fraction, cfg.release_rate_per_s * dt)
    n_sus = max(1, round(SUSTAIN_S / dt))
    has_truth = trl.truth_force_n is not None and trr.truth_force_n is not None
    quantities = [_Quantity("corrected", trl.force_corrected_n, trr.force_corrected_n, True),
                  _Quantity("uncorrected", trl.force_n, trr.force_n, False)]
    if has_truth:
        assert trl.truth_force_n is not None and trr.truth_force_n is not None
        quantities.append(_Quantity("truth", trl.truth_force_n, trr.truth_force_n, False))
    t_rel0 = float(trl.t_s[onset])
    per_q: dict[str, dict[str, Any]] = {}
    arrays: dict[str, Any] = {"t_s": trl.t_s, "onset": onset, "end": end, "floor_n": floor,
                              "sides": {s: (sd.start, sd.stop, sd.cut) for s, sd in sides.items()}}
    for q in quantities:
        is_truth = q.name == "truth"
        okq = np.ones(len(trl.t_s), dtype=bool) if is_truth else ok_both
        e = end
        fl_s = moving_mean(q.fl, okq, m)
        fr_s = moving_mean(q.fr, okq, m)
        imb = imbalance_trace(fl_s, fr_s, floor)
        mask = np.zeros(len(imb), dtype=bool)
        mask[onset:e] = True
        imb_eval = np.where(mask, imb, np.nan)
        arrays[q.name] = {"left": fl_s, "right": fr_s, "imbalance": imb_eval}
        block: dict[str, Any] = {}
        if np.any(np.isfinite(imb_eval)):
            k = int(np.nanargmax(imb_eval))
            fl_k, fr_k = float(fl_s[k]), float(fr_s[k])
            s_m = {s: sides[s].tr.force_sigma_n / math.sqrt(m) for s in sides}
            if q.jc_term:
                for s, arr in (("left", trl), ("right", trr)):
                    a_k = float(moving_mean(arr.alpha_rad_s2, okq, m)[k])
                    s_m[s] = math.hypot(s_m[s], abs(a_k) * arr.inertia_jc_stddev_kg_m2 / arr.roller_radius_m)
            sig = _imbalance_sigma(fl_k, fr_k, s_m["left"], s_m["right"]) if not is_truth else math.nan
            block["imbalance"] = {
                "value": float(imb_eval[k]), "sigma": _nan_to_none(sig), "t_s": float(trl.t_s[k]) - t_rel0,
                "left_force_n": fl_k, "right_force_n": fr_k, "weaker": "left" if fl_k < fr_k else "right",
                "evaluated_s": [0.0, float(trl.t_s[e - 1]) - t_rel0],
                "n_evaluated": int(np.count_nonzero(np.isfinite(imb_eval)))}
        elif not np.any(np.isfinite(q.fl[onset:e])) or not np.any(np.isfinite(q.fr[onset:e])):
            block["imbalance"] = {"value": None, "sigma": None,
                                  "reason": f"no {q.name} forces (corrected ones need a Jc: no calibration)"}
        else:
            block["imbalance"] = {"value": None, "sigma": None,
                                  "reason": f"the larger force never reached the evaluation floor {floor:.0f} N "
                                            "before the first wheel's cut-off or the release"}
        peaks: dict[str, Any] = {}
        for s, f in (("left", q.fl), ("right", q.fr)):
            sd = sides[s]
            c = sd.cut
            sl = slice(sd.start, max(c, sd.start + n_sus))
            okk = np.ones(sl.stop - sl.start, dtype=bool) if is_truth else sd.tr.ok[sl]
            val, kk = _sustained_max(f[sl], okk, n_sus)
            sg = sd.tr.force_sigma_n / math.sqrt(n_sus)
            if q.jc_term and kk >= 0:
                a_k = float(sd.tr.alpha_rad_s2[sl][kk])
                sg = math.hypot(sg, abs(a_k) * sd.tr.inertia_jc_stddev_kg_m2 / sd.tr.roller_radius_m)
            peaks[s] = {"value_n": _nan_to_none(val), "sigma_n": None if is_truth else _nan_to_none(sg),
                        "t_s": float(sd.tr.t_s[sl][kk]) - t_rel0 if kk >= 0 else None,
                        "until_s": float(sd.tr.t_s[min(c, len(sd.tr.t_s) - 1)]) - t_rel0,
                        "ended_by": "slip cut-off" if c < sd.stop else "end of the test"}
        block["brake_force"] = peaks
        pl, pr = peaks["left"]["value_n"], peaks["right"]["value_n"]
        if pl is not None and pr is not None and max(pl, pr) > 0.0:
            lo, hi = min(pl, pr), max(pl, pr)
            sl_, sr_ = peaks["left"]["sigma_n"] or math.nan, peaks["right"]["sigma_n"] or math.nan
            s_lo, s_hi = (sl_, sr_) if pl <= pr else (sr_, sl_)
            ratio = lo / hi
            block["peak_ratio"] = {"value": ratio, "sigma": None if is_truth else _nan_to_none(
                _ratio_sigma(lo, hi, s_lo, s_hi)), "imbalance": 1.0 - ratio,
                "weaker": "left" if pl < pr else "right"}
            wa = w["left"] + w["right"]
            block["efficiency"] = {"value": (pl + pr) / wa, "sigma": None if is_truth else _nan_to_none(
                math.hypot(sl_, sr_) / wa), "axle_weight_n": wa}
        else:
            block["peak_ratio"] = {"value": None, "sigma": None, "reason": "a wheel has no brake force"}
            block["efficiency"] = {"value": None, "sigma": None, "reason": "a wheel has no brake force"}
        per_q[q.name] = block
    # drag with the brake released: rolling resistance + binding (corrected force; truth for comparison)
    drag: dict[str, dict[str, Any]] = {}
    for s, sd in sides.items():
        drag[s] = _drag(sd.tr, onset, cfg, dt, sd.tr.force_corrected_n)
        if sd.tr.truth_force_n is not None:
            td = _drag(sd.tr, onset, cfg, dt, sd.tr.truth_force_n)
            drag[s]["truth_value_n"] = td["value_n"]
    split = _split_drag({s: drag[s]["value_n"] for s in sides}, {s: drag[s]["sigma_n"] for s in sides}, w, cfg)
    # ovality of each wheel over its complete revolutions before its cut-off
    ovality: dict[str, dict[str, Any]] = {}
    for s, sd in sides.items():
        tr = sd.tr
        if cfg.wheel_radius_m is None:
            ovality[s] = {"value": None, "reason": "no wheel radius given (fit --wheel-radius M): the wheel "
                                                   "revolution is the idler angle r_id / r_w"}
            continue
        theta = tr.idler_angle_rad * tr.idler_radius_m / cfg.wheel_radius_m
        sl = slice(sd.start, sd.cut)
        f0 = drag[s]["value_n"]
        floor_ov = cfg.ovality_floor_fraction_of_w * tr.wheel_load_n
        revs = fit_ovality(tr.t_s[sl], tr.force_corrected_n[sl], tr.ok[sl], theta[sl], f0, floor_ov)
        revs_u = fit_ovality(tr.t_s[sl], tr.force_n[sl], tr.ok[sl], theta[sl], f0, floor_ov)
        revs_t = (fit_ovality(tr.t_s[sl], tr.truth_force_n[sl], np.ones(sl.stop - sl.start, dtype=bool), theta[sl],
                              drag[s].get("truth_value_n"), floor_ov) if tr.truth_force_n is not None else [])
        if not revs:
            ovality[s] = {"value": None, "revolutions": [],
                          "reason": "no complete wheel revolution with valid samples and a mean force above "
                                    f"{floor_ov:.0f} N before the cut-off"}
            continue
        best = max(revs, key=lambda r: r["mean_force_n"])
        entry: dict[str, Any] = {
            "value": best["fluctuation"], "sigma": best["fluctuation_sigma"], "revolution": best["revolution"],
            **{k: best[k] for k in ("peak_to_peak_n", "peak_to_peak_sigma_n", "amplitude_n", "amplitude_sigma_n",
                                     "mean_force_n", "phase_rad", "disc_ovality", "disc_ovality_sigma",
                                     "start_s", "stop_s")},
            "wheel_radius_m": cfg.wheel_radius_m, "revolutions": revs}
        for name, rv in (("uncorrected", revs_u), ("truth", revs_t)):
            match = [r for r in rv if r["revolution"] == best["revolution"]]
            entry[name] = ({k: match[0][k] for k in ("fluctuation", "amplitude_n", "phase_rad", "disc_ovality")}
                           if match else None)
        ovality[s] = entry
    wheels: dict[str, Any] = {}
    for s, sd in sides.items():
        run = left if s == "left" else right
        win = wl if s == "left" else wr
        wheels[s] = {
            "test": win.key or win.test_id, "station": run.namespace, "wheel_load_n": w[s],
            "brake_force_n": per_q["corrected"]["brake_force"][s]["value_n"],
            "brake_force_sigma_n": per_q["corrected"]["brake_force"][s]["sigma_n"],
            "brake_force_uncorrected_n": per_q["uncorrected"]["brake_force"][s]["value_n"],
            "cutoff_s": float(sd.tr.t_s[min(sd.cut, len(sd.tr.t_s) - 1)]) - t_rel0,
            "drag_n": drag[s]["value_n"], "drag_sigma_n": drag[s]["sigma_n"], "drag": drag[s],
            **split[s], "ovality": ovality[s],
            "force_sigma_per_sample_n": _nan_to_none(sd.tr.force_sigma_n),
            "inertia_jc_stddev_kg_m2": sd.tr.inertia_jc_stddev_kg_m2}
        if run.calibration is None or not math.isfinite(sd.tr.force_sigma_n):
            wheels[s]["uncertainty_note"] = "no identified load-cell noise: sigmas unknown"
    summary: dict[str, Any] = {
        "id": f"axle-{index}", "bag": left.bag, "stations": {"left": left.namespace, "right": right.namespace},
        "tests": {"left": wl.key or wl.test_id, "right": wr.key or wr.test_id},
        "onset_s": t_rel0, "t0_ns": origin + round(t_rel0 * 1e9),
        "settings": {"smoothing_s": cfg.smoothing_s, "imbalance_floor_n": floor, "cutoff_slip": cfg.cutoff_slip,
                     "rolling_resistance": cfg.rolling_resistance,
                     "rolling_resistance_coeff": cfg.rolling_resistance_coeff,
                     "wheel_radius_m": cfg.wheel_radius_m, "binding_window_s": cfg.binding_window_s},
        "wheels": wheels,
        "imbalance": per_q["corrected"]["imbalance"], "peak_ratio": per_q["corrected"]["peak_ratio"],
        "efficiency": per_q["corrected"]["efficiency"],
        "uncorrected": {k: per_q["uncorrected"][k] for k in ("imbalance", "peak_ratio", "efficiency", "brake_force")},
    }
    if run_truth := per_q.get("truth"):
        summary["truth"] = _truth_block(per_q, run_truth, wheels, truth or {})
    return AxleResult(summary, arrays)


def _err(v: Any, ref: Any) -> float | None:
    return float(v) - float(ref) if v is not None and ref is not None else None


def _truth_block(per_q: dict[str, dict[str, Any]], tq: dict[str, Any], wheels: dict[str, Any],
                 truth: Mapping[str, AxleTruth | None]) -> dict[str, Any]:
    """The measures on sim/truth's forces (same definitions, same windows) and the errors of the
    corrected and uncorrected measures against them (imbalance and ratios in fraction units)."""
    out: dict[str, Any] = {"source": "sim/truth friction_force through the same definitions", **tq, "errors": {}}
    for q in ("corrected", "uncorrected"):
        b = per_q[q]
        out["errors"][q] = {
            "imbalance": _err(b["imbalance"].get("value"), tq["imbalance"].get("value")),
            "peak_ratio": _err(b["peak_ratio"].get("value"), tq["peak_ratio"].get("value")),
            "efficiency": _err(b["efficiency"].get("value"), tq["efficiency"].get("value")),
            "brake_force_n": {s: _err(b["brake_force"][s]["value_n"], tq["brake_force"][s]["value_n"])
                              for s in ("left", "right")}}
    wt: dict[str, Any] = {}
    for s in ("left", "right"):
        wh = wheels[s]
        t = truth.get(s)
        ov = wh["ovality"]
        entry: dict[str, Any] = {
            "drag_n": wh["drag"].get("truth_value_n"),
            "drag_error_n": _err(wh["drag_n"], wh["drag"].get("truth_value_n")),
            "ovality_truth": ov.get("truth") if isinstance(ov, dict) else None}
        if isinstance(ov, dict) and ov.get("truth"):
            tr_ov = ov["truth"]
            entry["ovality_amplitude_rel_error"] = (ov["amplitude_n"] / tr_ov["amplitude_n"] - 1.0
                                                    if tr_ov["amplitude_n"] else None)
            if ov.get("uncorrected"):
                entry["ovality_amplitude_rel_error_uncorrected"] = (
                    ov["uncorrected"]["amplitude_n"] / tr_ov["amplitude_n"] - 1.0 if tr_ov["amplitude_n"] else None)
        if t is not None:
            entry.update({"simulated_binding_torque_nm": t.binding_torque_nm, "binding_force_n": t.binding_force_n,
                          "rolling_resistance_n": t.rolling_resistance_n, "disc_ovality": t.ovality_amplitude,
                          "disc_ovality_phase_rad": t.ovality_phase_rad, "brake_gain": t.brake_gain,
                          "binding_error_n": _err(wh.get("binding_n"), t.binding_force_n)})
            if isinstance(ov, dict) and ov.get("disc_ovality") is not None and t.ovality_amplitude > 0.0:
                entry["disc_ovality_rel_error"] = ov["disc_ovality"] / t.ovality_amplitude - 1.0
        wt[s] = entry
    out["wheels"] = wt
    return out
