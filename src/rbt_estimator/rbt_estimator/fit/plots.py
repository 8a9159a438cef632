# ruff: noqa: N812, PLR0917, E501
# (models as M: maths-style alias; builders take explicit arguments; HTML/.tir template lines)
"""PNG plots of a test (matplotlib, Agg backend; one figure per file, closed after saving).

Read at a glance: the legend sits to the right of the axes, never on a curve; slip is in percent;
the mu-slip plot shows the slip range the data cover (0 to max(30 %, the data's largest slip),
:func:`mu_slip_view`), shades that range and draws each fitted curve solid over it and faint where
it is extrapolated.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib as mpl

mpl.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from rbt_common.tire import TireModelParams, mu

from rbt_estimator.fit import models as M
from rbt_estimator.fit.pipeline import StationRun
from rbt_estimator.fit.points import TestWindow

KMH_PER_M_S = 3.6
MARGIN_S = 0.3
_COLORS = {"julien": "tab:red", "magic_formula": "tab:blue", "burckhardt": "tab:green", "brush": "tab:purple"}
#: the mu-slip plot shows at least slip 0 .. 30 % (the inspection cut-off 27 +- 3 % fits in)
SLIP_VIEW_MIN = 0.30
#: largest slip shown (the points go to 1.05, fit.points.extract_points)
SLIP_VIEW_MAX = 1.05
PERCENT = 100.0


def _legend_outside(ax: Any, fontsize: float = 8) -> None:
    """The legend to the right of the axes (off every curve)."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=fontsize, frameon=False,
              markerscale=4.0)  # the points' 2-px markers readable in the legend


