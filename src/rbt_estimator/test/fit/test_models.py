"""Fit core: each model recovers known parameters from points of the simulator's own curve."""

from __future__ import annotations

import numpy as np
import pytest
from rbt_common.tire import BrushParams, BurckhardtParams, JulienParams, MagicFormulaParams, mu
from rbt_estimator.fit import models as M  # noqa: N812
from rbt_estimator.fit.errors import FitError

N = 5350.4  # docs/model.md: N = W / cos(beta/2) for Table 1
SIGMA = 0.003  # mu noise of the synthetic points (about the corrected estimator's, 5 N load cell)


def _points(params: object, seed: int = 0, n_low: int = 400, n_high: int = 80) -> M.MuSlipData:
    rng = np.random.default_rng(seed)
    s = np.concatenate([rng.uniform(0.0, 0.12, n_low), rng.uniform(0.12, 1.0, n_high)])
    y = mu(s, params, N) + rng.normal(0.0, SIGMA, len(s))  # type: ignore[arg-type]
    return M.make_data(s, y)


def test_julien_recovers_paper_tire() -> None:
    tp = JulienParams()  # Table 1: K = 40953 N, l_t/lambda = 8.952, mu_p 0.7, mu_s 0.5
    f = M.fit_model(_points(tp), "julien", N)
    v = f.variables
    # noise 0.003 on ~500 points: mu_p to 0.5 %, the stiffness (set by the few mixed-region points)
    # to 5 %, the length ratio (only seen in the shape near F_xc) to 15 %
    assert v["mu_peak"] == pytest.approx(0.7, rel=5e-3)
    assert v["sliding_ratio"] * v["mu_peak"] == pytest.approx(0.5, rel=1e-2)
    assert v["k_over_n"] * N == pytest.approx(40953.0, rel=0.05)
    assert v["lt_over_lambda"] == pytest.approx(0.282 / 0.0315, rel=0.15)
    # the reported dataclass reproduces K = k_t l_t lambda (Eq. 29) with l_t fixed to 0.282 m
    assert isinstance(f.params, JulienParams)
    assert f.params.stiffness_k_n == pytest.approx(v["k_over_n"] * N, rel=1e-12)
    # the curve itself: within 2 noise sigmas of 1/sqrt(n) scale, far below the 0.01 target
    assert M.curve_rms(f.mu, lambda s: mu(s, tp, N)) < 0.003
    _mu_pk, s_pk = f.peak()
    assert s_pk == pytest.approx(0.09145, rel=0.05)  # docs/model.md: slip at peak 9.145 %
    for name, (lo, hi) in f.ci95.items():
        assert lo < v[name] < hi


def test_magic_formula_recovers_coefficients() -> None:
    tp = MagicFormulaParams(FNOMIN=N, PCX1=1.65, PDX1=0.9, PEX1=0.3, PKX1=30.0)
    f = M.fit_model(_points(tp, seed=1), "magic_formula", N)
    v = f.variables
    # D and C are well determined by peak and tail; E and Kx/Fz trade off: 5 % / 5 %
    assert v["PDX1"] == pytest.approx(0.9, rel=5e-3)
    assert v["PCX1"] == pytest.approx(1.65, rel=0.02)
    assert v["PKX1"] == pytest.approx(30.0, rel=0.05)
    assert v["PEX1"] == pytest.approx(0.3, abs=0.1)
    assert M.curve_rms(f.mu, lambda s: mu(s, tp, N)) < 0.002


def test_burckhardt_recovers_dry_asphalt() -> None:
    tp = BurckhardtParams()  # Burckhardt's dry-asphalt set: c1 1.2801, c2 23.99, c3 0.52
    f = M.fit_model(_points(tp, seed=2), "burckhardt", N)
    v = f.variables
    assert v["c1"] == pytest.approx(1.2801, rel=0.01)
    assert v["c2"] == pytest.approx(23.99, rel=0.03)
    assert v["c3"] == pytest.approx(0.52, rel=0.03)


def test_confidence_intervals_cover_the_truth() -> None:
    """95 % intervals over 20 seeded data sets x 3 parameters: coverage >= 80 % (for a true
    coverage of 95 % the chance of < 80 % in 60 trials is < 1e-4; the sandwich covariance makes the
    slip-balancing weights legitimate)."""
    tp = BurckhardtParams()
    truth = {"c1": 1.2801, "c2": 23.99, "c3": 0.52}
    hits = total = 0
    for seed in range(20):
        f = M.fit_model(_points(tp, seed=100 + seed), "burckhardt", N)
        for name, true in truth.items():
            lo, hi = f.ci95[name]
            hits += int(lo <= true <= hi)
            total += 1
    assert hits / total >= 0.8, hits / total


def test_brush_recovers_stiffness_and_mu() -> None:
    tp = BrushParams(slip_stiffness_n=150000.0, mu=0.8)
    f = M.fit_model(_points(tp, seed=3), "brush", N)
    assert f.variables["mu"] == pytest.approx(0.8, rel=5e-3)
    assert f.variables["ck_over_n"] * N == pytest.approx(150000.0, rel=0.03)


def test_aic_prefers_the_generating_model() -> None:
    data = _points(JulienParams(), seed=4)
    fits, errors = M.fit_all(data, N)
    assert not errors
    assert M.best_model(fits) == "julien"
    # brush cannot drop past the peak: clearly worse on a curve with mu_s < mu_p
    assert fits["brush"].rms > 3 * fits["julien"].rms


