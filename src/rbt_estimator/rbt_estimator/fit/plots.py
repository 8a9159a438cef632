# ruff: noqa: N812, PLR0917, E501
# (models as M: maths-style alias; builders take explicit arguments; HTML/.tir template lines)
"""PNG plots of a test (matplotlib, Agg backend; one figure per file, closed after saving)."""

from __future__ import annotations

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


def _save(fig: Any, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def plot_mu_time(run: StationRun, w: TestWindow, path: Path) -> str:
    s = run.series
    a = int(np.searchsorted(s.t_s, s.t_s[w.start] - MARGIN_S))
    b = min(len(s), w.stop + 1)
    t = s.t_s[a:b]
    fig, ax = plt.subplots(figsize=(8, 4.5))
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
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_mu_slip(title: str, slip: np.ndarray, mu_c: np.ndarray, mu_u: np.ndarray,
                 fits: dict[str, M.FitResult], fits_u: dict[str, M.FitResult], true_tire: TireModelParams | None,
                 normal_force_n: float, path: Path) -> str:
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(slip, mu_u, ".", ms=2, color="tab:orange", alpha=0.35, label="points, uncorrected Fx/N")
    if np.any(np.isfinite(mu_c)):
        ax.plot(slip, mu_c, ".", ms=2, color="0.35", alpha=0.5, label="points, corrected Fx/N")
    s = np.linspace(0.0, 1.0, 2001)
    best = M.best_model(fits)
    for m, f in fits.items():
        ax.plot(s, f.mu(s), color=_COLORS.get(m, "k"), lw=2.2 if m == best else 1.2,
                label=f"{m} fit (corrected){' - best (AIC)' if m == best else ''}, rms {f.rms:.4f}")
    best_u = M.best_model(fits_u)
    if best_u is not None:
        ax.plot(s, fits_u[best_u].mu(s), ":", color=_COLORS.get(best_u, "k"), lw=1.5,
                label=f"{best_u} fit on uncorrected points")
    if true_tire is not None:
        ax.plot(s, mu(s, true_tire, normal_force_n), "k--", lw=1.2, label="true curve (sim/truth tire)")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("slip [-]")
    ax.set_ylabel("tire friction mu_tire = Fx/N [-]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)
    return _save(fig, path)


def plot_speeds(run: StationRun, w: TestWindow, path: Path, roller_radius_m: float, idler_radius_m: float) -> str:
    s = run.series
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(s.t_s, s.roller_omega_rad_s * roller_radius_m * KMH_PER_M_S, color="tab:blue", lw=1.2,
            label="roller surface speed (r_r w_r)")
    ax.plot(s.t_s, s.idler_omega_rad_s * idler_radius_m * KMH_PER_M_S, color="tab:red", lw=1.2,
            label="idler = wheel surface speed (r_id w_id)")
    ax.axvspan(s.t_s[w.start], s.t_s[w.stop - 1], color="0.9", zorder=0, label=f"test {w.test_id}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("surface speed [km/h]")
    ax.set_title(f"{run.bag}: roller and idler speeds")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_spinup(run: StationRun, path: Path) -> str | None:
    sp = run.spinup
    if sp is None or run.calibration is None:
        return None
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(sp["t_s"], sp["torque_nm"], color="0.5", lw=0.8, label="measured L F_l (load cell x lever)")
    ax.plot(sp["t_s"], sp["fitted_nm"], color="tab:red", lw=1.5,
            label=f"fitted Jc alpha + L F_0, Jc = {run.calibration.inertia_jc_kg_m2:.4f} kg m^2 (alpha: smoothed estimate)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque at the roller axis [N m]")
    ax.set_title(f"{run.bag}: Jc spin-up fit (no wheel, {run.calibration.method})")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_axle_forces(ident: str, arrays: dict[str, Any], path: Path) -> str:
    """Both wheels' brake forces over the pedal ramp: corrected, uncorrected (and truth), smoothed as compared."""
    t = arrays["t_s"]
    onset = int(arrays["onset"])
    a = max(0, int(np.searchsorted(t, t[onset] - MARGIN_S)))
    b = min(len(t), max(stop for _start, stop, _cut in arrays["sides"].values()) + 1)
    tt = t[a:b] - t[onset]
    fig, ax = plt.subplots(figsize=(8, 4.5))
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
    ax.legend(loc="best", fontsize=7)
    return _save(fig, path)


def plot_axle_imbalance(ident: str, arrays: dict[str, Any], path: Path) -> str:
    """|F_L - F_R| / max(F_L, F_R) over time where it is evaluated: corrected, uncorrected (and truth)."""
    t = arrays["t_s"]
    onset, end = int(arrays["onset"]), int(arrays["end"])
    sl = slice(onset, max(end, onset + 1))
    tt = t[sl] - t[onset]
    fig, ax = plt.subplots(figsize=(8, 4.0))
    ax.plot(tt, 100.0 * arrays["corrected"]["imbalance"][sl], color="tab:blue", lw=1.4, label="inertia-corrected")
    ax.plot(tt, 100.0 * arrays["uncorrected"]["imbalance"][sl], "--", color="tab:orange", lw=1.2,
            label="uncorrected (today's testers)")
    if "truth" in arrays:
        ax.plot(tt, 100.0 * arrays["truth"]["imbalance"][sl], ":", color="k", lw=1.2, label="truth (sim/truth)")
    ax.set_xlabel("time from the brake onset [s]")
    ax.set_ylabel("imbalance |F_L - F_R| / max [%]")
    ax.set_title(f"{ident}: imbalance at equal times (larger force >= {arrays['floor_n']:.0f} N)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)