def _save(fig: Any, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")  # the outside legend included
    plt.close(fig)
    return path.name


def mu_slip_view(slip: np.ndarray) -> tuple[float, float, float]:
    """(lowest, highest slip of the data, right end of the slip axis) [-]: the axis runs from 0 to
    max(:data:`SLIP_VIEW_MIN`, the data's largest slip + 2 % of it), at most :data:`SLIP_VIEW_MAX`;
    without finite data (nan, nan, SLIP_VIEW_MIN)."""
    v = np.asarray(slip, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not len(v):
        return math.nan, math.nan, SLIP_VIEW_MIN
    lo, hi = float(np.min(v)), float(np.max(v))
    return lo, hi, min(SLIP_VIEW_MAX, max(SLIP_VIEW_MIN, 1.02 * hi))


def plot_mu_time(run: StationRun, w: TestWindow, path: Path) -> str:
    s = run.series
    a = int(np.searchsorted(s.t_s, s.t_s[w.start] - MARGIN_S))
    b = min(len(s), w.stop + 1)
    t = s.t_s[a:b]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(t, s.mu[a:b], color="tab:orange", lw=1.2, label="uncorrected Fx/W (today's testers)")
    if np.any(np.isfinite(s.mu_corrected[a:b])):
        ax.plot(t, s.mu_corrected[a:b], color="tab:blue", lw=1.2, label="inertia-corrected Fx/W")
    if run.truth is not None:
        ax.plot(t, run.truth["friction_force"][a:b] / s.wheel_load_n, "k--", lw=1.0, label="truth Fx/W (sim/truth)")
    ax.axvspan(s.t_s[w.start], s.t_s[w.stop - 1], color="0.9", zorder=0, label="test window")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("braking efficiency mu = Fx/W [-]")
    ax.set_title(f"{w.test_id}: mu over time (uncorrected, corrected{', truth' if run.truth is not None else ''})")
    ax.grid(True, alpha=0.3)
    _legend_outside(ax)
    return _save(fig, path)


def plot_mu_slip(title: str, slip: np.ndarray, mu_c: np.ndarray, mu_u: np.ndarray,
                 fits: dict[str, M.FitResult], fits_u: dict[str, M.FitResult], true_tire: TireModelParams | None,
                 normal_force_n: float, path: Path) -> str:
    """The mu-slip PNG of one test or combined fit (see :func:`mu_slip_figure`); returns its file name."""
    return _save(mu_slip_figure(title, slip, mu_c, mu_u, fits, fits_u, true_tire, normal_force_n), path)


def mu_slip_figure(title: str, slip: np.ndarray, mu_c: np.ndarray, mu_u: np.ndarray,
                   fits: dict[str, M.FitResult], fits_u: dict[str, M.FitResult], true_tire: TireModelParams | None,
                   normal_force_n: float) -> Any:
    """Points (corrected, uncorrected), every fit, the true curve; slip in %, zoomed to the data
    (:func:`mu_slip_view`), the data's slip range shaded and rugged, the legend outside."""
    lo, hi, x_max = mu_slip_view(slip)
    fig, ax = plt.subplots(figsize=(10, 5))
    pct = PERCENT
    if math.isfinite(lo):
        ax.axvspan(pct * max(lo, 0.0), pct * hi, color="0.92", zorder=0,
                   label=f"slip range of the data: {pct * lo:.1f} .. {pct * hi:.1f} %")
    finite = np.sort(np.asarray(slip, dtype=np.float64)[np.isfinite(slip)])
    if len(finite):  # a rug of the points' slips: where the data actually are (a lock-up jumps 10 -> 100 %)
        rug = finite[np.linspace(0, len(finite) - 1, min(len(finite), 1500)).astype(int)]
        ax.vlines(pct * rug, 0.0, 0.03, transform=ax.get_xaxis_transform(), color="0.2", lw=0.5, alpha=0.4,
                  label="slip of the points (rug)")
    ax.plot(pct * slip, mu_u, ".", ms=2, color="tab:orange", alpha=0.35, label="points, uncorrected Fx/N")
    if np.any(np.isfinite(mu_c)):
        ax.plot(pct * slip, mu_c, ".", ms=2, color="0.35", alpha=0.5, label="points, corrected Fx/N")
    s = np.linspace(0.0, x_max, 1201)
    inside = (s >= lo) & (s <= hi) if math.isfinite(lo) else np.zeros(len(s), dtype=bool)
    tops: list[float] = []

    def curve(y: np.ndarray, style: str, color: str, lw: float, label: str) -> None:
        tops.append(float(np.nanmax(y)) if np.any(np.isfinite(y)) else 0.0)
        ax.plot(pct * s, y, style, color=color, lw=lw, alpha=0.35)  # extrapolated: faint
        ax.plot(pct * s, np.where(inside, y, np.nan), style, color=color, lw=lw, label=label)

    best = M.best_model(fits)
    for m, f in fits.items():
        curve(f.mu(s), "-", _COLORS.get(m, "k"), 2.2 if m == best else 1.2,
              f"{m} fit (corrected){' - best (AIC)' if m == best else ''}, rms {f.rms:.4f}")
    best_u = M.best_model(fits_u)
    if best_u is not None:
        curve(fits_u[best_u].mu(s), ":", _COLORS.get(best_u, "k"), 1.5, f"{best_u} fit on uncorrected points")
    if tops and math.isfinite(lo):
        ax.plot([], [], "-", color="0.5", alpha=0.35, lw=1.5, label="faint: a fit outside the data's slip range")
    if true_tire is not None:
        y = mu(s, true_tire, normal_force_n)
        tops.append(float(np.nanmax(y)))
        ax.plot(pct * s, y, "k--", lw=1.2, label="true curve (sim/truth tire)")
    shown = np.isfinite(slip) & (slip <= x_max)
    pts = np.concatenate([np.asarray(mu_u)[shown], np.asarray(mu_c)[shown]])
    pts = pts[np.isfinite(pts)]
    if len(pts):
        tops.append(float(np.percentile(pts, 99.5)))  # a few noisy samples do not set the scale
    ax.set_xlim(0.0, pct * x_max)
    ax.set_ylim(0.0, max(0.1, 1.12 * max(tops, default=1.0)))
    ax.set_xlabel("slip [%]")
    ax.set_ylabel("tire friction mu_tire = Fx/N [-]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    _legend_outside(ax, 7.5)
    return fig


def plot_speeds(run: StationRun, w: TestWindow, path: Path, roller_radius_m: float, idler_radius_m: float) -> str:
    s = run.series
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(s.t_s, s.roller_omega_rad_s * roller_radius_m * KMH_PER_M_S, color="tab:blue", lw=1.2,
            label="roller surface speed (r_r w_r)")
    ax.plot(s.t_s, s.idler_omega_rad_s * idler_radius_m * KMH_PER_M_S, color="tab:red", lw=1.2,
            label="idler = wheel surface speed (r_id w_id)")
    ax.axvspan(s.t_s[w.start], s.t_s[w.stop - 1], color="0.9", zorder=0, label=f"test {w.test_id}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("surface speed [km/h]")
    ax.set_title(f"{run.bag}: roller and idler speeds")
    ax.grid(True, alpha=0.3)
    _legend_outside(ax)
    return _save(fig, path)


def plot_spinup(run: StationRun, path: Path) -> str | None:
    sp = run.spinup
    if sp is None or run.calibration is None:
        return None
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(sp["t_s"], sp["torque_nm"], color="0.5", lw=0.8, label="measured L F_l (load cell x lever)")
    ax.plot(sp["t_s"], sp["fitted_nm"], color="tab:red", lw=1.5,
            label=f"fitted Jc alpha + L F_0, Jc = {run.calibration.inertia_jc_kg_m2:.4f} kg m^2 (alpha: smoothed estimate)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque at the roller axis [N m]")
    ax.set_title(f"{run.bag}: Jc spin-up fit (no wheel, {run.calibration.method})")
    ax.grid(True, alpha=0.3)
    _legend_outside(ax)
    return _save(fig, path)


def plot_axle_forces(ident: str, arrays: dict[str, Any], path: Path) -> str:
    """Both wheels' brake forces over the pedal ramp: corrected, uncorrected (and truth), smoothed as compared."""
    t = arrays["t_s"]
    onset = int(arrays["onset"])
    a = max(0, int(np.searchsorted(t, t[onset] - MARGIN_S)))
    b = min(len(t), max(stop for _start, stop, _cut in arrays["sides"].values()) + 1)
    tt = t[a:b] - t[onset]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    colors = {"left": "tab:blue", "right": "tab:red"}
    for side, c in colors.items():
        ax.plot(tt, arrays["corrected"][side][a:b], color=c, lw=1.4, label=f"{side}, inertia-corrected")
        ax.plot(tt, arrays["uncorrected"][side][a:b], "--", color=c, lw=1.0, label=f"{side}, uncorrected (today's testers)")
        if "truth" in arrays:
            ax.plot(tt, arrays["truth"][side][a:b], ":", color="k", lw=1.0,
                    label="truth (sim/truth)" if side == "left" else None)
        _start, stop, cut = arrays["sides"][side]
        if a <= cut < min(b, stop):  # the wheel's slip cut-off (lock-up)
            ax.axvline(t[cut] - t[onset], color=c, lw=0.8, alpha=0.6, label=f"{side} slip cut-off")
    ax.axvspan(0.0, t[min(int(arrays["end"]), len(t) - 1)] - t[onset], color="0.92", zorder=0,
               label="imbalance evaluated (the brake application)")
    ax.set_xlabel("time from the brake onset [s]")
    ax.set_ylabel("brake force Fx [N]")
    ax.set_title(f"{ident}: both wheels' brake forces (smoothed as compared)")
    ax.grid(True, alpha=0.3)
    _legend_outside(ax, 7)
    return _save(fig, path)


def plot_axle_imbalance(ident: str, arrays: dict[str, Any], path: Path) -> str:
    """|F_L - F_R| / max(F_L, F_R) over time where it is evaluated: corrected, uncorrected (and truth)."""
    t = arrays["t_s"]
    onset, end = int(arrays["onset"]), int(arrays["end"])
    sl = slice(onset, max(end, onset + 1))
    tt = t[sl] - t[onset]
    fig, ax = plt.subplots(figsize=(10, 4.0))
    ax.plot(tt, 100.0 * arrays["corrected"]["imbalance"][sl], color="tab:blue", lw=1.4, label="inertia-corrected")
    ax.plot(tt, 100.0 * arrays["uncorrected"]["imbalance"][sl], "--", color="tab:orange", lw=1.2,
            label="uncorrected (today's testers)")
    if "truth" in arrays:
        ax.plot(tt, 100.0 * arrays["truth"]["imbalance"][sl], ":", color="k", lw=1.2, label="truth (sim/truth)")
    ax.set_xlabel("time from the brake onset [s]")
    ax.set_ylabel("imbalance |F_L - F_R| / max [%]")
    ax.set_title(f"{ident}: imbalance at equal times (larger force >= {arrays['floor_n']:.0f} N)")
    ax.grid(True, alpha=0.3)
    _legend_outside(ax)
    return _save(fig, path)
