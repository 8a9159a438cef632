# ruff: noqa: N812, PLR0917, E501
# (models as M: maths-style alias; builders take explicit arguments; HTML/.tir template lines)
"""One bag -> tests, mu-slip points, fits and truth errors; groups of tests -> combined fits.

Results are plain JSON-able dictionaries (they cross process boundaries in the batch) plus the
point arrays for the CSV and the plots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rbt_common.cell import CellConfig
from rbt_common.stations import station_metadata
from rbt_common.tire import TireModelParams, mu

from rbt_estimator.core.calibration import calibrate_run, identify_drive, with_calibration
from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.errors import EstimatorError
from rbt_estimator.core.estimator import inertia_samples, reestimate, run_batch
from rbt_estimator.core.store import load_calibration
from rbt_estimator.core.types import STATUS_NOT_CALIBRATED, CalibrationRecord, EstimateBlock
from rbt_estimator.fit import models as M
from rbt_estimator.fit.axle import AxleConfig
from rbt_estimator.fit.bagio import BagData, StationData, last_valid_calibration, read_bag
from rbt_estimator.fit.errors import BagContentError
from rbt_estimator.fit.points import (
    END_OF_DATA,
    DetectionConfig,
    MuSlipPoints,
    Series,
    TestWindow,
    detect_windows,
    extract_points,
    windows_from_states,
)
from rbt_estimator.fit.sources import (
    CellSource,
    TrueTire,
    estimator_config,
    resolve_cell,
    tire_identity,
    true_tire_from_metadata,
    vehicle_and_tire,
)

FloatArray = npt.NDArray[np.float64]

#: mu_tire_sliding criterion: a test "reaches sliding" when it holds at least MIN_SLIDING_S worth of
#: valid points at slip >= SLIDING_SLIP (a locked or nearly locked wheel; the reported value is the
#: median of those points, so for a wheel that locks it is the slip-1 value: the paper's tire is 4 %
#: above mu_s at slip 0.9, 0 % at 1). 50 ms = 50 samples at 1 kHz: averages the
#: load-cell noise (sigma ~0.0025 in mu) to < 0.001, and a sweep that merely passes 0.9 on its way
#: to lock-up and is released at once does not count. Otherwise mu_tire_sliding is null with a reason
#: (a fit's value at slip 1 is an extrapolation, not a measured sliding friction).
SLIDING_SLIP = 0.9
MIN_SLIDING_S = 0.05
#: the sustained maximum of a test: the largest mean over this long (20 samples at 1 kHz: the mean of
#: 20 samples has 1/sqrt(20) = 0.22 of the per-sample noise, so it is not the noisiest point's value)
SUSTAIN_S = 0.02
#: a test whose data end inside it is complete when it ended in a steady hold: over the last HOLD_S
#: the 50 ms means of slip stay within HOLD_SLIP_BAND and of the brake force within HOLD_FORCE_BAND
#: (fraction of W); a brake ramp cut off by the end of the data moves far more
HOLD_S = 0.5
HOLD_SLIP_BAND = 0.01
HOLD_FORCE_BAND = 0.02
#: CellState values that abort a test (rbt_msgs/msg/CellState FAULT, EMERGENCY_STOP)
ABORT_STATES = {7: "FAULT", 8: "EMERGENCY_STOP"}


@dataclass(frozen=True)
class FitOptions:
    #: ``--cell FILE``; None: every bag's own recorded cell configuration (refused when absent)
    cell: CellSource | None = None
    use_bag_estimate: bool = False
    causal: bool = False
    calibration_file: Path | None = None
    inertia_jc_kg_m2: float | None = None  # a Jc given by hand (--jc) for bags without a calibration
    calibration_from: str = ""  # where inertia_jc_kg_m2 came from ("--jc", "bench", ...)
    #: the batch's identifying calibration (e.g. the no-wheel spin-up bag's), lent to bags without one
    batch_calibration: CalibrationRecord | None = None
    batch_calibration_bag: str = ""  # the bag it was identified on
    batch_calibration_source: str = ""  # namespace and how it was identified there
    models: tuple[str, ...] = M.MODEL_NAMES
    loss: str = "soft_l1"
    f_scale: float = M.DEFAULT_F_SCALE
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    #: a retainer held the non-tested wheel (paper Eq. 23-24): a tire with mu_p >= sin(beta) is then judged
    retainer_fitted: bool = False
    #: the tested tire's unloaded radius and vertical stiffness for the .tir file (not measured by the cell)
    tire_unloaded_radius_m: float | None = None
    tire_vertical_stiffness_n_m: float | None = None
    #: the axle measures' settings (fit/axle.py: a bag with .../left and .../right stations)
    axle: AxleConfig = field(default_factory=AxleConfig)


@dataclass
class StationRun:
    """What the plots and the report need of one station of one bag."""

    bag: str
    namespace: str
    side: str
    series: Series
    calibration: CalibrationRecord | None
    calibration_source: str
    calibration_kind: str
    calibration_bag: str | None
    spinup: dict[str, FloatArray] | None
    truth: dict[str, FloatArray] | None
    true_tire: TireModelParams | None
    true_curve_source: str
    cell: CellSource | None = None
    cell_notes: list[str] = field(default_factory=list)
    #: the bag's recorded identity of the tested tire (None: not recorded; see fit.sources); a
    #: test's own (its start_test request's tire_id) is its report's ``tire_identity``
    tire_identity: str | None = None
    tests: list[dict[str, Any]] = field(default_factory=list)
    #: keyed by the test's unique key (TestWindow.key)
    points: dict[str, MuSlipPoints] = field(default_factory=dict)
    fits: dict[str, dict[str, M.FitResult]] = field(default_factory=dict)
    fits_uncorrected: dict[str, dict[str, M.FitResult]] = field(default_factory=dict)
    windows: list[TestWindow] = field(default_factory=list)
    #: motor/command messages used as filter events (None: the bag has no motor/command topic)
    motor_commands: int | None = None
    drive_note: str = ""


def _nan_to_none(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


#: provenance kinds of a calibration in the report (``source_kind``)
CAL_SPINUP = "spin-up"  # identified by the fit on this bag's no-wheel spin-up
CAL_TOPIC = "calibration topic"  # the bag's recorded ``calibration`` topic (the live estimator's)
CAL_BATCH = "batch"  # identified on another bag of the batch (source_bag), lent to this one
CAL_FILE = "file"  # --calibration FILE
CAL_MANUAL = "manual"  # --jc (no identification: sigma and sample count unknown)
CAL_NONE = "none"


def calibration_dict(c: CalibrationRecord | None, source: str, kind: str = CAL_NONE,
                     source_bag: str | None = None) -> dict[str, Any]:
    """The report's calibration keys (interfaces.md) plus provenance.

    ``inertia_jc_stddev``, ``sample_count`` and ``method`` are those of the identification itself,
    also when the Jc is lent by another bag of the batch (``source_kind`` "batch", ``source_bag``).
    """
    if c is None:
        return {"inertia_jc": None, "inertia_jc_stddev": None, "sample_count": 0, "method": "none",
                "valid": False, "source": source or "none", "source_kind": CAL_NONE, "source_bag": None,
                "message": "no calibration: corrected values are absent"}
    return {"inertia_jc": _nan_to_none(c.inertia_jc_kg_m2), "inertia_jc_stddev": _nan_to_none(c.inertia_jc_stddev_kg_m2),
            "sample_count": int(c.sample_count), "method": c.method, "valid": bool(c.valid), "source": source,
            "source_kind": kind, "source_bag": source_bag, "data_source": c.data_source or None,
            "residual_rms_nm": _nan_to_none(c.residual_rms_nm), "message": c.message}


def fit_to_dict(f: M.FitResult, slip: FloatArray, y: FloatArray, report_points: int = M.REPORT_CURVE_POINTS) -> dict[str, Any]:
    """A fit in the report's shape: params, rms, curve, plus CIs, AIC/BIC, identification and the peak.

    ``peak_mu_tire`` / ``slip_at_peak`` are the curve's maximum; they are a measured peak only when
    ``identified`` and ``peak_reached`` (the data pass the peak, :func:`models.peak_coverage`).
    """
    from dataclasses import asdict

    s = np.linspace(0.0, 1.0, report_points)
    pk, spk = f.peak()
    params: dict[str, Any] = {k: float(v) for k, v in asdict(f.params).items()}
    if f.model == "magic_formula":
        params["coefficients_at_load"] = {k: float(v) for k, v in
                                          f.params.coefficients(f.normal_force_n).items()}  # type: ignore[union-attr]
    if f.model == "julien":
        params["stiffness_k_n"] = float(f.params.stiffness_k_n)  # type: ignore[union-attr]
        params["note"] = ("only K = k_t l_t lambda and l_t/lambda are identified; l_t is fixed to "
                          f"{M.REFERENCE_CONTACT_LENGTH_M} m")
    issues = f.identification_issues
    covered, cover_why = M.peak_coverage(f, slip, y)
    ci = f.peak_ci95()
    return {
        "params": params, "fitted_variables": f.variables,
        "ci95": {k: [lo, hi] for k, (lo, hi) in f.ci95.items()},
        "bounds": {k: [lo, hi] for k, (lo, hi) in f.bounds.items()},
        "rms": f.rms, "rms_weighted": f.rms_weighted, "aic": f.aic, "bic": f.bic, "n_points": f.n_points,
        "n_parameters": f.n_parameters, "converged": f.success, "normal_force_n": f.normal_force_n,
        "identified": not issues, "identification_issues": issues,
        "peak_reached": covered, "peak_reached_reason": cover_why or "the data pass the fitted peak",
        "peak_mu_tire": pk, "slip_at_peak": spk,
        "peak_mu_tire_ci95": list(ci[0]) if ci else None, "slip_at_peak_ci95": list(ci[1]) if ci else None,
        "curve": {"slip": [round(float(x), 6) for x in s], "mu_tire": [round(float(y), 6) for y in f.mu(s)]},
    }


def _series_from_blocks(blocks: list[EstimateBlock], cfg: EstimatorConfig) -> Series:
    cat = np.concatenate
    t_ns = cat([b.stamp_ns + np.round(np.arange(len(b)) * b.sample_period_s * 1e9) for b in blocks])
    t0 = int(t_ns[0])
    return Series(
        t_s=(t_ns - t0) / 1e9, t0_ns=t0, slip=cat([b.slip for b in blocks]),
        brake_force_n=cat([b.brake_force_n for b in blocks]),
        brake_force_corrected_n=cat([b.brake_force_corrected_n for b in blocks]),
        roller_omega_rad_s=cat([b.roller_omega_rad_s for b in blocks]),
        idler_omega_rad_s=cat([b.idler_omega_rad_s for b in blocks]),
        roller_alpha_rad_s2=cat([b.roller_alpha_rad_s2 for b in blocks]),
        status=cat([b.sample_status for b in blocks]).astype(np.uint32),
        wheel_present=cat([b.wheel_present for b in blocks]).astype(bool),
        wheel_load_n=cfg.wheel_load_n, normal_force_n=cfg.normal_force_n,
        inertia_jc_kg_m2=float(blocks[-1].inertia_jc_kg_m2))


def _series_from_bag_estimate(st: StationData, cfg: EstimatorConfig) -> Series:
    e = st.estimate
    need = ("slip", "brake_force", "brake_force_corrected", "roller_angular_acceleration")
    missing = [k for k in need if k not in e]
    if missing:
        raise BagContentError(f"{st.namespace}/estimate lacks {missing}; run without --use-bag-estimate")
    n = len(e["slip"])
    t_ns = e["t_ns"]
    t0 = int(t_ns[0])
    omega_r = e.get("roller_angular_velocity", np.full(n, np.nan))
    omega_i = e.get("idler_angular_velocity", np.full(n, np.nan))
    status = e.get("sample_status", np.zeros(n)).astype(np.uint32)
    wheel = np.nan_to_num(omega_i, nan=0.0) > cfg.calib_max_idler_speed_rad_s
    if not np.any(np.isfinite(omega_r)):  # contract v1 BrakeEstimate without speeds: slip decides
        omega_r = np.where(np.isfinite(e["slip"]), 10.0, 0.0)
        wheel = np.isfinite(e["slip"])
    jc = e.get("inertia_jc", np.array([math.nan]))
    return Series(t_s=(t_ns - t0) / 1e9, t0_ns=t0, slip=e["slip"], brake_force_n=e["brake_force"],
                  brake_force_corrected_n=e["brake_force_corrected"], roller_omega_rad_s=omega_r,
                  idler_omega_rad_s=omega_i, roller_alpha_rad_s2=e["roller_angular_acceleration"], status=status,
                  wheel_present=wheel, wheel_load_n=cfg.wheel_load_n, normal_force_n=cfg.normal_force_n,
                  inertia_jc_kg_m2=float(jc[-1]))


def _truth_on(series: Series, st: StationData) -> dict[str, FloatArray] | None:
    if not st.truth or "slip" not in st.truth:
        return None
    t = (st.truth["t_ns"] - series.t0_ns) / 1e9
    out: dict[str, FloatArray] = {}
    for k in ("slip", "friction_force", "roller_angular_velocity", "wheel_angular_velocity",
              "idler_angular_velocity"):
        if k in st.truth:
            out[k] = np.interp(series.t_s, t, st.truth[k], left=np.nan, right=np.nan)
    return out


def _peak_index(y: FloatArray) -> int | None:
    if not np.any(np.isfinite(y)):
        return None
    return int(np.nanargmax(y))


def _fit_set(slip: FloatArray, y: FloatArray, n_force: float, o: FitOptions
             ) -> tuple[dict[str, M.FitResult], dict[str, str]]:
    data = M.make_data(slip, y)
    return M.fit_all(data, n_force, o.models, loss=o.loss, f_scale=o.f_scale)


def fits_block(fits: dict[str, M.FitResult], errors: dict[str, str], slip: FloatArray, y: FloatArray
               ) -> dict[str, Any]:
    """Every fit, the best identified one (``best_fit``; None when no fit is identified and passes its
    peak, ``best_fit_reason`` says why) and the lowest-AIC one whatever its identification."""
    best, why = M.best_identified(fits, slip, y)
    return {"fits": {m: fit_to_dict(f, slip, y) for m, f in fits.items()}, "best_fit": best,
            "best_fit_reason": ("lowest AIC among the identified fits whose peak the data pass" if best else
                                ("no fit is identified with its peak reached: " + "; ".join(f"{m}: {w}" for m, w in why.items())
                                 if fits else "no fit")),
            "not_best_because": why,
            "lowest_aic_fit": M.best_model(fits), "fit_errors": errors,
            "slip_range": [_nan_to_none(float(np.min(slip))) if len(slip) else None,
                           _nan_to_none(float(np.max(slip))) if len(slip) else None]}


def true_peak(true_tire: TireModelParams, n_force: float) -> tuple[float, float]:
    return M.curve_peak(true_tire, n_force)


def curve_errors(f: M.FitResult, true_tire: TireModelParams, n_force: float) -> dict[str, float]:
    """A fitted curve against the true one over slip 0..1 (peak and slip at the peak relative)."""
    def true(x: FloatArray) -> FloatArray:
        return mu(x, true_tire, n_force)

    tpk, tspk = true_peak(true_tire, n_force)
    pk, spk = f.peak()
    return {"rms_vs_true_curve": M.curve_rms(f.mu, true), "peak_mu_tire": pk, "true_peak_mu_tire": tpk,
            "peak_rel_error": pk / tpk - 1.0, "slip_at_peak": spk, "true_slip_at_peak": tspk,
            "slip_at_peak_rel_error": spk / tspk - 1.0}


def _err_stats(est: FloatArray, ref: FloatArray) -> dict[str, float | None]:
    d = est - ref
    d = d[np.isfinite(d)]
    if not len(d):
        return {"rms": None, "max_abs": None, "bias": None}
    return {"rms": float(np.sqrt(np.mean(d**2))), "max_abs": float(np.max(np.abs(d))), "bias": float(np.mean(d))}


def _spinup(blocks: list[EstimateBlock], cfg: EstimatorConfig, c: CalibrationRecord, series: Series
            ) -> dict[str, FloatArray] | None:
    smp = inertia_samples(blocks, cfg)
    if not np.any(smp.usable):
        return None
    idx = np.flatnonzero(smp.usable)
    a, b = int(idx[0]), int(idx[-1]) + 1
    sl = slice(a, b)
    fitted = c.inertia_jc_kg_m2 * series.roller_alpha_rad_s2[sl] + c.load_cell_offset_n * cfg.lever_arm_m
    return {"t_s": series.t_s[sl], "torque_nm": smp.torque_nm[sl], "fitted_nm": fitted,
            "usable": smp.usable[sl].astype(np.float64)}


def process_station(bagd: BagData, st: StationData, cfg: EstimatorConfig, o: FitOptions,
                    cell: CellSource | None = None, true: TrueTire | None = None,
                    cell_notes: list[str] | None = None) -> StationRun:
    bag_name = bagd.path.name.rstrip("/") or str(bagd.path)
    calib: CalibrationRecord | None = None
    source, kind, cal_bag = "", CAL_NONE, None
    spin: dict[str, FloatArray] | None = None
    drive_note = ""
    if o.use_bag_estimate:
        if not st.estimate:
            raise BagContentError(f"{bagd.path}: --use-bag-estimate but no {st.namespace}/estimate topic")
        series = _series_from_bag_estimate(st, cfg)
        calib = last_valid_calibration(st)
        if calib is not None:
            source, kind, cal_bag = f"{st.namespace}/calibration topic", CAL_TOPIC, str(bagd.path)
    else:
        sensor_blocks = st.blocks
        if not any(getattr(b, "sensor", "") == "roller" for b in sensor_blocks):
            raise BagContentError(f"{bagd.path}: {st.namespace} has no roller-speed samples")
        causal = run_batch(cfg, sensor_blocks)
        if not causal:
            raise BagContentError(f"{bagd.path}: the estimator produced no output (no aligned samples)")
        own: CalibrationRecord | None = None
        if o.calibration_file is not None:
            calib, source, kind = load_calibration(o.calibration_file), f"file {o.calibration_file}", CAL_FILE
        else:
            rec = last_valid_calibration(st)
            if rec is not None:
                calib, source, kind, cal_bag = rec, f"{st.namespace}/calibration topic", CAL_TOPIC, str(bagd.path)
            else:
                own = calibrate_run(causal, cfg, 0, str(bagd.path))
                if own.valid:
                    calib, source, kind = own, "identified on this bag's no-wheel spin-up", CAL_SPINUP
                    cal_bag = str(bagd.path)
                elif o.batch_calibration is not None and o.batch_calibration.valid:
                    calib, kind, cal_bag = o.batch_calibration, CAL_BATCH, o.batch_calibration_bag
                    source = f"batch: lent by {o.batch_calibration_bag} ({o.batch_calibration_source})"
                elif o.inertia_jc_kg_m2 is not None and math.isfinite(o.inertia_jc_kg_m2):
                    calib = CalibrationRecord(o.inertia_jc_kg_m2, math.nan, 0, math.nan, "manual", True,
                                              f"Jc given by hand ({o.calibration_from or 'option'}); not identified",
                                              0, o.calibration_from, cfg.digest())
                    source, kind = f"manual: {o.calibration_from or 'option'}", CAL_MANUAL
        jc = calib.inertia_jc_kg_m2 if calib is not None and calib.valid else math.nan
        if calib is not None and calib.valid and not math.isfinite(calib.drive_inertia_kg_m2):
            # as the estimate CLI: the drive inertia from this bag's braking data (kinematic filter if not)
            try:
                calib = identify_drive(calib, cfg, sensor_blocks, str(bagd.path))
                drive_note = f"drive inertia identified on {bagd.path}"
            except EstimatorError as exc:
                drive_note = f"drive inertia not identified ({exc}): kinematic filter"
        filt = with_calibration(cfg, calib)
        if filt is not cfg:
            causal = run_batch(filt, sensor_blocks)
        blocks = reestimate(filt, causal, jc, zero_phase=not o.causal)
        series = _series_from_blocks(blocks, filt)
        if own is not None and own.valid:
            spin = _spinup(blocks, filt, own, series)
    if st.refused_calibrations:
        source = f"{source or 'no calibration'}; {st.refused_calibrations[-1]}"
    truth = _truth_on(series, st)
    tt = true if true is not None else TrueTire(None, "no true tire curve: not looked up")
    run = StationRun(bag_name, st.namespace, st.side, series, calib, source, kind, cal_bag, spin, truth,
                     tt.params if truth is not None else None, tt.source if truth is not None else "",
                     cell=cell, cell_notes=list(cell_notes or []),
                     tire_identity=tire_identity(bagd.custom_data, tt), drive_note=drive_note)
    prefix = bag_name if st.namespace in ("", "/rbt") else f"{bag_name}{st.namespace.replace('/', '_')}"
    windows = windows_from_states(series, st.states, prefix) if st.states else []
    if not windows:
        windows = detect_windows(series, prefix, cfg.load_cell_sigma_n * cfg.lever_arm_m / cfg.roller_radius_m,
                                 o.detection)
    seen: dict[str, int] = {}
    keyed = []
    for w in windows:
        seen[w.test_id] = seen.get(w.test_id, 0) + 1
        base = f"{bag_name}{st.namespace}/{w.test_id}"
        keyed.append(replace(w, key=base if seen[w.test_id] == 1 else f"{base}#{seen[w.test_id]}"))
    run.windows = keyed
    run.motor_commands = None if o.use_bag_estimate else st.motor_commands
    for w in keyed:
        t = _test(run, w, o, cfg)
        t.update(vehicle_and_tire(bagd.custom_data, tt, w.vehicle_id, w.tire_id))  # the test's own, else the bag's
        run.tests.append(t)
    return run


def _sample_period_s(s: Series) -> float:
    return float(np.median(np.diff(s.t_s))) if len(s) > 1 else 1e-3


def sliding_friction(slip: FloatArray, mu_tire: FloatArray, sample_period_s: float) -> tuple[float | None, str]:
    """(mu_tire_sliding, its source): the median mu_tire of the points at slip >= SLIDING_SLIP when
    there are at least MIN_SLIDING_S worth of them, else (None, why not)."""
    need = max(1, round(MIN_SLIDING_S / sample_period_s))  # a live bag's median period is 1 ms +- jitter
    sliding = (slip >= SLIDING_SLIP) & np.isfinite(mu_tire)
    n = int(np.count_nonzero(sliding))
    if n >= need:
        return float(np.median(mu_tire[sliding])), f"median of {n} points at slip >= {SLIDING_SLIP}"
    top = float(np.nanmax(slip)) if len(slip) and np.any(np.isfinite(slip)) else math.nan
    return None, (f"not reached: the test never slides ({n} points at slip >= {SLIDING_SLIP}, "
                  f"{need} needed = {MIN_SLIDING_S} s; max slip {top:.3f})")


def sustained_maximum(y: FloatArray, sample_period_s: float, window_s: float = SUSTAIN_S) -> float | None:
    """The largest mean of ``y`` over ``window_s`` of consecutive points (None: too few points)."""
    v = np.asarray(y, dtype=np.float64)
    v = v[np.isfinite(v)]
    n = max(1, round(window_s / sample_period_s))
    if len(v) < n:
        return None
    c = np.concatenate(([0.0], np.cumsum(v)))
    return float(np.max((c[n:] - c[:-n]) / n))


def steady_end(s: Series, w: TestWindow) -> tuple[bool, str]:
    """Did the window end in a steady hold (slip and brake force settled over the last HOLD_S)?"""
    dt = _sample_period_s(s)
    n_hold = round(HOLD_S / dt)
    n_avg = max(1, round(0.05 / dt))
    a = max(w.start, w.stop - n_hold)
    if w.stop - w.start < n_hold:
        return False, f"shorter than the {HOLD_S} s a steady hold needs"
    f = np.where(np.isfinite(s.brake_force_corrected_n), s.brake_force_corrected_n, s.brake_force_n)[a:w.stop]
    sl = s.slip[a:w.stop]
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(sl))):
        return False, "invalid samples in the last part"
    k = np.ones(n_avg) / n_avg
    fm, sm = np.convolve(f, k, mode="valid"), np.convolve(sl, k, mode="valid")
    ds, df = float(np.ptp(sm)), float(np.ptp(fm)) / s.wheel_load_n
    if ds <= HOLD_SLIP_BAND and df <= HOLD_FORCE_BAND:
        return True, (f"steady hold over the last {HOLD_S} s (slip within {ds:.4f}, force within "
                      f"{100 * df:.2f} % of W)")
    return False, (f"not settled over the last {HOLD_S} s (slip moved {ds:.4f} > {HOLD_SLIP_BAND} or force "
                   f"{100 * df:.2f} % of W > {100 * HOLD_FORCE_BAND:g} %)")


def completeness(s: Series, w: TestWindow, locked: bool, peak_passed: bool) -> tuple[str, str]:
    """("complete" | "incomplete", why). A test ended by the controller (stop transition), by the
    brake's release or by the wheel leaving is complete; one whose data end inside it, or that a
    FAULT / EMERGENCY_STOP aborted, is complete only when it reached a terminal condition first: the
    wheel locked (sliding), the data passed the tire's peak, or (data end only) a steady hold."""
    aborted = ABORT_STATES.get(w.end_state) if w.end_state is not None else None
    if w.reason != END_OF_DATA and aborted is None:
        return "complete", f"ended: {w.reason}"
    how = f"aborted by {aborted} ({w.reason})" if aborted else "the data end inside the test"
    if locked:
        return "complete", f"{how}, after the wheel locked"
    if peak_passed:
        return "complete", f"{how}, after the data passed the tire's peak"
    if aborted is None:
        steady, why = steady_end(s, w)
        if steady:
            return "complete", f"{how}, in a {why}"
        return "incomplete", f"{how} before lock-up, the peak or a steady hold ({why})"
    return "incomplete", f"{how} before lock-up or the peak"


