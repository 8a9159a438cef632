# ruff: noqa: N812, PLR0917, E501
# (models as M: maths-style alias; builders take explicit arguments; HTML/.tir template lines)
"""One bag -> tests, mu-slip points, fits and truth errors; groups of tests -> combined fits.

Results are plain JSON-able dictionaries (they cross process boundaries in the batch) plus the
point arrays for the CSV and the plots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rbt_common.tire import TireModelParams, mu

from rbt_estimator.core.config import EstimatorConfig, load_config
from rbt_estimator.core.estimator import inertia_samples, reestimate, run_batch
from rbt_estimator.core.inertia import calibrate
from rbt_estimator.core.store import load_calibration
from rbt_estimator.core.types import STATUS_NOT_CALIBRATED, CalibrationRecord, EstimateBlock
from rbt_estimator.fit import models as M
from rbt_estimator.fit.bagio import BagData, StationData, last_valid_calibration, read_bag
from rbt_estimator.fit.errors import BagContentError
from rbt_estimator.fit.points import (
    DetectionConfig,
    MuSlipPoints,
    Series,
    TestWindow,
    detect_windows,
    extract_points,
    windows_from_states,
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
#: groups of tests are combined when their loads agree to this fraction
COMBINE_LOAD_TOLERANCE = 0.01


@dataclass(frozen=True)
class FitOptions:
    params_file: Path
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
    tests: list[dict[str, Any]] = field(default_factory=list)
    points: dict[str, MuSlipPoints] = field(default_factory=dict)
    fits: dict[str, dict[str, M.FitResult]] = field(default_factory=dict)
    fits_uncorrected: dict[str, dict[str, M.FitResult]] = field(default_factory=dict)
    windows: list[TestWindow] = field(default_factory=list)
    #: motor/command messages used as filter events (None: the bag has no motor/command topic)
    motor_commands: int | None = None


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


def fit_to_dict(f: M.FitResult, report_points: int = M.REPORT_CURVE_POINTS) -> dict[str, Any]:
    """A fit in the report's shape: params, rms, curve, plus CIs, AIC/BIC and the peak."""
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
    return {
        "params": params, "fitted_variables": f.variables,
        "ci95": {k: [lo, hi] for k, (lo, hi) in f.ci95.items()},
        "rms": f.rms, "rms_weighted": f.rms_weighted, "aic": f.aic, "bic": f.bic, "n_points": f.n_points,
        "n_parameters": f.n_parameters, "converged": f.success, "normal_force_n": f.normal_force_n,
        "peak_mu_tire": pk, "slip_at_peak": spk,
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


def fits_block(fits: dict[str, M.FitResult], errors: dict[str, str], slip: FloatArray) -> dict[str, Any]:
    best = M.best_model(fits)
    return {"fits": {m: fit_to_dict(f) for m, f in fits.items()}, "best_fit": best, "fit_errors": errors,
            "slip_range": [_nan_to_none(float(np.min(slip))) if len(slip) else None,
                           _nan_to_none(float(np.max(slip))) if len(slip) else None]}


def curve_errors(f: M.FitResult, true_tire: TireModelParams, n_force: float) -> dict[str, float]:
    """A fitted curve against the true one over slip 0..1 (peak and slip at the peak relative)."""
    def true(x: FloatArray) -> FloatArray:
        return mu(x, true_tire, n_force)

    s = np.linspace(0.0, 1.0, round(1.0 / M.CURVE_SLIP_STEP) + 1)
    yt = true(s)
    kt = int(np.argmax(yt))
    pk, spk = f.peak()
    return {"rms_vs_true_curve": M.curve_rms(f.mu, true), "peak_mu_tire": pk, "true_peak_mu_tire": float(yt[kt]),
            "peak_rel_error": pk / float(yt[kt]) - 1.0, "slip_at_peak": spk, "true_slip_at_peak": float(s[kt]),
            "slip_at_peak_rel_error": spk / float(s[kt]) - 1.0}


def _err_stats(est: FloatArray, ref: FloatArray) -> dict[str, float | None]:
    d = est - ref
    d = d[np.isfinite(d)]
    if not len(d):
        return {"rms": None, "max_abs": None, "bias": None}
    return {"rms": float(np.sqrt(np.mean(d**2))), "max_abs": float(np.max(np.abs(d))), "bias": float(np.mean(d))}


def true_tire_from(params_file: Path) -> TireModelParams:
    from rbt_sim_plant.core.params import load_params

    return load_params(params_file).tire.curve


#: custom-metadata keys that may hold the plant parameters of a bag, in order of preference:
#: simulate's resolved parameters, then the recorder's --tester-config text (a session on the
#: simulator records the plant's own parameter file there)
BAG_PARAMS_KEYS = (("rbt.params_yaml", "simulate's resolved parameters"),
                   ("tester_configuration", "the recorder's --tester-config text"))


def true_tire_for(custom_data: dict[str, str], params_file: Path) -> tuple[TireModelParams, str]:
    """The tire the bag was simulated with, and where it came from: the bag's own metadata when
    it holds parameters with a ``tire`` section (BAG_PARAMS_KEYS), else ``params_file``."""
    import yaml
    from rbt_sim_plant.core.errors import PlantError
    from rbt_sim_plant.core.params import params_from_dict, ros_parameters_section

    problems: list[str] = []
    for key, what in BAG_PARAMS_KEYS:
        text = custom_data.get(key)
        if not text:
            continue
        try:
            section = ros_parameters_section(yaml.safe_load(text), f"bag metadata {key}")
            if "tire" not in section:
                problems.append(f"{key} has no tire section")
                continue
            mine = {k: v for k, v in section.items()
                    if k in ("tester", "vehicle", "motor", "tire", "sensors", "integrator")}
            curve = params_from_dict(mine).tire.curve
        except (PlantError, yaml.YAMLError, ValueError, TypeError) as exc:
            problems.append(f"{key} unreadable ({type(exc).__name__}: {exc})")
            continue
        return curve, f"bag metadata {key} ({what}; tire.{type(curve).__name__})"
    curve = true_tire_from(params_file)
    why = "; ".join(problems) if problems else "the bag's metadata holds no plant parameters"
    return curve, f"params file {params_file} (tire.{type(curve).__name__}); {why}"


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


def process_station(bagd: BagData, st: StationData, cfg: EstimatorConfig, o: FitOptions) -> StationRun:
    bag_name = bagd.path.name.rstrip("/") or str(bagd.path)
    calib: CalibrationRecord | None = None
    source, kind, cal_bag = "", CAL_NONE, None
    spin: dict[str, FloatArray] | None = None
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
                own = calibrate(inertia_samples(causal, cfg), cfg, 0, str(bagd.path))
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
        blocks = reestimate(cfg, causal, jc, zero_phase=not o.causal)
        series = _series_from_blocks(blocks, cfg)
        if own is not None and own.valid:
            spin = _spinup(blocks, cfg, own, series)
    truth = _truth_on(series, st)
    true_tire, true_src = true_tire_for(bagd.custom_data, o.params_file) if truth is not None else (None, "")
    run = StationRun(bag_name, st.namespace, st.side, series, calib, source, kind, cal_bag, spin, truth, true_tire,
                     true_src)
    prefix = bag_name if st.namespace in ("", "/rbt") else f"{bag_name}{st.namespace.replace('/', '_')}"
    windows = windows_from_states(series, st.states, prefix) if st.states else []
    if not windows:
        windows = detect_windows(series, prefix, cfg.load_cell_sigma_n * cfg.lever_arm_m / cfg.roller_radius_m,
                                 o.detection)
    run.windows = windows
    run.motor_commands = None if o.use_bag_estimate else st.motor_commands
    for w in windows:
        run.tests.append(_test(run, w, o, cfg))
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


def _test(run: StationRun, w: TestWindow, o: FitOptions, cfg: EstimatorConfig) -> dict[str, Any]:
    s = run.series
    pts = extract_points(s, w)
    run.points[w.test_id] = pts
    W, N = s.wheel_load_n, s.normal_force_n
    corrected_ok = bool(np.any(np.isfinite(pts.mu_corrected)))
    k_u = _peak_index(pts.mu)
    k_c = _peak_index(pts.mu_corrected)
    k_peak = k_c if k_c is not None else k_u
    fits_c, err_c = _fit_set(pts.slip, pts.mu_tire, N, o) if corrected_ok else ({}, {"all": "no Jc"})
    fits_u, err_u = _fit_set(pts.slip, pts.mu_tire_uncorrected, N, o)
    run.fits[w.test_id] = fits_c
    run.fits_uncorrected[w.test_id] = fits_u
    ref_mu_tire = pts.mu_tire if corrected_ok else pts.mu_tire_uncorrected
    mu_sliding, sliding_source = sliding_friction(pts.slip, ref_mu_tire, _sample_period_s(s))
    t: dict[str, Any] = {
        "id": w.test_id, "bag": run.bag, "station": run.namespace, "side": run.side,
        "window": {"start_s": float(s.t_s[w.start]), "stop_s": float(s.t_s[w.stop - 1]), "source": w.source,
                   "end_reason": w.reason},
        "wheel_load_n": W, "normal_force_n": N,
        "normalisation": {"mu": "Fx/W braking efficiency (tester verdicts)",
                          "mu_tire": "Fx/N tire-surface friction, N = W/cos(beta/2) (tire models)"},
        "n_points": len(pts),
        "peak_mu": _nan_to_none(float(pts.mu[k_u])) if k_u is not None else None,
        "peak_mu_corrected": _nan_to_none(float(pts.mu_corrected[k_c])) if k_c is not None else None,
        "slip_at_peak": _nan_to_none(float(pts.slip[k_peak])) if k_peak is not None else None,
        "mu_tire_peak": _nan_to_none(float(np.nanmax(ref_mu_tire))) if len(pts) else None,
        "mu_tire_sliding": mu_sliding, "mu_tire_sliding_source": sliding_source,
        "corrected": corrected_ok,
        # motor on/off commands of the bag used as known filter inputs (null: none in the bag, so a
        # motor switch inside the data is smoothed over; also null with --use-bag-estimate)
        "motor_commands": run.motor_commands,
        "calibration": calibration_dict(run.calibration, run.calibration_source, run.calibration_kind,
                                        run.calibration_bag),
        **fits_block(fits_c, err_c, pts.slip),
        "uncorrected": fits_block(fits_u, err_u, pts.slip),
    }
    if run.truth is not None and run.true_tire is not None:
        t["truth"] = truth_block(run, w, pts, fits_c, fits_u, o)
    return t


def truth_block(run: StationRun, w: TestWindow, pts: MuSlipPoints, fits_c: dict[str, M.FitResult],
                fits_u: dict[str, M.FitResult], o: FitOptions) -> dict[str, Any]:
    assert run.truth is not None and run.true_tire is not None
    s = run.series
    sl = slice(w.start, w.stop)
    W, N = s.wheel_load_n, s.normal_force_n
    fx = run.truth["friction_force"][sl]
    ok = ((s.status[sl] & ~np.uint32(STATUS_NOT_CALIBRATED)) == 0) | np.isfinite(s.brake_force_n[sl])
    true_eff = fx / W
    slip_t = run.truth["slip"][sl]
    consist = fx / N - mu(slip_t, run.true_tire, N)
    k = int(np.nanargmax(true_eff)) if np.any(np.isfinite(true_eff)) else 0
    return {
        "true_curve_source": run.true_curve_source,
        "params_consistency_rms": _nan_to_none(float(np.sqrt(np.nanmean(consist**2)))),
        "mu": _err_stats(np.where(ok, s.mu[sl], np.nan), true_eff),
        "mu_corrected": _err_stats(np.where(ok, s.mu_corrected[sl], np.nan), true_eff),
        "mu_tire": _err_stats(np.where(ok, s.mu_tire[sl], np.nan), fx / N),
        "slip": _err_stats(np.where(ok, s.slip[sl], np.nan), slip_t),
        "true_peak_mu": float(true_eff[k]), "true_slip_at_peak": float(slip_t[k]),
        "peak_mu_error": (float(np.nanmax(pts.mu)) - float(true_eff[k])) if len(pts) else None,
        "peak_mu_corrected_error": (float(np.nanmax(pts.mu_corrected)) - float(true_eff[k]))
        if len(pts) and np.any(np.isfinite(pts.mu_corrected)) else None,
        "fits": {m: curve_errors(f, run.true_tire, N) for m, f in fits_c.items()},
        "fits_uncorrected": {m: curve_errors(f, run.true_tire, N) for m, f in fits_u.items()},
    }


def process_bag(path: str | Path, o: FitOptions) -> list[StationRun]:
    cfg = load_config(o.params_file)
    bagd = read_bag(path)
    runs = [process_station(bagd, st, cfg, o) for st in bagd.stations.values()]
    return runs


@dataclass(frozen=True)
class TestRef:
    """Points of one test for a combined fit."""

    test_id: str
    side: str
    wheel_load_n: float
    normal_force_n: float
    points: MuSlipPoints
    has_truth: bool
    true_tire: TireModelParams | None = None
    true_curve_source: str = ""


def combine_groups(refs: list[TestRef]) -> list[list[TestRef]]:
    """Tests of one station side with the same load (to 1 %) form a group (>= 2 tests)."""
    groups: list[list[TestRef]] = []
    for r in refs:
        for g in groups:
            if g[0].side == r.side and abs(g[0].wheel_load_n - r.wheel_load_n) <= COMBINE_LOAD_TOLERANCE * r.wheel_load_n:
                g.append(r)
                break
        else:
            groups.append([r])
    return [g for g in groups if len(g) >= 2]


def combined_fit(group: list[TestRef], o: FitOptions, index: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """A fit on the points of several tests (e.g. a session's 100 %, 25 % and 2.5 % cases)."""
    cat = np.concatenate
    slip = cat([g.points.slip for g in group])
    yc = cat([g.points.mu_tire for g in group])
    yu = cat([g.points.mu_tire_uncorrected for g in group])
    N = group[0].normal_force_n
    corrected_ok = bool(np.any(np.isfinite(yc)))
    fits_c, err_c = _fit_set(slip, yc, N, o) if corrected_ok else ({}, {"all": "no Jc"})
    fits_u, err_u = _fit_set(slip, yu, N, o)
    out: dict[str, Any] = {"id": f"combined-{index}", "tests": [g.test_id for g in group], "side": group[0].side,
                           "wheel_load_n": group[0].wheel_load_n, "normal_force_n": N, "n_points": len(slip),
                           **fits_block(fits_c, err_c, slip), "uncorrected": fits_block(fits_u, err_u, slip)}
    tt = group[0].true_tire
    if all(g.has_truth for g in group) and tt is not None and all(g.true_tire == tt for g in group):
        out["truth"] = {"true_curve_source": "; ".join(dict.fromkeys(g.true_curve_source for g in group)),
                        "fits": {m: curve_errors(f, tt, N) for m, f in fits_c.items()},
                        "fits_uncorrected": {m: curve_errors(f, tt, N) for m, f in fits_u.items()}}
    elif all(g.has_truth for g in group):
        out["truth_note"] = "no truth comparison: the tests' bags were simulated with different tires"
    arrays = {"true_tire": tt if "truth" in out else None, "slip": slip, "mu_tire": yc, "mu_tire_uncorrected": yu, "fits": fits_c, "fits_uncorrected": fits_u}
    return out, arrays