def test_robust_loss_resists_outliers() -> None:
    tp = JulienParams()
    d = _points(tp, seed=5)
    y = d.mu.copy()
    rng = np.random.default_rng(9)
    bad = rng.choice(len(y), 25, replace=False)
    y[bad] += 0.3  # 5 % wild points (a spike in the force)
    d2 = M.MuSlipData(d.slip, y, d.weight)
    robust = M.fit_model(d2, "julien", N)
    plain = M.fit_model(d2, "julien", N, loss="linear")
    true = lambda s: mu(s, tp, N)  # noqa: E731
    assert M.curve_rms(robust.mu, true) < 0.5 * M.curve_rms(plain.mu, true)


def test_balanced_weights_equalise_bins() -> None:
    s = np.concatenate([np.full(1000, 0.025), np.full(10, 0.5)])
    w = M.balanced_weights(s)
    assert np.mean(w) == pytest.approx(1.0, rel=1e-12)
    assert np.sum(w[:1000]) == pytest.approx(np.sum(w[1000:]), rel=1e-12)


def test_too_few_points_and_bad_inputs_raise() -> None:
    d = M.make_data([0.01, 0.02, 0.03], [0.3, 0.5, 0.6])
    with pytest.raises(FitError, match="points"):
        M.fit_model(d, "julien", N)
    with pytest.raises(FitError, match="model"):
        M.fit_model(_points(JulienParams()), "pacejka96", N)
    with pytest.raises(FitError, match="normal_force_n"):
        M.fit_model(_points(JulienParams()), "julien", -1.0)
    fits, errors = M.fit_all(d, N)
    assert not fits and set(errors) == set(M.MODEL_NAMES)


def _range_points(params: object, slip_max: float, seed: int, n: int = 600) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.0, slip_max, n)
    return s, mu(s, params, N) + rng.normal(0.0, SIGMA, n)  # type: ignore[arg-type]


# a Magic Formula tire unlike the paper's (peak 0.85 at ~9 % slip) and a flat-topped brush tire
MF = MagicFormulaParams(FNOMIN=N, PCX1=1.5, PDX1=0.85, PEX1=0.1, PKX1=24.0)
BRUSH = BrushParams(slip_stiffness_n=95000.0, mu=0.66)


@pytest.mark.parametrize("tire", [MF, BRUSH], ids=["magic_formula", "brush"])
def test_data_below_3_percent_slip_identify_no_peak(tire: object) -> None:
    """Points only up to 3 % slip (both peaks lie above 8 %): no fit may report a peak; the models
    that cannot be pinned down say why (a variable at a bound or an interval wider than the bounds)."""
    s, y = _range_points(tire, 0.03, seed=11)
    fits, _ = M.fit_all(M.make_data(s, y), N)
    best, why = M.best_identified(fits, s, y)
    assert best is None, (best, why)
    assert set(why) == set(fits)
    for m, f in fits.items():
        covered, reason = M.peak_coverage(f, s, y)
        assert not covered and reason, m
    # at least one model is not identified, and the reason names a bound or an interval
    assert any(fits[m].identification_issues for m in fits)
    assert all(("bound" in x or "interval" in x or "not converged" in x)
               for f in fits.values() for x in f.identification_issues)


@pytest.mark.parametrize("tire", [MF, BRUSH], ids=["magic_formula", "brush"])
def test_data_past_the_peak_identify_it(tire: object) -> None:
    """Points to slip 0.6: the generating model is identified, its peak reached, and its peak and
    slip at the peak are those of the true curve (noise 0.003 on 600 points: 0.5 % and 5 %)."""
    s, y = _range_points(tire, 0.6, seed=12)
    name = "magic_formula" if isinstance(tire, MagicFormulaParams) else "brush"
    f = M.fit_model(M.make_data(s, y), name, N)
    assert f.identified, f.identification_issues
    assert M.peak_coverage(f, s, y) == (True, "")
    tpk, tspk = M.curve_peak(tire, N)  # type: ignore[arg-type]
    pk, spk = f.peak()
    assert pk == pytest.approx(tpk, rel=5e-3) and spk == pytest.approx(tspk, rel=0.05)
    ci = f.peak_ci95()
    assert ci is not None and ci[0][0] < pk < ci[0][1] and ci[1][0] < spk < ci[1][1]


def test_peak_is_not_quantised_to_the_grid() -> None:
    """The refined peak of the paper's curve: slip at the peak F_xm/K = 9.145 % (docs/model.md) to
    1e-5, finer than the 1e-4 grid step."""
    pk, spk = M.curve_peak(JulienParams(), N)
    assert spk == pytest.approx(0.7 * N / 40953.0, abs=1e-5)
    assert pk == pytest.approx(0.7, abs=1e-9)


def test_saturating_fit_to_a_rising_flank_has_not_passed_the_peak() -> None:
    """A grippy Julien curve (mu_p 0.95: peak at slip 0.95 N / K = 12.4 %) seen up to slip 0.11: a
    brush fit saturates at ~5 %, within the data's range, but the data still rise past it."""
    s, y = _range_points(JulienParams(mu_peak=0.95, mu_sliding=0.75), 0.11, seed=13)
    f = M.fit_model(M.make_data(s, y), "brush", N)
    covered, why = M.peak_coverage(f, s, y)
    assert not covered and "still rise" in why, (f.peak(), why)