def _headline(fits: dict[str, M.FitResult], slip: FloatArray, y: FloatArray, w_over_n: float) -> dict[str, Any]:
    """The headline peak: the best identified fit whose peak the data pass (fit.models)."""
    best, why = M.best_identified(fits, slip, y)
    if best is None:
        return {"source": None, "model": None, "mu_tire": None, "mu_tire_ci95": None, "slip": None,
                "slip_ci95": None, "efficiency": None, "efficiency_ci95": None,
                "reason": ("no identified fit whose peak the data pass: " + "; ".join(f"{m}: {v}" for m, v in why.items()))
                if fits else "no fit"}
    f = fits[best]
    pk, spk = f.peak()
    ci = f.peak_ci95()
    n_over_w = 1.0 / w_over_n
    return {"source": "fit", "model": best, "mu_tire": pk, "mu_tire_ci95": list(ci[0]) if ci else None,
            "slip": spk, "slip_ci95": list(ci[1]) if ci else None, "efficiency": pk * n_over_w,
            "efficiency_ci95": [ci[0][0] * n_over_w, ci[0][1] * n_over_w] if ci else None,
            "reason": f"peak of the best identified fit ({best}, lowest AIC among the identified fits whose "
                      "peak the data pass); 95 % CI by the delta method"}


