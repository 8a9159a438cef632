"""Tire curves: reference values of docs/model.md, the paper's Eqs. 28-37, model properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rbt_common.errors import ParameterError

from rbt_common import tire

W_N = 4675.0
BETA_RAD = math.radians(58.2)
N_N = W_N / math.cos(BETA_RAD / 2.0)  # Eq. 15: 5350.4 N (docs/model.md reference values)
JP = tire.JulienParams()


def paper_slip_of_force(f_act: float) -> float:
    """Slip i(F_act) written directly from the paper's Eqs. 28-37 (with the intervals of docs/model.md E6)."""
    K = 4610304.0 * 0.282 * 0.0315  # Eq. 29
    Kt = K * (1.0 + 0.282 / (2.0 * 0.0315))  # Eq. 30
    f_xm, f_xs = 0.7 * N_N, 0.5 * N_N  # Eqs. 13, 14
    f_xc = 0.0315 * (1.0 + 0.282 / (2 * 0.0315)) / (0.282 + 0.0315) * f_xm  # Eq. 31
    if f_act <= f_xc:
        return f_act / Kt  # Eq. 28
    if f_act <= f_xm:
        a, c = K * K, f_xm * f_xm  # Eqs. 33, 35
        b = 2.0 * 0.282 * K / 0.0315 * (f_xm - f_act) + 2.0 * f_xm * K  # Eq. 34
        return (b - math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)  # Eq. 32
    if f_act <= 2.0 * f_xm - f_xs:
        f_x = 2.0 * f_xm - f_act  # Eq. 26
        return (1.0 - f_xm / K) * (f_x - f_xm) / (f_xs - f_xm) + f_xm / K  # Eq. 36
    return 1.0  # Eq. 37


def test_julien_reference_values_of_model_notes() -> None:
    # docs/model.md reference values, quoted to 5 significant figures: relative tolerance 1e-4.
    n_n = N_N
    assert n_n == pytest.approx(5350.4, rel=1e-4)
    assert JP.stiffness_k_n == pytest.approx(40953, rel=1e-4)
    assert JP.initial_slope_n == pytest.approx(224268, rel=1e-5)
    assert JP.critical_force_n(N_N) == pytest.approx(2060.8, rel=1e-4)
    assert JP.slip_at_peak(N_N) == pytest.approx(0.09145, rel=1e-3)
    f_xm = 0.7 * n_n
    assert f_xm == pytest.approx(3745.3, rel=1e-4)


@pytest.mark.parametrize("f_act", [10.0, 500.0, 2000.0, 2060.0, 2100.0, 3000.0, 3600.0, 3745.0,
                                   3800.0, 4200.0, 4800.0])
def test_julien_inverts_the_papers_slip_equations(f_act: float) -> None:
    # The paper gives i(F_act); our curve gives F(i). F_x = F_act before the peak (Eq. 25),
    # F_x = 2 F_xm - F_act after it (Eq. 26). Exact algebraic inverse: 1e-9 relative (float roundoff
    # through the quadratic root).
    f_xm = 0.7 * N_N
    i = paper_slip_of_force(f_act)
    f_x = f_act if f_act <= f_xm else 2.0 * f_xm - f_act
    assert float(tire.julien_force_n(i, JP, N_N)) == pytest.approx(f_x, rel=1e-9)


