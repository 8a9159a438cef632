"""Longitudinal tire force versus slip: pure, numpy-vectorised curve functions.

Shared by the simulated plant and the fitter (house style: one implementation of each curve).
Every function here is side-effect free and accepts a scalar or an array of slip values.

Conventions (identical for all models)
--------------------------------------
* ``slip`` is dimensionless, positive when braking: ``s = (v_roller - v_wheel) / v_roller``
  (0 free rolling, 1 locked wheel), negative when the wheel drives the rollers.
* The returned force ``F`` [N] is the total tangential force the tire exerts on the road (here: on
  both rollers), positive when braking, so ``F(s) > 0`` for ``s > 0``.
* The curves are odd in slip (``F(-s) = -F(s)``) except where a Magic Formula coefficient
  (PEX4, PHX*, PVX*) deliberately breaks the symmetry, and they are held constant for ``|s| > 1``
  (the value at ``|s| = 1``: fully sliding; ``|s| > 1`` only happens when the wheel turns backwards).
* ``normal_force_n`` is the tire normal load ``N`` [N]. On the roller tester this is
  ``N = W / cos(beta/2)`` (paper Eq. 15), not the wheel load ``W``.
* ``mu = F / N`` is the tire-surface friction coefficient (docs/model.md E9), not the tester's
  braking efficiency ``F / W``.

Models
------
* :class:`JulienParams` / :func:`julien_force_n` — the paper's Julien-theory curve, Eqs. 28–37,
  inverted to force versus slip (errata docs/model.md E6 and E8).
* :class:`MagicFormulaParams` / :func:`magic_formula_force_n` — the longitudinal pure-slip Magic
  Formula with PAC2002 (MF 5.2) coefficient names and load dependence through ``dfz``.
* :class:`BrushParams` / :func:`brush_force_n` — the brush model with a parabolic pressure
  distribution (Pacejka, *Tire and Vehicle Dynamics*, ch. 3), with theoretical slip.
* :class:`BurckhardtParams` / :func:`burckhardt_force_n` — ``mu(s) = c1 (1 - exp(-c2 s)) - c3 s``.

:func:`force_n` and :func:`mu` dispatch on the type of the parameter object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt

from rbt_common.errors import ParameterError

FloatArray: TypeAlias = npt.NDArray[np.float64]
ArrayLike: TypeAlias = npt.ArrayLike

__all__ = [
    "BrushParams",
    "BurckhardtParams",
    "JulienParams",
    "MagicFormulaParams",
    "TireModelParams",
    "brush_force_n",
    "burckhardt_force_n",
    "force_n",
    "julien_force_n",
    "magic_formula_force_n",
    "mu",
    "tire_params_from_dict",
]


def _require(field: str, value: float, ok: bool, allowed: str) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and ok):
        raise ParameterError(field, value, allowed)


def _as_slip(slip: ArrayLike) -> FloatArray:
    """Slip as float array, clipped to [-1, 1] (the curves are flat beyond full sliding)."""
    return np.clip(np.asarray(slip, dtype=np.float64), -1.0, 1.0)


def _check_normal_force(normal_force_n: float) -> None:
    if not (math.isfinite(normal_force_n) and normal_force_n > 0.0):
        raise ParameterError("normal_force_n", normal_force_n, "must be finite and > 0 N")


# ---------------------------------------------------------------------------------------------
# Julien (the paper, Eqs. 28-37)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JulienParams:
    """Julien-theory tire (paper Sec. 2.1, Table 1).

    Attributes:
        mu_peak: peak friction coefficient mu_p (F_xm = mu_p N, Eq. 13) [-].
        mu_sliding: sliding friction coefficient mu_s (F_xs = mu_s N, Eq. 14) [-].
        tangential_stiffness_n_m2: tangential stiffness of the tread k_t [N/m^2].
        contact_length_m: contact-patch length l_t (Table 1's l_c) [m].
        deformed_front_length_m: length in front of the contact patch that is deformed, lambda [m].
    """

    mu_peak: float = 0.7
    mu_sliding: float = 0.5
    tangential_stiffness_n_m2: float = 4610304.0
    contact_length_m: float = 0.282
    deformed_front_length_m: float = 0.0315

    def __post_init__(self) -> None:
        _require("tire.julien.mu_peak", self.mu_peak, 0.0 < self.mu_peak <= 3.0, "0 < mu_peak <= 3")
        _require(
            "tire.julien.mu_sliding",
            self.mu_sliding,
            0.0 < self.mu_sliding <= self.mu_peak,
            f"0 < mu_sliding <= mu_peak ({self.mu_peak})",
        )
        _require(
            "tire.julien.tangential_stiffness_n_m2",
            self.tangential_stiffness_n_m2,
            self.tangential_stiffness_n_m2 > 0.0,
            "must be > 0 N/m^2",
        )
        _require("tire.julien.contact_length_m", self.contact_length_m, 0.0 < self.contact_length_m < 2.0,
                 "0 < l_t < 2 m")
        _require("tire.julien.deformed_front_length_m", self.deformed_front_length_m,
                 0.0 < self.deformed_front_length_m < 2.0, "0 < lambda < 2 m")

    @property
    def stiffness_k_n(self) -> float:
        """K = k_t l_t lambda (Eq. 29) [N per unit slip]."""
        return self.tangential_stiffness_n_m2 * self.contact_length_m * self.deformed_front_length_m

    @property
    def initial_slope_n(self) -> float:
        """K_t = K (1 + l_t / (2 lambda)) (Eq. 30): dF/ds at s = 0 [N per unit slip]."""
        return self.stiffness_k_n * (1.0 + self.contact_length_m / (2.0 * self.deformed_front_length_m))

    def critical_force_n(self, normal_force_n: float) -> float:
        """F_xc (Eq. 31): end of the pure-adhesion (linear) region [N]."""
        lam, lt = self.deformed_front_length_m, self.contact_length_m
        return lam * (1.0 + lt / (2.0 * lam)) / (lt + lam) * self.mu_peak * normal_force_n

    def slip_at_peak(self, normal_force_n: float) -> float:
        """i_m = F_xm / K: slip at the peak force [-] (docs/model.md: 9.145 % for Table 1)."""
        return min(self.mu_peak * normal_force_n / self.stiffness_k_n, 1.0)


def julien_force_n(slip: ArrayLike, params: JulienParams, normal_force_n: float) -> FloatArray:
    """Julien curve F(s) [N]: the paper's Eqs. 28-37 solved for the force.

    Regions (for s >= 0; odd extension for s < 0), with F_xm = mu_p N, F_xs = mu_s N:

    * adhesion, ``s <= F_xc/K_t``: ``F = K_t s`` (Eq. 28);
    * adhesion + sliding, ``s <= i_m = F_xm/K``: Eq. 32 inverted exactly,
      ``F = F_xm - lambda (F_xm - K s)^2 / (2 l_t K s)``;
    * post-peak, ``s <= 1``: the straight line of Eq. 36 from (i_m, F_xm) to (1, F_xs);
    * ``s >= 1``: ``F = F_xs`` (Eq. 37).

    The curve is C1 at F_xc and continuous (slope 0 then negative) at the peak.
    """
    _check_normal_force(normal_force_n)
    s = _as_slip(slip)
    a = np.abs(s)
    K = params.stiffness_k_n
    Kt = params.initial_slope_n
    f_xm = params.mu_peak * normal_force_n
    f_xs = params.mu_sliding * normal_force_n
    f_xc = params.critical_force_n(normal_force_n)
    s_c = f_xc / Kt
    s_m = params.slip_at_peak(normal_force_n)
    lam, lt = params.deformed_front_length_m, params.contact_length_m
    with np.errstate(divide="ignore", invalid="ignore"):
        mixed = f_xm - lam * (f_xm - K * a) ** 2 / (2.0 * lt * K * a)
        post = f_xm + (f_xs - f_xm) * (a - s_m) / (1.0 - s_m) if s_m < 1.0 else np.full_like(a, f_xm)
    out = np.where(a <= s_c, Kt * a, np.where(a <= s_m, mixed, post))
    out = np.where(a >= 1.0, f_xs if s_m < 1.0 else f_xm, out)
    return np.asarray(np.sign(s) * out, dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Magic Formula (PAC2002 longitudinal, pure slip)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MagicFormulaParams:
    """Longitudinal pure-slip Magic Formula, PAC2002 (MF 5.2) coefficient names.

    Defaults: a least-squares fit to the paper's Julien curve at N = 5350 N (the Table 1 normal
    force, = ``FNOMIN``): peak mu 0.70 at 6.7 % slip, mu 0.52 locked, rms error 0.009 in mu.
    Camber is zero (``PDX3`` and the camber terms are kept for .tir compatibility).

    Formulae (Pacejka 2006, Eqs. 4.E9-4.E18, with zero camber and unit user scaling except the
    L* factors given here)::

        Fz0' = FNOMIN LFZO,  dfz = (Fz - Fz0') / Fz0'
        C = PCX1 LCX
        mu_x = (PDX1 + PDX2 dfz) LMUX,  D = mu_x Fz
        E = (PEX1 + PEX2 dfz + PEX3 dfz^2) (1 - PEX4 sgn(kx)) LEX   (<= 1)
        Kx = Fz (PKX1 + PKX2 dfz) exp(PKX3 dfz) LKX,  B = Kx / (C D)
        SH = (PHX1 + PHX2 dfz) LHX,  SV = Fz (PVX1 + PVX2 dfz) LVX LMUX
        kx = kappa + SH,  Fx = D sin(C atan(B kx - E (B kx - atan(B kx)))) + SV

    Pacejka's kappa is negative when braking; this package's slip is positive when braking, so
    :func:`magic_formula_force_n` evaluates ``kappa = -slip`` and returns ``-Fx``.
    """

    FNOMIN: float = 5350.0
    LFZO: float = 1.0
    PCX1: float = 1.737
    PDX1: float = 0.7
    PDX2: float = 0.0
    PDX3: float = 0.0
    PEX1: float = 0.931
    PEX2: float = 0.0
    PEX3: float = 0.0
    PEX4: float = 0.0
    PKX1: float = 44.67
    PKX2: float = 0.0
    PKX3: float = 0.0
    PHX1: float = 0.0
    PHX2: float = 0.0
    PVX1: float = 0.0
    PVX2: float = 0.0
    LCX: float = 1.0
    LMUX: float = 1.0
    LEX: float = 1.0
    LKX: float = 1.0
    LHX: float = 1.0
    LVX: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            _require(f"tire.magic_formula.{f.name}", v, True, "must be a finite number")
        _require("tire.magic_formula.FNOMIN", self.FNOMIN, self.FNOMIN > 0.0, "must be > 0 N")
        _require("tire.magic_formula.LFZO", self.LFZO, self.LFZO > 0.0, "must be > 0")
        _require("tire.magic_formula.PCX1", self.PCX1, 0.0 < self.PCX1 < 2.0, "0 < PCX1 < 2")

    def coefficients(self, normal_force_n: float) -> dict[str, float]:
        """B, C, D, E (at kx > 0), SH, SV and Kx at the given normal load (for reports)."""
        fz0 = self.FNOMIN * self.LFZO
        dfz = (normal_force_n - fz0) / fz0
        c = self.PCX1 * self.LCX
        d = (self.PDX1 + self.PDX2 * dfz) * self.LMUX * normal_force_n
        e = min((self.PEX1 + self.PEX2 * dfz + self.PEX3 * dfz * dfz) * (1.0 - self.PEX4) * self.LEX, 1.0)
        kx = normal_force_n * (self.PKX1 + self.PKX2 * dfz) * math.exp(self.PKX3 * dfz) * self.LKX
        b = kx / (c * d) if c * d != 0.0 else 0.0
        return {"B": b, "C": c, "D": d, "E": e, "Kx": kx,
                "SH": (self.PHX1 + self.PHX2 * dfz) * self.LHX,
                "SV": normal_force_n * (self.PVX1 + self.PVX2 * dfz) * self.LVX * self.LMUX}


def magic_formula_force_n(slip: ArrayLike, params: MagicFormulaParams, normal_force_n: float) -> FloatArray:
    """Longitudinal Magic Formula force [N], positive when braking (see :class:`MagicFormulaParams`)."""
    _check_normal_force(normal_force_n)
    p = params
    kappa = -_as_slip(slip)
    fz = normal_force_n
    fz0 = p.FNOMIN * p.LFZO
    dfz = (fz - fz0) / fz0
    c = p.PCX1 * p.LCX
    d = (p.PDX1 + p.PDX2 * dfz) * p.LMUX * fz
    kx_stiff = fz * (p.PKX1 + p.PKX2 * dfz) * math.exp(p.PKX3 * dfz) * p.LKX
    b = kx_stiff / (c * d) if c * d != 0.0 else 0.0
    sh = (p.PHX1 + p.PHX2 * dfz) * p.LHX
    sv = fz * (p.PVX1 + p.PVX2 * dfz) * p.LVX * p.LMUX
    kx = kappa + sh
    e = (p.PEX1 + p.PEX2 * dfz + p.PEX3 * dfz * dfz) * (1.0 - p.PEX4 * np.sign(kx)) * p.LEX
    e = np.minimum(e, 1.0)
    bk = b * kx
    fx = d * np.sin(c * np.arctan(bk - e * (bk - np.arctan(bk)))) + sv
    return np.asarray(-fx, dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Brush model
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BrushParams:
    """Brush model, parabolic contact pressure, one friction coefficient.

    Attributes:
        slip_stiffness_n: C_k = 2 c_p a^2, the slope dF/dsigma at zero slip [N per unit slip].
        mu: friction coefficient of the bristles with the road [-].

    With theoretical slip ``sigma = s / (1 - s)`` (Pacejka 2006, Eq. 3.13 with kappa = -s)::

        F = C_k sigma - (C_k sigma)^2 / (3 mu N) + (C_k sigma)^3 / (27 (mu N)^2)   |sigma| < sigma_sl
        F = mu N sgn(sigma)                                                          otherwise
        sigma_sl = 3 mu N / C_k
    """

    slip_stiffness_n: float = 224268.0
    mu: float = 0.7

    def __post_init__(self) -> None:
        _require("tire.brush.slip_stiffness_n", self.slip_stiffness_n, self.slip_stiffness_n > 0.0,
                 "must be > 0 N per unit slip")
        _require("tire.brush.mu", self.mu, 0.0 < self.mu <= 3.0, "0 < mu <= 3")


def brush_force_n(slip: ArrayLike, params: BrushParams, normal_force_n: float) -> FloatArray:
    """Brush-model force [N], positive when braking (see :class:`BrushParams`)."""
    _check_normal_force(normal_force_n)
    s = _as_slip(slip)
    a = np.abs(s)
    with np.errstate(divide="ignore"):
        sigma = np.where(a < 1.0, a / np.maximum(1.0 - a, 1e-300), np.inf)
    fmax = params.mu * normal_force_n
    x = np.minimum(params.slip_stiffness_n * sigma, 3.0 * fmax)
    f = x - x * x / (3.0 * fmax) + x * x * x / (27.0 * fmax * fmax)
    return np.asarray(np.sign(s) * np.minimum(f, fmax), dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Burckhardt
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BurckhardtParams:
    """Burckhardt friction curve ``mu(s) = c1 (1 - exp(-c2 s)) - c3 s`` for 0 <= s <= 1.

    Defaults: dry asphalt (domain notes: c1 1.2801, c2 23.99, c3 0.52).
    """

    c1: float = 1.2801
    c2: float = 23.99
    c3: float = 0.52

    def __post_init__(self) -> None:
        _require("tire.burckhardt.c1", self.c1, 0.0 < self.c1 <= 5.0, "0 < c1 <= 5")
        _require("tire.burckhardt.c2", self.c2, 0.0 < self.c2 <= 1000.0, "0 < c2 <= 1000")
        _require("tire.burckhardt.c3", self.c3, 0.0 <= self.c3 <= 5.0, "0 <= c3 <= 5")


def burckhardt_force_n(slip: ArrayLike, params: BurckhardtParams, normal_force_n: float) -> FloatArray:
    """Burckhardt force [N] = mu(|s|) N sgn(s), positive when braking."""
    _check_normal_force(normal_force_n)
    s = _as_slip(slip)
    a = np.abs(s)
    m = params.c1 * (1.0 - np.exp(-params.c2 * a)) - params.c3 * a
    return np.asarray(np.sign(s) * m * normal_force_n, dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Dispatch
# ---------------------------------------------------------------------------------------------
TireModelParams: TypeAlias = JulienParams | MagicFormulaParams | BrushParams | BurckhardtParams

_MODEL_NAMES: dict[str, type[Any]] = {
    "julien": JulienParams,
    "magic_formula": MagicFormulaParams,
    "brush": BrushParams,
    "burckhardt": BurckhardtParams,
}


def force_n(slip: ArrayLike, params: TireModelParams, normal_force_n: float) -> FloatArray:
    """Tire force F(s) [N] for any of the parameter types of this module."""
    if isinstance(params, JulienParams):
        return julien_force_n(slip, params, normal_force_n)
    if isinstance(params, MagicFormulaParams):
        return magic_formula_force_n(slip, params, normal_force_n)
    if isinstance(params, BrushParams):
        return brush_force_n(slip, params, normal_force_n)
    if isinstance(params, BurckhardtParams):
        return burckhardt_force_n(slip, params, normal_force_n)
    raise TypeError(f"unknown tire parameter type {type(params).__name__}")


def mu(slip: ArrayLike, params: TireModelParams, normal_force_n: float) -> FloatArray:
    """Tire-surface friction coefficient F(s)/N [-] (not the tester's braking efficiency F/W)."""
    return np.asarray(force_n(slip, params, normal_force_n) / normal_force_n, dtype=np.float64)


def tire_params_from_dict(model: str, values: dict[str, Any], prefix: str = "tire") -> TireModelParams:
    """Build the parameter dataclass of ``model`` ('julien', 'magic_formula', 'brush', 'burckhardt').

    Unknown keys raise :class:`ParameterError` naming the key (catches typos in YAML files).
    """
    cls = _MODEL_NAMES.get(model)
    if cls is None:
        raise ParameterError(f"{prefix}.model", model, f"one of {sorted(_MODEL_NAMES)}")
    known = {f.name for f in fields(cls)}
    for key, value in values.items():
        if key not in known:
            raise ParameterError(f"{prefix}.{model}.{key}", value, f"unknown key; known: {sorted(known)}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"{prefix}.{model}.{key}", value, "must be a number")
    params: TireModelParams = cls(**{k: float(v) for k, v in values.items()})
    return params
