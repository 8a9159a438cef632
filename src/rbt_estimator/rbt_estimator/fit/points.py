"""Brake-test windows and mu-slip points from per-sample estimator output.

Two normalisations (docs/model.md E9), corrected and uncorrected:

* braking efficiency ``mu = F / W`` (what a tester's verdict uses), ``mu_corrected``;
* tire-surface friction ``mu_tire = F / N`` with ``N = W / cos(beta/2)`` (what a tire model is
  fitted on), ``mu_tire_uncorrected``.

Tests come from ``cell/state`` (each TESTING interval) or, without it, by detection: with the wheel
on turning rollers, after a quiet stretch (slip and brake force at their rolling level), the brake
force rising above ``baseline + max(k sigma, fraction W)`` marks the onset; the test ends when
the wheel leaves, the rollers stop, the force falls back to the baseline for a while, or the data end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rbt_estimator.core.types import (
    STATUS_GAP,
    STATUS_INVALID_INPUT,
    STATUS_LOW_SPEED,
    STATUS_NEGATIVE_SPEED,
    STATUS_NOT_CALIBRATED,
    STATUS_SATURATED,
    STATUS_SENSOR_TIMEOUT,
    STATUS_STREAM_MISSING,
    STATUS_WARMUP,
)
from rbt_estimator.fit.bagio import STATE_TESTING, CellStateEvent

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
UIntArray = npt.NDArray[np.uint32]

#: samples with these flags are not mu-slip points (NOT_CALIBRATED only voids the corrected values)
BAD_POINT_FLAGS = (STATUS_GAP | STATUS_INVALID_INPUT | STATUS_LOW_SPEED | STATUS_NEGATIVE_SPEED | STATUS_SATURATED
                   | STATUS_SENSOR_TIMEOUT | STATUS_STREAM_MISSING | STATUS_WARMUP)
_ = STATUS_NOT_CALIBRATED
#: end reason of a test whose data end inside it (no stop transition, no release)
END_OF_DATA = "end of data"
#: the driver's test modes as its TESTING transition names them ("test T started (<mode> mode)")
TEST_MODES = ("inspection", "tire-modelling")


@dataclass(frozen=True)
class DetectionConfig:
    """Brake-onset detection without cell/state (SI units; validated)."""

    quiet_s: float = 0.2  # quiet stretch before an onset (wheel on, slip and force at rolling level)
    quiet_max_slip: float = 0.02  # [-]
    onset_sigmas: float = 10.0  # force threshold above baseline, in load-cell sigmas (brake force units)
    onset_fraction_of_w: float = 0.02  # ... or this fraction of W, whichever is larger
    sustain_s: float = 0.02  # the force must stay above the threshold this long
    release_s: float = 0.2  # force back below the threshold this long ends the test
    min_test_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("quiet_s", "quiet_max_slip", "onset_sigmas", "onset_fraction_of_w", "sustain_s", "release_s",
                     "min_test_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 100.0):
                raise ValueError(f"detection.{name} = {v!r}: must be in [0, 100]")


@dataclass(frozen=True)
class Series:
    """Per-sample values on one grid (the estimator's), for one station."""

    t_s: FloatArray  # from the first sample [s]
    t0_ns: int
    slip: FloatArray
    brake_force_n: FloatArray
    brake_force_corrected_n: FloatArray
    roller_omega_rad_s: FloatArray
    idler_omega_rad_s: FloatArray
    roller_alpha_rad_s2: FloatArray
    status: UIntArray
    wheel_present: BoolArray
    wheel_load_n: float
    normal_force_n: float
    inertia_jc_kg_m2: float

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def mu(self) -> FloatArray:
        return self.brake_force_n / self.wheel_load_n

    @property
    def mu_corrected(self) -> FloatArray:
        return self.brake_force_corrected_n / self.wheel_load_n

    @property
    def mu_tire(self) -> FloatArray:
        return self.brake_force_corrected_n / self.normal_force_n

    @property
    def mu_tire_uncorrected(self) -> FloatArray:
        return self.brake_force_n / self.normal_force_n


@dataclass(frozen=True)
class TestWindow:
    """One brake test: samples [start, stop) of the series."""

    test_id: str
    start: int
    stop: int
    source: str  # "cell/state" or "detected"
    reason: str = ""
    #: the CellState the TESTING interval ended in (None: detected window, or the data ended first)
    end_state: int | None = None
    #: unique key of the test in a report (set by the pipeline; test ids may repeat)
    key: str = ""
    #: the driver's test mode from the TESTING transition's reason ("inspection", "tire-modelling";
    #: "" unknown, e.g. a detected window)
    mode: str = ""
    #: the vehicle and tire the test's start_test request named (the TESTING transition's
    #: CellState; '' = unknown: not given, or a detected window)
    vehicle_id: str = ""
    tire_id: str = ""


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    m = np.concatenate(([False], mask.astype(bool), [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def windows_from_states(series: Series, states: list[CellStateEvent], prefix: str) -> list[TestWindow]:
    """Each TESTING interval of cell/state (to the next transition or the end of the data)."""
    t_ns = series.t0_ns + np.round(series.t_s * 1e9)
    out: list[TestWindow] = []
    ev = sorted(states, key=lambda e: e.stamp_ns)
    for i, e in enumerate(ev):
        if e.state != STATE_TESTING:
            continue
        end_ns = ev[i + 1].stamp_ns if i + 1 < len(ev) else math.inf
        a = int(np.searchsorted(t_ns, e.stamp_ns, side="left"))
        b = int(np.searchsorted(t_ns, end_ns, side="left")) if math.isfinite(end_ns) else len(t_ns)
        reason = ev[i + 1].reason if i + 1 < len(ev) else END_OF_DATA
        end_state = ev[i + 1].state if i + 1 < len(ev) else None
        mode = next((m for m in TEST_MODES if f"({m} mode)" in e.reason), "")
        if b > a:
            out.append(TestWindow(e.test_id or f"{prefix}-{len(out) + 1}", a, b, "cell/state", reason, end_state,
                                  mode=mode, vehicle_id=e.vehicle_id, tire_id=e.tire_id))
    return out


def detect_windows(series: Series, prefix: str, sigma_force_n: float, cfg: DetectionConfig | None = None
                   ) -> list[TestWindow]:
    """Brake tests by detection (see the module doc)."""
    c = cfg or DetectionConfig()
    n = len(series)
    if n < 3:
        return []
    dt = float(np.median(np.diff(series.t_s)))
    fc = series.brake_force_corrected_n
    # the corrected force when Jc is known (the roller's inertia force is not a brake onset)
    f = np.where(np.isfinite(fc), fc, np.nan_to_num(series.brake_force_n, nan=0.0))
    rolling = series.wheel_present & (series.roller_omega_rad_s > 0.5)
    slip = np.nan_to_num(series.slip, nan=1.0)
    thr_abs = max(c.onset_sigmas * sigma_force_n, c.onset_fraction_of_w * series.wheel_load_n)
    n_quiet = max(1, round(c.quiet_s / dt))
    n_sus = max(1, round(c.sustain_s / dt))
    n_rel = max(1, round(c.release_s / dt))
    quiet = rolling & (np.abs(slip) < c.quiet_max_slip)
    # baseline at k: mean force over the n_quiet samples before k, valid when they were all quiet
    csum = np.concatenate(([0.0], np.cumsum(f)))
    qsum = np.concatenate(([0], np.cumsum(quiet.astype(np.int64))))
    k = np.arange(n)
    lo = np.maximum(k - n_quiet, 0)
    base = (csum[k] - csum[lo]) / np.maximum(k - lo, 1)
    quiet_before = ((qsum[k] - qsum[lo]) == n_quiet) & (k >= n_quiet)
    above_local = quiet_before & (f > base + thr_abs)
    out: list[TestWindow] = []
    i = 0
    while i < n:
        cand = np.flatnonzero(above_local[i:]) + i
        onset = -1
        for kk in cand.tolist():
            if np.all(f[kk : kk + n_sus] > base[kk] + thr_abs) and kk + n_sus <= n:
                onset = kk
                break
        if onset < 0:
            break
        b0 = float(base[onset])
        above = f > b0 + thr_abs
        # refine the onset back to where the force left the baseline (3 sigma)
        lows = np.flatnonzero(f[onset - n_quiet : onset] <= b0 + 3.0 * max(sigma_force_n, 1e-9))
        start = onset - n_quiet + int(lows[-1]) + 1 if len(lows) else onset
        # end: wheel leaves or rollers stop, or force below threshold for release_s
        stop = n
        reason = END_OF_DATA
        gone = np.flatnonzero(~rolling[onset:])
        if len(gone):
            stop = onset + int(gone[0])
            reason = "wheel left or rollers stopped"
        rel = (~above[onset:stop]).astype(np.int64)
        if len(rel) >= n_rel:
            run = np.convolve(rel, np.ones(n_rel, dtype=np.int64), mode="valid")
            hit = np.flatnonzero(run >= n_rel)
            if len(hit) and onset + int(hit[0]) < stop:
                stop = onset + int(hit[0])
                reason = "brake released"
        if (stop - start) * dt >= c.min_test_s:
            out.append(TestWindow(f"{prefix}-{len(out) + 1}", start, stop, "detected", reason))
        i = max(stop, onset + 1)
    return out


@dataclass(frozen=True)
class MuSlipPoints:
    """The mu-slip points of one test (valid samples only)."""

    t_s: FloatArray
    slip: FloatArray
    mu: FloatArray  # F / W uncorrected
    mu_corrected: FloatArray  # F / W corrected (NaN without Jc)
    mu_tire: FloatArray  # F / N corrected
    mu_tire_uncorrected: FloatArray  # F / N uncorrected

    def __len__(self) -> int:
        return len(self.slip)


def extract_points(series: Series, w: TestWindow, max_slip: float = 1.05) -> MuSlipPoints:
    """Valid samples of the window with a finite slip in [-0.01, max_slip]."""
    sl = slice(w.start, w.stop)
    ok = ((series.status[sl] & BAD_POINT_FLAGS) == 0) & np.isfinite(series.slip[sl])
    ok &= (series.slip[sl] >= -0.01) & (series.slip[sl] <= max_slip) & np.isfinite(series.brake_force_n[sl])
    return MuSlipPoints(series.t_s[sl][ok], series.slip[sl][ok], series.mu[sl][ok], series.mu_corrected[sl][ok],
                        series.mu_tire[sl][ok], series.mu_tire_uncorrected[sl][ok])
