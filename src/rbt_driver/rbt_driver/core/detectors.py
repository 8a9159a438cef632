"""Small pure detectors used by the state machine: steady speed and the test's peak values."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from rbt_common.blocks import FloatArray
from rbt_common.stamps import NS_PER_S, s_to_ns

from rbt_driver.core.types import EstimateObs


@dataclass(frozen=True)
class SteadyWindow:
    """Roller block-mean speeds of the last ``window_s``; steady = small fitted acceleration.

    The acceleration is the least-squares slope of speed over time in the window, so encoder
    quantisation (one count per block = 0.15 rad/s at 4096 counts/rev, 10 ms) averages out instead
    of being differentiated. The window must span at least ``MIN_COVERAGE`` of ``window_s``.
    """

    MIN_COVERAGE = 0.9

    points: tuple[tuple[int, float], ...] = ()

    def add(self, t_ns: int, omega_rad_s: float, window_s: float) -> SteadyWindow:
        if not math.isfinite(omega_rad_s):
            return self
        keep_from = t_ns - s_to_ns(window_s)
        pts = (*(p for p in self.points if p[0] >= keep_from), (t_ns, omega_rad_s))
        return replace(self, points=pts)

    def span_s(self) -> float:
        if len(self.points) < 2:
            return 0.0
        return (self.points[-1][0] - self.points[0][0]) / NS_PER_S

    def slope_rad_s2(self) -> float:
        """Fitted acceleration [rad/s^2] (NaN with fewer than 3 points)."""
        if len(self.points) < 3:
            return math.nan
        t = np.array([p[0] for p in self.points], dtype=np.float64)
        w = np.array([p[1] for p in self.points], dtype=np.float64)
        t = (t - t.mean()) / NS_PER_S
        den = float(np.dot(t, t))
        if den <= 0.0:
            return math.nan
        return float(np.dot(t, w - w.mean()) / den)

    def mean_rad_s(self) -> float:
        if not self.points:
            return math.nan
        return float(np.mean([p[1] for p in self.points]))

    def steady(self, window_s: float, accel_tol_rad_s2: float, min_omega_rad_s: float) -> bool:
        if self.span_s() < self.MIN_COVERAGE * window_s:
            return False
        a = self.slope_rad_s2()
        return math.isfinite(a) and abs(a) <= accel_tol_rad_s2 and self.mean_rad_s() >= min_omega_rad_s


_ROWS = ("brake_force_n", "brake_force_corrected_n", "mu", "mu_corrected", "mu_tire", "slip")


def _nanmax_arg(x: FloatArray) -> tuple[float, int]:
    finite = np.isfinite(x)
    if not finite.any():
        return math.nan, -1
    i = int(np.argmax(np.where(finite, x, -np.inf)))
    return float(x[i]), i


def _gt(a: float, b: float) -> bool:
    """a > b where NaN means 'no value yet'."""
    return math.isfinite(a) and (not math.isfinite(b) or a > b)


@dataclass(frozen=True)
class PeakTracker:
    """Peak values of a test over moving averages of ``window`` samples (block-split invariant).

    The moving average limits the bias that per-sample noise adds to a maximum (5 N load-cell
    noise is ~21 N of brake force; the max of 2000 noisy samples sits ~3 sigma high). Slip at peak
    is the averaged slip at the window where the corrected brake force peaks (the uncorrected one
    when no calibration is in use).
    """

    window: int
    tail: FloatArray = field(default_factory=lambda: np.zeros((len(_ROWS), 0)))
    peak_brake_force_n: float = math.nan
    peak_brake_force_corrected_n: float = math.nan
    peak_mu: float = math.nan
    peak_mu_corrected: float = math.nan
    peak_mu_tire: float = math.nan
    slip_at_peak: float = math.nan
    slip_at_peak_uncorrected: float = math.nan
    max_slip: float = math.nan
    samples: int = 0

    def update(self, obs: EstimateObs) -> PeakTracker:
        n = len(obs)
        if n == 0:
            return self
        block = np.vstack([np.asarray(getattr(obs, r), dtype=np.float64)[:n] for r in _ROWS])
        data = np.hstack([self.tail, block])
        w = self.window
        new = replace(self, tail=data[:, -(w - 1):] if w > 1 else data[:, :0], samples=self.samples + n)
        if data.shape[1] < w:
            return new
        kernel = np.full(w, 1.0 / w)
        ma = np.vstack([np.convolve(row, kernel, mode="valid") for row in data])
        bf, bfc, mu, muc, mut, slip = ma
        changes: dict[str, Any] = {}
        v, i = _nanmax_arg(bf)
        if _gt(v, self.peak_brake_force_n):
            changes["peak_brake_force_n"] = v
            changes["slip_at_peak_uncorrected"] = float(slip[i])
        v, i = _nanmax_arg(bfc)
        if _gt(v, self.peak_brake_force_corrected_n):
            changes["peak_brake_force_corrected_n"] = v
            changes["slip_at_peak"] = float(slip[i])
        for name, row in (("peak_mu", mu), ("peak_mu_corrected", muc), ("peak_mu_tire", mut)):
            v, _ = _nanmax_arg(row)
            if _gt(v, getattr(self, name)):
                changes[name] = v
        v, _ = _nanmax_arg(block[5])
        if _gt(v, self.max_slip):
            changes["max_slip"] = v
        return replace(new, **changes)

    @property
    def reported_slip_at_peak(self) -> float:
        if math.isfinite(self.peak_brake_force_corrected_n):
            return self.slip_at_peak
        return self.slip_at_peak_uncorrected