def _efficiency_for_verdict(head: dict[str, Any], mu_w: FloatArray, dt: float) -> dict[str, Any]:
    """The braking efficiency a verdict judges: the fitted peak when the data passed the tire's
    peak (the tire limited the brake force), else the sustained maximum (the brake, or the test,
    did not reach the tire's limit: what the wheel delivered is the measured efficiency)."""
    if head["efficiency"] is not None:
        return {"value": head["efficiency"], "source": f"fitted peak ({head['model']})"}
    sus = sustained_maximum(mu_w, dt)
    if sus is None:
        return {"value": None, "source": None, "reason": "no valid points"}
    return {"value": sus, "source": f"sustained maximum ({SUSTAIN_S * 1e3:g} ms mean; the tire's peak was not reached)"}


def climb_out(head: dict[str, Any], mu_tire_sustained: float | None, cell: CellConfig | None,
              beta_rad: float) -> dict[str, Any]:
    """Paper Eq. 23-24: without a retainer on the non-tested wheel the vehicle moves backwards (the
    wheel climbs out of the rollers) when mu_p >= sin(beta). mu_p is the fitted peak when identified,
    else the sustained maximum of mu_tire is a lower bound (it decides only when it reaches sin(beta))."""
    sin_b = cell.sin_beta if cell is not None else math.sin(beta_rad)
    out: dict[str, Any] = {"sin_beta": sin_b, "beta_rad": cell.beta_rad if cell is not None else beta_rad,
                           "rule": "mu_p >= sin(beta): retainer required (Muthoriq et al. 2023, Eq. 23-24)"}
    if head["mu_tire"] is not None:
        mu_p, src = float(head["mu_tire"]), f"fitted peak ({head['model']})"
        required: bool | None = mu_p >= sin_b
    elif mu_tire_sustained is not None and mu_tire_sustained >= sin_b:
        mu_p, src, required = mu_tire_sustained, "sustained maximum of mu_tire (a lower bound of mu_p)", True
    else:
        mu_p = mu_tire_sustained if mu_tire_sustained is not None else math.nan
        src, required = "sustained maximum of mu_tire (a lower bound of mu_p; the peak was not reached)", None
    out.update({"mu_p": _nan_to_none(mu_p), "mu_p_source": src, "retainer_required": required})
    if required:
        out["note"] = (f"mu_p {mu_p:.3f} >= sin(beta) {sin_b:.4f}: without a retainer on the non-tested wheel the "
                       "vehicle moves backwards out of the rollers during this test; the brake reading is valid only "
                       "if a retainer held it")
    elif required is None:
        out["note"] = f"not determined: the peak was not reached and the measured mu_tire stays below sin(beta) {sin_b:.4f}"
    return out