def test_julien_shape() -> None:
    s = np.linspace(0.0, 1.0, 100001)
    f = tire.julien_force_n(s, JP, N_N)
    k = int(np.argmax(f))
    # peak value F_xm and position i_m (grid 1e-5): tolerances from the grid spacing.
    assert f[k] == pytest.approx(0.7 * N_N, rel=1e-6)
    assert s[k] == pytest.approx(JP.slip_at_peak(N_N), abs=2e-5)
    assert f[-1] == pytest.approx(0.5 * N_N, rel=1e-12)
    # slope K_t at the origin; C1 at F_xc (the Julien regions join smoothly): slope from
    # one-sided differences of 1e-7 slip; relative 1e-3 covers the O(h) difference error.
    h = 1e-7
    assert float(tire.julien_force_n(h, JP, N_N)) / h == pytest.approx(JP.initial_slope_n, rel=1e-9)
    s_c = JP.critical_force_n(N_N) / JP.initial_slope_n
    left = (tire.julien_force_n(s_c, JP, N_N) - tire.julien_force_n(s_c - h, JP, N_N)) / h
    right = (tire.julien_force_n(s_c + h, JP, N_N) - tire.julien_force_n(s_c, JP, N_N)) / h
    assert float(right) == pytest.approx(float(left), rel=1e-3)
    # odd symmetry and saturation beyond full sliding
    assert np.allclose(tire.julien_force_n(-s, JP, N_N), -f, rtol=0, atol=1e-9)
    assert float(tire.julien_force_n(1.7, JP, N_N)) == pytest.approx(0.5 * N_N)


def test_magic_formula_reduces_to_the_textbook_formula() -> None:
    # Independent reference: D sin(C atan(B k - E (B k - atan(B k)))) with B, C, D, E computed by hand.
    p = tire.MagicFormulaParams(FNOMIN=4000.0, PCX1=1.6, PDX1=1.0, PDX2=-0.1, PEX1=0.2, PEX2=0.1,
                                PKX1=20.0, PKX2=2.0, PKX3=0.1)
    fz = 5000.0
    dfz = (fz - 4000.0) / 4000.0
    C = 1.6
    D = (1.0 - 0.1 * dfz) * fz
    E = 0.2 + 0.1 * dfz
    Kx = fz * (20.0 + 2.0 * dfz) * math.exp(0.1 * dfz)
    B = Kx / (C * D)
    for s in (0.01, 0.05, 0.1, 0.3, 1.0):
        k = -s  # Pacejka kappa is negative when braking
        ref = D * math.sin(C * math.atan(B * k - E * (B * k - math.atan(B * k))))
        assert float(tire.magic_formula_force_n(s, p, fz)) == pytest.approx(-ref, rel=1e-12)
    coeffs = p.coefficients(fz)
    assert coeffs["Kx"] == pytest.approx(Kx, rel=1e-12)
    # slope at origin = Kx (definition of PKX*); finite difference of 1e-8: rel 1e-5
    assert float(tire.magic_formula_force_n(1e-8, p, fz)) / 1e-8 == pytest.approx(Kx, rel=1e-5)


def test_magic_formula_load_dependence() -> None:
    # peak mu = PDX1 + PDX2 dfz: with PDX2 = -0.1 and Fz = 2 FNOMIN (dfz = 1) the peak mu is 0.9.
    p = tire.MagicFormulaParams(FNOMIN=3000.0, PDX1=1.0, PDX2=-0.1)
    s = np.linspace(0, 1, 20001)
    for fz, mu_ref in ((3000.0, 1.0), (6000.0, 0.9)):
        # grid of 5e-5 slip: peak found to ~1e-6 relative
        assert float(np.max(tire.mu(s, p, fz))) == pytest.approx(mu_ref, rel=1e-5)


def test_magic_formula_asymmetry_terms_act() -> None:
    p = tire.MagicFormulaParams(PHX1=0.01, PVX1=0.02)
    # SV shifts the force by -Fz*PVX1 in our sign (kappa = -s, Fx_ours = -Fx_pacejka) at kx = 0
    f = float(tire.magic_formula_force_n(0.01, p, 5350.0))  # kappa = -0.01 -> kx = 0
    assert f == pytest.approx(-0.02 * 5350.0, rel=1e-12)


