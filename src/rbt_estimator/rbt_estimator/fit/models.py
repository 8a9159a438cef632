"""Tire models fitted to mu-slip points, with the simulator's curve functions.

Every model evaluates ``rbt_common.tire.mu(slip, params, N)`` with a parameter dataclass
of that module (house style: one implementation of each curve, shared by simulator and fitter).
The fit is on the tire-surface friction coefficient ``mu_tire = Fx / N`` (docs/model.md E9).

Fitted variables (dimensionless, so the fit does not depend on the load; ``N`` the normal force):

* ``julien``: ``mu_peak``, ``sliding_ratio = mu_s / mu_p`` (in (0, 1], keeps mu_s <= mu_p),
  ``k_over_n = K / N`` (K = k_t l_t lambda, Eq. 29) and ``lt_over_lambda = l_t / lambda``.
  The curve depends on k_t, l_t and lambda only through K and l_t / lambda (Eqs. 28-36), so
  those two are what the data identify; the dataclass is built with ``l_t`` fixed to a reference
  contact length (default Table 1's 0.282 m): lambda = l_t / ratio, k_t = K / (l_t lambda).
* ``magic_formula``: PAC2002 ``PCX1`` (C), ``PDX1`` (D / Fz), ``PEX1`` (E), ``PKX1`` (Kx / Fz),
  with ``FNOMIN = N`` (so dfz = 0 and the load-dependence coefficients are zero).
* ``burckhardt``: ``c1``, ``c2``, ``c3``.
* ``brush``: ``ck_over_n = C_k / N`` and ``mu``.

Fitting: ``scipy.optimize.least_squares`` (trust-region reflective, box bounds, ``x_scale``
from the bound widths, robust ``soft_l1`` loss with ``f_scale`` in mu units), a few data-driven
starting points, the best kept. Points are weighted so that every slip bin counts the same
(a slip hold gives thousands of samples at one slip, the sweep past the peak a few dozen).
Confidence intervals: 95 % Student-t with the sandwich covariance
``(J^T J)^-1 J^T diag(w r^2) J (J^T J)^-1 n/(n-k)`` at the solution (valid for weights that are not
inverse variances); the samples are serially correlated (1 kHz, filtered), so these intervals are a lower
bound of the true uncertainty (stated in the report). AIC / BIC from the weighted residual sum of
squares with the weights normalised to mean 1: ``n ln(RSS/n) + 2k`` and ``n ln(RSS/n) + k ln n``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from rbt_common.tire import (
    BrushParams,
    BurckhardtParams,
    JulienParams,
    MagicFormulaParams,
    TireModelParams,
    mu,
)
from scipy import optimize, stats

from rbt_estimator.fit.errors import FitError

FloatArray = npt.NDArray[np.float64]

#: Table 1 contact length l_t [m]: the reference length used to split K into k_t and lambda.
REFERENCE_CONTACT_LENGTH_M = 0.282
#: slip grid of the reported curves and of the peak search (1e-4 resolution: 0.1 % of 9.1 % slip)
CURVE_SLIP_STEP = 1e-4
#: number of (s, mu) pairs stored per curve in the report (decimated from the fine grid)
REPORT_CURVE_POINTS = 201
#: robust-loss scale in mu units: ~3x the per-sample noise of the corrected mu (5 N load-cell
#: sigma -> 0.0025 in mu, filtered further): residuals beyond this are down-weighted.
DEFAULT_F_SCALE = 0.01
#: slip-bin edges for the balancing weights: uniform in sqrt(slip) (fine where the curve is steep)
N_WEIGHT_BINS = 60
MIN_POINTS = 8
MODEL_NAMES = ("julien", "magic_formula", "burckhardt", "brush")


@dataclass(frozen=True)
class MuSlipData:
    """Points to fit: slip [-], mu_tire [-] and per-point weights (mean 1)."""

    slip: FloatArray
    mu: FloatArray
    weight: FloatArray

    def __len__(self) -> int:
        return len(self.slip)


def balanced_weights(slip: FloatArray, n_bins: int = N_WEIGHT_BINS, slip_max: float = 1.05) -> FloatArray:
    """Weights giving every occupied slip bin the same total weight; normalised to mean 1."""
    s = np.clip(np.asarray(slip, dtype=np.float64), 0.0, slip_max)
    idx = np.minimum((np.sqrt(s / slip_max) * n_bins).astype(np.int64), n_bins - 1)
    counts = np.bincount(idx, minlength=n_bins).astype(np.float64)
    w = 1.0 / counts[idx]
    return np.asarray(w * (len(w) / np.sum(w)), dtype=np.float64)


def make_data(slip: npt.ArrayLike, mu_tire: npt.ArrayLike, balance: bool = True) -> MuSlipData:
    """Finite points only; slip clipped to [0, 1] (the curves are flat beyond full sliding)."""
    s = np.asarray(slip, dtype=np.float64)
    m = np.asarray(mu_tire, dtype=np.float64)
    if s.shape != m.shape:
        raise FitError(f"slip ({s.shape}) and mu ({m.shape}) differ in shape")
    ok = np.isfinite(s) & np.isfinite(m)
    s = np.clip(s[ok], 0.0, 1.0)
    m = m[ok]
    w = balanced_weights(s) if balance and len(s) else np.ones(len(s))
    return MuSlipData(s, m, w)


# ------------------------------------------------------------------------------ model specs
@dataclass(frozen=True)
class ModelSpec:
    """A fitted model: variable names, bounds, parameter builder and starting points."""

    name: str
    variables: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    build: Callable[[FloatArray, float], TireModelParams]
    starts: Callable[[FloatArray, FloatArray], list[list[float]]]


def _julien_build(x: FloatArray, normal_force_n: float, contact_length_m: float) -> TireModelParams:
    mu_p, ratio_s, k_over_n, lt_over_lam = (float(v) for v in x)
    lam = contact_length_m / lt_over_lam
    k_n = k_over_n * normal_force_n
    return JulienParams(mu_peak=mu_p, mu_sliding=max(ratio_s, 1e-6) * mu_p,
                        tangential_stiffness_n_m2=k_n / (contact_length_m * lam),
                        contact_length_m=contact_length_m, deformed_front_length_m=lam)


def _mf_build(x: FloatArray, normal_force_n: float) -> TireModelParams:
    c, d, e, k = (float(v) for v in x)
    return MagicFormulaParams(FNOMIN=normal_force_n, PCX1=c, PDX1=d, PEX1=e, PKX1=k)


def _burckhardt_build(x: FloatArray, _n: float) -> TireModelParams:
    return BurckhardtParams(c1=float(x[0]), c2=float(x[1]), c3=float(x[2]))


def _brush_build(x: FloatArray, normal_force_n: float) -> TireModelParams:
    return BrushParams(slip_stiffness_n=float(x[0]) * normal_force_n, mu=float(x[1]))


@dataclass(frozen=True)
class _Guess:
    mu_peak: float
    slip_peak: float
    mu_slide: float
    slope: float  # initial slope d mu / d slip


def _guess(slip: FloatArray, m: FloatArray) -> _Guess:
    """Peak, slip at peak, sliding level and initial slope from binned medians."""
    order = np.argsort(slip)
    s, y = slip[order], m[order]
    edges = np.unique(np.concatenate((np.linspace(0.0, 0.2, 41), np.linspace(0.2, 1.0, 17))))
    med_s: list[float] = []
    med_y: list[float] = []
    for a, b in itertools.pairwise(edges):
        sel = (s >= a) & (s < b) if b < 1.0 else (s >= a)
        if np.count_nonzero(sel) >= 1:
            med_s.append(float(np.median(s[sel])))
            med_y.append(float(np.median(y[sel])))
    ms, my = np.asarray(med_s), np.asarray(med_y)
    k = int(np.argmax(my))
    mu_peak = float(max(my[k], 0.05))
    slip_peak = float(min(max(ms[k], 0.005), 0.5))
    hi = ms > 0.8
    mu_slide = float(np.median(my[hi])) if np.any(hi) else 0.8 * mu_peak
    mu_slide = min(max(mu_slide, 0.05 * mu_peak), mu_peak)
    lo = (s > 0.0) & (y < 0.5 * mu_peak)
    slope = float(np.sum(s[lo] * y[lo]) / np.sum(s[lo] ** 2)) if np.count_nonzero(lo) > 3 else 2.0 * mu_peak / slip_peak
    slope = min(max(slope, 2.0), 4000.0)
    return _Guess(mu_peak, slip_peak, mu_slide, slope)


def _clip_to(x: Sequence[float], lo: Sequence[float], hi: Sequence[float]) -> list[float]:
    out = []
    for v, a, b in zip(x, lo, hi, strict=True):
        span = b - a
        out.append(min(max(v, a + 1e-6 * span), b - 1e-6 * span))
    return out


def _julien_starts(s: FloatArray, m: FloatArray) -> list[list[float]]:
    g = _guess(s, m)
    ratio = g.mu_slide / g.mu_peak
    # Julien: slip at peak i_m = mu_p / k  ->  k = mu_p / i_m; initial slope K_t/N = k (1 + r/2)
    k0 = g.mu_peak / g.slip_peak
    r_from_slope = max(2.0 * (g.slope / k0 - 1.0), 0.5)
    return [[g.mu_peak, ratio, k0, r_from_slope], [g.mu_peak, ratio, k0, 9.0], [g.mu_peak, ratio, 0.6 * k0, 4.0]]


def _mf_starts(s: FloatArray, m: FloatArray) -> list[list[float]]:
    g = _guess(s, m)
    return [[1.6, g.mu_peak, 0.5, g.slope], [1.9, g.mu_peak, 0.9, g.slope], [1.4, g.mu_peak, -1.0, g.slope]]


def _burckhardt_starts(s: FloatArray, m: FloatArray) -> list[list[float]]:
    g = _guess(s, m)
    c3 = max(g.mu_peak - g.mu_slide, 0.0)
    c1 = g.mu_peak + c3 * g.slip_peak
    return [[c1, max(g.slope / c1, 0.5), c3], [1.2801, 23.99, 0.52]]


def _brush_starts(s: FloatArray, m: FloatArray) -> list[list[float]]:
    g = _guess(s, m)
    return [[g.slope, g.mu_peak], [g.slope * 0.5, g.mu_peak]]


def model_specs(contact_length_m: float = REFERENCE_CONTACT_LENGTH_M) -> dict[str, ModelSpec]:
    """The four models, in report order."""
    return {
        "julien": ModelSpec(
            "julien", ("mu_peak", "sliding_ratio", "k_over_n", "lt_over_lambda"),
            (0.05, 0.05, 1.0, 0.2), (3.0, 1.0, 2000.0, 200.0),
            lambda x, n: _julien_build(x, n, contact_length_m), _julien_starts),
        "magic_formula": ModelSpec(
            "magic_formula", ("PCX1", "PDX1", "PEX1", "PKX1"),
            (0.05, 0.05, -20.0, 1.0), (1.999, 3.0, 1.0, 5000.0), _mf_build, _mf_starts),
        "burckhardt": ModelSpec(
            "burckhardt", ("c1", "c2", "c3"), (1e-3, 0.1, 0.0), (5.0, 1000.0, 5.0), _burckhardt_build,
            _burckhardt_starts),
        "brush": ModelSpec(
            "brush", ("ck_over_n", "mu"), (1.0, 0.05), (5000.0, 3.0), _brush_build, _brush_starts),
    }


# ------------------------------------------------------------------------------------ results
@dataclass(frozen=True)
class FitResult:
    """One fitted model."""

    model: str
    variables: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    params: TireModelParams
    normal_force_n: float
    rms: float  # unweighted RMS of mu residuals over the points [-]
    rms_weighted: float  # RMS with the slip-balancing weights [-]
    aic: float
    bic: float
    n_points: int
    n_parameters: int
    success: bool
    message: str
    nfev: int
    starts: int = 0
    extra: dict[str, float] = field(default_factory=dict)
    #: the box bounds of each fitted variable (identifiability: a variable at a bound is not identified)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: covariance of the fitted variables (sandwich, see the module doc); None when it failed
    covariance: tuple[tuple[float, ...], ...] | None = None
    #: rebuilds the parameter dataclass from a vector of the fitted variables (peak CI)
    builder: Callable[[FloatArray, float], TireModelParams] | None = None

    def mu(self, slip: npt.ArrayLike) -> FloatArray:
        """The fitted mu_tire(slip) (the simulator's curve function)."""
        return mu(slip, self.params, self.normal_force_n)

    def curve(self, step: float = CURVE_SLIP_STEP) -> tuple[FloatArray, FloatArray]:
        s = np.linspace(0.0, 1.0, round(1.0 / step) + 1)
        return s, self.mu(s)

    def peak(self) -> tuple[float, float]:
        """(mu at the peak, slip at the peak) over [0, 1]: the 1e-4 grid maximum, refined between
        its neighbours (bounded Brent search), so the slip at the peak is not quantised to the grid."""
        return curve_peak(self.params, self.normal_force_n)

    @property
    def identification_issues(self) -> list[str]:
        """Why the fitted variables are not identified by the data (empty: identified).

        A variable at (within IDENT_BOUND_FRACTION of the range of) a box bound was pinned by the
        bound, not by the data; a 95 % interval wider than the bound range, or not finite, means the
        data do not constrain it; a fit that did not converge identifies nothing.
        """
        out: list[str] = []
        if not self.success:
            out.append(f"not converged ({self.message})")
        for name, v in self.variables.items():
            lo_b, hi_b = self.bounds.get(name, (-math.inf, math.inf))
            span = hi_b - lo_b
            tol = IDENT_BOUND_FRACTION * span if math.isfinite(span) else 0.0
            if math.isfinite(lo_b) and v - lo_b <= tol:
                out.append(f"{name} = {v:.6g} at its lower bound {lo_b:g}")
            elif math.isfinite(hi_b) and hi_b - v <= tol:
                out.append(f"{name} = {v:.6g} at its upper bound {hi_b:g}")
            lo, hi = self.ci95.get(name, (math.nan, math.nan))
            if not (math.isfinite(lo) and math.isfinite(hi)):
                out.append(f"{name}: no finite 95 % interval")
            elif math.isfinite(span) and hi - lo > span:
                out.append(f"{name}: 95 % interval [{lo:.4g}, {hi:.4g}] wider than the bound range "
                           f"[{lo_b:g}, {hi_b:g}]")
        return out

    @property
    def identified(self) -> bool:
        return not self.identification_issues

    def peak_ci95(self) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """95 % intervals of (peak mu, slip at the peak) by the delta method on the variables'
        covariance (central differences of :meth:`peak`; the same Student-t factor as ``ci95``).
        None without a covariance."""
        if self.covariance is None or self.builder is None:
            return None
        x = np.asarray(list(self.variables.values()), dtype=np.float64)
        cov = np.asarray(self.covariance, dtype=np.float64)
        if not np.all(np.isfinite(cov)):
            return None
        grads = np.zeros((2, len(x)))
        for i, name in enumerate(self.variables):
            lo_b, hi_b = self.bounds.get(name, (-math.inf, math.inf))
            h = PEAK_CI_REL_STEP * max(abs(x[i]), 1e-3 * (hi_b - lo_b) if math.isfinite(hi_b - lo_b) else 1e-3)
            xp, xm = x.copy(), x.copy()
            xp[i] = min(x[i] + h, hi_b)
            xm[i] = max(x[i] - h, lo_b)
            if xp[i] <= xm[i]:
                continue
            try:
                pp = curve_peak(self.builder(xp, self.normal_force_n), self.normal_force_n)
                pm = curve_peak(self.builder(xm, self.normal_force_n), self.normal_force_n)
            except ValueError:
                return None
            grads[:, i] = (np.asarray(pp) - np.asarray(pm)) / (xp[i] - xm[i])
        t = float(stats.t.ppf(0.975, max(self.n_points - self.n_parameters, 1)))
        pk, spk = self.peak()
        se = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", grads, cov, grads), 0.0, None))
        return (pk - t * float(se[0]), pk + t * float(se[0])), (spk - t * float(se[1]), spk + t * float(se[1]))


#: a fitted variable this close to a bound (fraction of the bound range) is "at the bound"
IDENT_BOUND_FRACTION = 1e-3
#: relative step of the central differences of the peak CI (the peak search resolves ~1e-8 in slip)
PEAK_CI_REL_STEP = 1e-3


def curve_peak(params: TireModelParams, normal_force_n: float, step: float = CURVE_SLIP_STEP) -> tuple[float, float]:
    """(max mu, slip at the max) of a curve over slip [0, 1] (grid, then Brent between neighbours)."""
    s = np.linspace(0.0, 1.0, round(1.0 / step) + 1)
    y = mu(s, params, normal_force_n)
    k = int(np.argmax(y))
    a, b = s[max(k - 1, 0)], s[min(k + 1, len(s) - 1)]
    if b <= a:
        return float(y[k]), float(s[k])
    r = optimize.minimize_scalar(lambda v: -float(mu(v, params, normal_force_n)), bounds=(a, b), method="bounded",
                                 options={"xatol": 1e-9})
    if r.success and -float(r.fun) >= float(y[k]):
        return -float(r.fun), float(r.x)
    return float(y[k]), float(s[k])


def curve_rms(f: Callable[[FloatArray], FloatArray], g: Callable[[FloatArray], FloatArray],
              step: float = CURVE_SLIP_STEP) -> float:
    """RMS difference of two mu(slip) curves over slip 0..1 (uniform grid)."""
    s = np.linspace(0.0, 1.0, round(1.0 / step) + 1)
    return float(np.sqrt(np.mean((f(s) - g(s)) ** 2)))


def fit_model(data: MuSlipData, model: str, normal_force_n: float, *, loss: str = "soft_l1",
              f_scale: float = DEFAULT_F_SCALE, contact_length_m: float = REFERENCE_CONTACT_LENGTH_M,
              specs: dict[str, ModelSpec] | None = None) -> FitResult:
    """Fit one model to the points; FitError when there are too few points or nothing converges."""
    if not (math.isfinite(normal_force_n) and normal_force_n > 0.0):
        raise FitError(f"normal_force_n = {normal_force_n!r}: must be finite and > 0 N")
    sp = (specs or model_specs(contact_length_m)).get(model)
    if sp is None:
        raise FitError(f"model = {model!r}: one of {list(MODEL_NAMES)}")
    n = len(data)
    k = len(sp.variables)
    if n < max(MIN_POINTS, k + 2):
        raise FitError(f"{model}: {n} points, at least {max(MIN_POINTS, k + 2)} needed")
    sw = np.sqrt(data.weight)
    lo = np.asarray(sp.lower)
    hi = np.asarray(sp.upper)

    def resid(x: FloatArray) -> FloatArray:
        try:
            p = sp.build(x, normal_force_n)
        except ValueError:
            return np.full(n, 1e3)
        return np.asarray(sw * (mu(data.slip, p, normal_force_n) - data.mu), dtype=np.float64)

    best: optimize.OptimizeResult | None = None
    starts = sp.starts(data.slip, data.mu)
    nfev = 0
    for x0 in starts:
        x0c = np.asarray(_clip_to(x0, sp.lower, sp.upper))
        # x_scale: the typical size of each variable (its start value, not smaller than 1e-2 of its range)
        scale = np.maximum(np.abs(x0c), 1e-2 * (hi - lo))
        try:
            r = optimize.least_squares(resid, x0c, bounds=(lo, hi), x_scale=scale, loss=loss, f_scale=f_scale,
                                       method="trf", max_nfev=400 * k)
        except (ValueError, np.linalg.LinAlgError):
            continue
        nfev += int(r.nfev)
        if best is None or r.cost < best.cost:
            best = r
    if best is None:
        raise FitError(f"{model}: least_squares failed from every starting point")
    x = np.asarray(best.x, dtype=np.float64)
    params = sp.build(x, normal_force_n)
    raw = mu(data.slip, params, normal_force_n) - data.mu
    rss_w = float(np.sum(data.weight * raw**2))
    dof = max(n - k, 1)
    s2 = rss_w / dof
    # sandwich (HC1) covariance: the balancing weights are not inverse variances, so the plain
    # s^2 (J^T J)^-1 would be wrong; J is the Jacobian of the weighted residuals sqrt(w) r.
    J = np.asarray(best.jac, dtype=np.float64)
    cov: FloatArray | None
    try:
        a_inv = np.linalg.pinv(J.T @ J)
        meat = J.T @ (J * (data.weight * raw**2)[:, None])
        cov = a_inv @ meat @ a_inv * (n / dof)
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        if np.linalg.matrix_rank(J) < k:  # a direction the data do not see: no finite interval
            se = np.where(np.diag(a_inv @ (J.T @ J)) < 0.5, np.inf, se)
    except np.linalg.LinAlgError:
        se = np.full(k, math.nan)
        cov = None
    del s2
    t = float(stats.t.ppf(0.975, dof))
    ci = {name: (float(v - t * e), float(v + t * e)) for name, v, e in zip(sp.variables, x, se, strict=True)}
    rss_n = max(rss_w / n, 1e-300)
    return FitResult(
        model=model, variables={nm: float(v) for nm, v in zip(sp.variables, x, strict=True)}, ci95=ci,
        params=params, normal_force_n=normal_force_n, rms=float(np.sqrt(np.mean(raw**2))),
        rms_weighted=float(np.sqrt(rss_w / n)), aic=n * math.log(rss_n) + 2 * k,
        bic=n * math.log(rss_n) + k * math.log(n), n_points=n, n_parameters=k, success=bool(best.success),
        message=str(best.message), nfev=nfev, starts=len(starts),
        bounds={nm: (float(a), float(b)) for nm, a, b in zip(sp.variables, sp.lower, sp.upper, strict=True)},
        covariance=tuple(tuple(float(v) for v in row) for row in cov) if cov is not None else None,
        builder=sp.build)


def fit_all(data: MuSlipData, normal_force_n: float, models: Sequence[str] = MODEL_NAMES,
            **kwargs: object) -> tuple[dict[str, FitResult], dict[str, str]]:
    """Fit every model; returns (results, errors by model) - one failing model does not stop the rest."""
    out: dict[str, FitResult] = {}
    errors: dict[str, str] = {}
    for m in models:
        try:
            out[m] = fit_model(data, m, normal_force_n, **kwargs)  # type: ignore[arg-type]
        except FitError as exc:
            errors[m] = str(exc)
    return out, errors


def best_model(fits: dict[str, FitResult]) -> str | None:
    """The model with the lowest AIC (all fitted to the same points and weights)."""
    if not fits:
        return None
    return min(fits, key=lambda m: fits[m].aic)


#: the data pass a fitted peak when they reach PEAK_COVER_FACTOR x its slip (and its 95 % upper
#: bound) with at least MIN_POINTS_PAST_PEAK points beyond the peak: near the peak a curve is flat,
#: so only data well past it show the fall (or the plateau) that fixes where the peak is
PEAK_COVER_FACTOR = 1.5
MIN_POINTS_PAST_PEAK = 10


#: the data past the fitted peak must not keep rising: the median mu of the upper half of the slip
#: interval [slip at peak, max slip] may exceed that of the lower half by at most this (in mu; the
#: medians of tens of points have a noise of ~0.001, and a curve still climbing towards a later peak
#: rises by several hundredths there, as a saturating model fitted to a rising flank shows)
MAX_RISE_PAST_PEAK = 0.01


def peak_coverage(f: FitResult, slip: FloatArray, mu_tire: FloatArray | None = None) -> tuple[bool, str]:
    """Do the data pass the fitted peak? (True, "") or (False, why not).

    The data must reach PEAK_COVER_FACTOR x the fitted slip at the peak (and its 95 % upper bound)
    with MIN_POINTS_PAST_PEAK points past it, and (given ``mu_tire``) must not still be rising there.
    """
    s = np.asarray(slip, dtype=np.float64)
    y = np.asarray(mu_tire, dtype=np.float64) if mu_tire is not None else np.full(len(s), np.nan)
    ok = np.isfinite(s)
    s, y = s[ok], y[ok]
    if not len(s):
        return False, "no points"
    _pk, spk = f.peak()
    ci = f.peak_ci95()
    need = PEAK_COVER_FACTOR * spk
    if ci is not None and math.isfinite(ci[1][1]):
        need = max(need, ci[1][1])
    top = float(np.max(s))
    past = s > spk
    if top < need:
        return False, (f"the data end at slip {top:.4f}, before {need:.4f} "
                       f"(= max({PEAK_COVER_FACTOR:g} x the fitted slip at the peak {spk:.4f}, its 95 % upper bound)): "
                       "the peak is an extrapolation")
    if int(np.count_nonzero(past)) < MIN_POINTS_PAST_PEAK:
        return False, (f"{int(np.count_nonzero(past))} points past the fitted peak (slip {spk:.4f}), "
                       f"{MIN_POINTS_PAST_PEAK} needed")
    mid = 0.5 * (spk + top)
    lo = past & (s <= mid) & np.isfinite(y)
    hi = (s > mid) & np.isfinite(y)
    if np.count_nonzero(lo) >= 3 and np.count_nonzero(hi) >= 3:
        rise = float(np.median(y[hi]) - np.median(y[lo]))
        if rise > MAX_RISE_PAST_PEAK:
            return False, (f"the data still rise past the fitted peak (slip {spk:.4f}): median mu_tire +{rise:.4f} "
                           f"from slip {spk:.3f}-{mid:.3f} to {mid:.3f}-{top:.3f} (> {MAX_RISE_PAST_PEAK})")
    return True, ""


def best_identified(fits: dict[str, FitResult], slip: FloatArray, mu_tire: FloatArray | None = None
                    ) -> tuple[str | None, dict[str, str]]:
    """The lowest-AIC fit whose variables are identified and whose peak the data pass, and for every
    other model why it was not taken."""
    why: dict[str, str] = {}
    ok: list[str] = []
    for m, f in fits.items():
        issues = f.identification_issues
        if issues:
            why[m] = "not identified: " + "; ".join(issues)
            continue
        covered, reason = peak_coverage(f, slip, mu_tire)
        if not covered:
            why[m] = "peak not reached: " + reason
            continue
        ok.append(m)
    if not ok:
        return None, why
    return min(ok, key=lambda m: fits[m].aic), why