def _test(run: StationRun, w: TestWindow, o: FitOptions, cfg: EstimatorConfig) -> dict[str, Any]:
    s = run.series
    pts = extract_points(s, w)
    key = w.key or w.test_id
    run.points[key] = pts
    W, N = s.wheel_load_n, s.normal_force_n
    dt = _sample_period_s(s)
    corrected_ok = bool(np.any(np.isfinite(pts.mu_corrected)))
    fits_c, err_c = _fit_set(pts.slip, pts.mu_tire, N, o) if corrected_ok else ({}, {"all": "no Jc"})
    fits_u, err_u = _fit_set(pts.slip, pts.mu_tire_uncorrected, N, o)
    run.fits[key] = fits_c
    run.fits_uncorrected[key] = fits_u
    ref_mu_tire = pts.mu_tire if corrected_ok else pts.mu_tire_uncorrected
    mu_sliding, sliding_source = sliding_friction(pts.slip, ref_mu_tire, dt)
    head_c = _headline(fits_c, pts.slip, pts.mu_tire, W / N)
    head_u = _headline(fits_u, pts.slip, pts.mu_tire_uncorrected, W / N)
    head = head_c if corrected_ok else head_u
    status, status_reason = completeness(s, w, mu_sliding is not None, head["source"] is not None)
    k_u, k_c = _peak_index(pts.mu), _peak_index(pts.mu_corrected)
    k_t = _peak_index(ref_mu_tire)
    raw = {
        "mu": _nan_to_none(float(pts.mu[k_u])) if k_u is not None else None,
        "mu_corrected": _nan_to_none(float(pts.mu_corrected[k_c])) if k_c is not None else None,
        "mu_tire": _nan_to_none(float(ref_mu_tire[k_t])) if k_t is not None else None,
        "slip_at_max": _nan_to_none(float(pts.slip[k_t])) if k_t is not None else None,
        "note": "the largest single sample (secondary value): biased upward by the noise, and its slip is that of "
                "the noisiest point; the headline peak is the fitted one",
    }
    sus_mu_tire = sustained_maximum(ref_mu_tire, dt)
    sustained = {"mu": sustained_maximum(pts.mu, dt), "mu_corrected": sustained_maximum(pts.mu_corrected, dt),
                 "mu_tire": sus_mu_tire, "window_s": SUSTAIN_S}
    t: dict[str, Any] = {
        "key": key, "id": w.test_id, "bag": run.bag, "station": run.namespace, "side": run.side,
        "window": {"start_s": float(s.t_s[w.start]), "stop_s": float(s.t_s[w.stop - 1]), "source": w.source,
                   "end_reason": w.reason, "end_state": w.end_state},
        "mode": w.mode or None,
        "status": status, "status_reason": status_reason,
        "wheel_load_n": W, "normal_force_n": N,
        "cell": {"source": run.cell.source if run.cell else None, "notes": run.cell_notes,
                 **(run.cell.cell.as_dict() if run.cell else {})},
        "vehicle_id": None, "tire_id": None, "tire_identity": run.tire_identity,  # the test's: process_station
        "normalisation": {"mu": "Fx/W braking efficiency (tester verdicts)",
                          "mu_tire": "Fx/N tire-surface friction, N = W/cos(beta/2) (tire models)"},
        "n_points": len(pts),
        # headline values: the best identified fit's peak (null with peak.reason when there is none)
        "peak_mu": head_u["efficiency"],
        "peak_mu_corrected": head_c["efficiency"],
        "slip_at_peak": head["slip"],
        "mu_tire_peak": head["mu_tire"],
        "peak": head, "peak_uncorrected": head_u,
        "raw_maximum": raw, "sustained_maximum": sustained,
        "efficiency": {"corrected": _efficiency_for_verdict(head_c, pts.mu_corrected, dt) if corrected_ok else
                       {"value": None, "source": None, "reason": "no calibration: Jc unknown, no corrected value"},
                       "uncorrected": _efficiency_for_verdict(head_u, pts.mu, dt)},
        "climb_out": climb_out(head, sus_mu_tire, run.cell.cell if run.cell else None, cfg.beta_rad),
        "mu_tire_sliding": mu_sliding, "mu_tire_sliding_source": sliding_source,
        "corrected": corrected_ok,
        # motor on/off commands of the bag used as known filter inputs (null: none in the bag, so a
        # motor switch inside the data is smoothed over; also null with --use-bag-estimate)
        "motor_commands": run.motor_commands,
        "calibration": calibration_dict(run.calibration, run.calibration_source, run.calibration_kind,
                                        run.calibration_bag),
        "drive": {"inertia_kg_m2": _nan_to_none(run.calibration.drive_inertia_kg_m2) if run.calibration else None,
                  "note": run.drive_note},
        **fits_block(fits_c, err_c, pts.slip, pts.mu_tire),
        "uncorrected": fits_block(fits_u, err_u, pts.slip, pts.mu_tire_uncorrected),
    }
    if run.truth is not None:
        t["truth"] = truth_block(run, w, pts, fits_c, fits_u, head)
    return t