def test_brush_model_properties() -> None:
    bp = tire.BrushParams(slip_stiffness_n=100000.0, mu=0.8)
    fz = 5000.0
    # slope at origin C_k; full sliding at sigma_sl = 3 mu N / C_k, where F = mu N and dF/dsigma = 0
    assert float(tire.brush_force_n(1e-8, bp, fz)) / 1e-8 == pytest.approx(1e5, rel=1e-6)
    sigma_sl = 3 * 0.8 * fz / 1e5
    s_sl = sigma_sl / (1 + sigma_sl)  # sigma = s / (1 - s)
    assert float(tire.brush_force_n(s_sl, bp, fz)) == pytest.approx(0.8 * fz, rel=1e-12)
    assert float(tire.brush_force_n(0.9, bp, fz)) == pytest.approx(0.8 * fz, rel=1e-12)
    assert float(tire.brush_force_n(1.0, bp, fz)) == pytest.approx(0.8 * fz, rel=1e-12)
    # half-way in sigma: x = 1.5 mu N -> F = mu N (1.5 - 0.75 + 0.125) = 0.875 mu N
    s_half = (sigma_sl / 2) / (1 + sigma_sl / 2)
    assert float(tire.brush_force_n(s_half, bp, fz)) == pytest.approx(0.875 * 0.8 * fz, rel=1e-12)


def test_burckhardt_dry_asphalt() -> None:
    bp = tire.BurckhardtParams()
    # mu(1) = c1 (1 - e^-c2) - c3 = 1.2801 - 0.52 (e^-24 negligible)
    assert float(tire.mu(1.0, bp, 1000.0)) == pytest.approx(1.2801 * (1 - math.exp(-23.99)) - 0.52, rel=1e-12)
    # peak at s* = ln(c1 c2 / c3) / c2 (d mu / ds = 0)
    s_star = math.log(1.2801 * 23.99 / 0.52) / 23.99
    s = np.linspace(0, 1, 100001)
    assert float(s[np.argmax(tire.mu(s, bp, 1000.0))]) == pytest.approx(s_star, abs=2e-5)


ALL = [tire.JulienParams(), tire.MagicFormulaParams(), tire.BrushParams(), tire.BurckhardtParams()]


@pytest.mark.parametrize("params", ALL, ids=lambda p: type(p).__name__)
def test_vectorised_and_scalar_agree(params: tire.TireModelParams) -> None:
    s = np.linspace(-1.2, 1.2, 231).reshape(11, 21)
    f = tire.force_n(s, params, N_N)
    assert f.shape == s.shape
    for idx in [(0, 0), (5, 10), (10, 20), (3, 7)]:
        assert float(tire.force_n(float(s[idx]), params, N_N)) == f[idx]
    assert float(tire.force_n(0.0, params, N_N)) == 0.0


@settings(max_examples=200, deadline=None)
@given(st.floats(-3.0, 3.0, allow_nan=False), st.floats(500.0, 20000.0))
def test_forces_bounded_and_signed(s: float, fz: float) -> None:
    for p in ALL:
        f = float(tire.force_n(s, p, fz))
        assert math.isfinite(f)
        assert abs(f) <= 1.3 * fz  # no curve above mu = 1.3 (largest default peak: Burckhardt 1.17)
        if s > 1e-6:
            assert f > 0.0
        if s < -1e-6 and not isinstance(p, tire.MagicFormulaParams):
            assert f < 0.0


def test_validation_errors_name_field_value_and_range() -> None:
    with pytest.raises(ParameterError, match=r"tire\.julien\.mu_sliding = 0\.9.*mu_peak"):
        tire.JulienParams(mu_peak=0.7, mu_sliding=0.9)
    with pytest.raises(ParameterError, match=r"tire\.brush\.mu"):
        tire.BrushParams(mu=-1.0)
    with pytest.raises(ParameterError, match=r"tire\.model"):
        tire.tire_params_from_dict("pacejka96", {})
    with pytest.raises(ParameterError, match=r"tire\.magic_formula\.PDX9"):
        tire.tire_params_from_dict("magic_formula", {"PDX9": 1.0})
    with pytest.raises(ParameterError, match="normal_force_n"):
        tire.julien_force_n(0.1, JP, 0.0)
    p = tire.tire_params_from_dict("magic_formula", {"PDX1": 0.9})
    assert isinstance(p, tire.MagicFormulaParams) and p.PDX1 == 0.9