def truth_block(run: StationRun, w: TestWindow, pts: MuSlipPoints, fits_c: dict[str, M.FitResult],
                fits_u: dict[str, M.FitResult], head: dict[str, Any]) -> dict[str, Any]:
    """Errors against sim/truth; fitted curves against the true curve only when the bag records it."""
    assert run.truth is not None
    s = run.series
    sl = slice(w.start, w.stop)
    W, N = s.wheel_load_n, s.normal_force_n
    fx = run.truth["friction_force"][sl]
    ok = ((s.status[sl] & ~np.uint32(STATUS_NOT_CALIBRATED)) == 0) | np.isfinite(s.brake_force_n[sl])
    true_eff = fx / W
    slip_t = run.truth["slip"][sl]
    k = int(np.nanargmax(true_eff)) if np.any(np.isfinite(true_eff)) else 0
    out: dict[str, Any] = {
        "true_curve_source": run.true_curve_source,
        "mu": _err_stats(np.where(ok, s.mu[sl], np.nan), true_eff),
        "mu_corrected": _err_stats(np.where(ok, s.mu_corrected[sl], np.nan), true_eff),
        "mu_tire": _err_stats(np.where(ok, s.mu_tire[sl], np.nan), fx / N),
        "slip": _err_stats(np.where(ok, s.slip[sl], np.nan), slip_t),
        "true_peak_mu": float(true_eff[k]), "true_slip_at_peak": float(slip_t[k]),
        "peak_mu_error": (float(np.nanmax(pts.mu)) - float(true_eff[k])) if len(pts) else None,
        "peak_mu_corrected_error": (float(np.nanmax(pts.mu_corrected)) - float(true_eff[k]))
        if len(pts) and np.any(np.isfinite(pts.mu_corrected)) else None,
    }
    if run.true_tire is None:
        out["fits"] = {}
        out["fits_uncorrected"] = {}
        out["true_curve_note"] = ("no comparison with a true tire curve: the bag records no plant tire model "
                                  "(only sim/truth's forces are compared)")
        return out
    tpk, tspk = true_peak(run.true_tire, N)
    consist = fx / N - mu(slip_t, run.true_tire, N)
    out["params_consistency_rms"] = _nan_to_none(float(np.sqrt(np.nanmean(consist**2))))
    out["true_curve_peak_mu_tire"] = tpk
    out["true_curve_slip_at_peak"] = tspk
    raw_k = _peak_index(pts.mu_tire if np.any(np.isfinite(pts.mu_tire)) else pts.mu_tire_uncorrected)
    out["headline"] = {
        "peak_rel_error": head["mu_tire"] / tpk - 1.0 if head["mu_tire"] is not None else None,
        "slip_at_peak_rel_error": head["slip"] / tspk - 1.0 if head["slip"] is not None else None,
        "raw_slip_at_max_rel_error": float(pts.slip[raw_k]) / tspk - 1.0 if raw_k is not None else None,
    }
    out["fits"] = {m: curve_errors(f, run.true_tire, N) for m, f in fits_c.items()}
    out["fits_uncorrected"] = {m: curve_errors(f, run.true_tire, N) for m, f in fits_u.items()}
    return out


@dataclass
class BagRuns:
    """The stations of one bag and where its cell configuration and true tire came from."""

    runs: list[StationRun]
    cell: CellSource
    cell_notes: list[str]
    true_tire: TrueTire
    custom_data: dict[str, str]


def process_bag_full(path: str | Path, o: FitOptions) -> BagRuns:
    """Every station of a bag; each with its own recorded cell configuration and plant when the bag
    records them per station (``KEY[NAMESPACE]``, rbt_common.stations: an axle's two stations),
    else the bag's. ``BagRuns.cell`` / ``true_tire`` are the first station's."""
    bagd = read_bag(path)
    runs: list[StationRun] = []
    first: tuple[CellSource, list[str], TrueTire] | None = None
    for st in bagd.stations.values():
        custom = station_metadata(bagd.custom_data, st.namespace)
        cell, notes = resolve_cell(custom, o.cell, f"{path} {st.namespace}" if len(bagd.stations) > 1 else str(path))
        true = true_tire_from_metadata(custom)
        station_bag = replace(bagd, custom_data=custom)
        runs.append(process_station(station_bag, st, estimator_config(cell), o, cell, true, notes))
        if first is None:
            first = (cell, notes, true)
    assert first is not None  # read_bag refuses a bag without a station
    return BagRuns(runs, first[0], first[1], first[2], dict(bagd.custom_data))


def process_bag(path: str | Path, o: FitOptions) -> list[StationRun]:
    return process_bag_full(path, o).runs


@dataclass(frozen=True)
class TestRef:
    """Points of one test for a combined fit, with what decides whether tests may be combined."""

    key: str
    test_id: str
    side: str
    wheel_load_n: float
    normal_force_n: float
    points: MuSlipPoints
    has_truth: bool
    true_tire: TireModelParams | None = None
    true_curve_source: str = ""
    bag: str = ""
    station: str = ""
    cell: CellConfig | None = None
    #: the test's known tire identity (fit.sources.tire_identity; None: unknown, never combined)
    tire_identity: str | None = None
    #: the vehicle the test belongs to (None: unknown)
    vehicle_id: str | None = None
    complete: bool = True


#: why a test of an unknown tire is never combined
UNKNOWN_TIRE = ("tire unknown (no tire_id in the test's start_test request, no metadata rbt.tire_id, no recorded "
                "plant tire): never combined with another test")


def group_basis(r: TestRef) -> tuple[Any, ...] | None:
    """Tests with equal bases may be combined: same cell configuration (wheel load included), same
    side, same vehicle (None = unknown is a value of its own) and the same **known** tire identity.
    None: the tire is unknown, the test is never combined (it could be any tire)."""
    if r.tire_identity is None:
        return None
    cell = tuple(sorted(r.cell.as_dict().items())) if r.cell is not None else None
    return ("tire", cell, r.side, r.vehicle_id, r.tire_identity)


def combine_groups(refs: list[TestRef]) -> tuple[list[list[TestRef]], list[dict[str, str]]]:
    """Groups of >= 2 complete tests with the same :func:`group_basis`, and every test not combined
    with the reason."""
    groups: dict[tuple[Any, ...], list[TestRef]] = {}
    alone: list[dict[str, str]] = []
    for r in refs:
        if not r.complete:
            alone.append({"test": r.key, "reason": "incomplete test: not combined"})
            continue
        basis = group_basis(r)
        if basis is None:
            alone.append({"test": r.key, "reason": UNKNOWN_TIRE})
            continue
        groups.setdefault(basis, []).append(r)
    out = []
    for g in groups.values():
        if len(g) >= 2:
            out.append(g)
            continue
        alone.append({"test": g[0].key, "reason": "no other complete test of the same cell, vehicle and known tire"})
    return out, alone


def combined_fit(group: list[TestRef], o: FitOptions, index: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """A fit on the points of several tests of one tire and cell (e.g. a session's 100 %, 25 % and 2.5 % cases)."""
    cat = np.concatenate
    slip = cat([g.points.slip for g in group])
    yc = cat([g.points.mu_tire for g in group])
    yu = cat([g.points.mu_tire_uncorrected for g in group])
    N = group[0].normal_force_n
    W = group[0].wheel_load_n
    corrected_ok = bool(np.all([np.any(np.isfinite(g.points.mu_tire)) for g in group]))
    fits_c, err_c = _fit_set(slip, yc, N, o) if corrected_ok else ({}, {"all": "a test of the group has no Jc"})
    fits_u, err_u = _fit_set(slip, yu, N, o)
    head = _headline(fits_c, slip, yc, W / N) if corrected_ok else _headline(fits_u, slip, yu, W / N)
    out: dict[str, Any] = {"id": f"combined-{index}", "tests": [g.key for g in group], "side": group[0].side,
                           "wheel_load_n": W, "normal_force_n": N, "n_points": len(slip),
                           "basis": (f"same cell, side, vehicle ({group[0].vehicle_id or 'unknown'}) and known tire "
                                     f"({str(group[0].tire_identity)[:80]})"),
                           "vehicle_id": group[0].vehicle_id, "tire_identity": group[0].tire_identity,
                           "peak": head, "mu_tire_peak": head["mu_tire"], "slip_at_peak": head["slip"],
                           **fits_block(fits_c, err_c, slip, yc), "uncorrected": fits_block(fits_u, err_u, slip, yu)}
    tt = group[0].true_tire
    if all(g.has_truth for g in group) and tt is not None and all(g.true_tire == tt for g in group):
        tpk, tspk = true_peak(tt, N)
        out["truth"] = {"true_curve_source": "; ".join(dict.fromkeys(g.true_curve_source for g in group)),
                        "headline": {"peak_rel_error": head["mu_tire"] / tpk - 1.0 if head["mu_tire"] is not None else None,
                                     "slip_at_peak_rel_error": head["slip"] / tspk - 1.0 if head["slip"] is not None else None},
                        "fits": {m: curve_errors(f, tt, N) for m, f in fits_c.items()},
                        "fits_uncorrected": {m: curve_errors(f, tt, N) for m, f in fits_u.items()}}
    elif any(g.has_truth for g in group):
        out["truth_note"] = "no comparison with a true curve: not every test's bag records the same plant tire"
    arrays = {"true_tire": tt if "truth" in out else None, "slip": slip, "mu_tire": yc, "mu_tire_uncorrected": yu,
              "fits": fits_c, "fits_uncorrected": fits_u}
    return out, arrays
