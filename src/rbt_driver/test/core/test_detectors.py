"""Steady-speed window and peak tracker: analytic references, block-split invariance."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from rbt_driver.core.detectors import PeakTracker, SteadyWindow
from rbt_driver.core.types import EstimateObs

MS = 1_000_000


def test_slope_of_a_ramp_is_exact() -> None:
    w = SteadyWindow()
    for k in range(40):
        w = w.add(k * 10 * MS, 2.0 + 3.5 * k * 0.01, window_s=0.3)
    # least squares on exact linear data: the slope to rounding error
    assert abs(w.slope_rad_s2() - 3.5) < 1e-9
    # only the last 0.3 s are kept (31 points at 10 ms, both ends included)
    assert abs(w.span_s() - 0.3) < 1e-12


def test_quantised_constant_speed_is_steady_and_a_spin_up_is_not() -> None:
    rng = np.random.default_rng(1)
    q = 2 * math.pi / 4096 / 0.01  # one encoder count per 10 ms block = 0.153 rad/s
    w = SteadyWindow()
    for k in range(31):
        w = w.add(k * 10 * MS, 12.7 + q * rng.integers(-1, 2), window_s=0.3)
    # +/- 1 count of quantisation over 0.3 s gives a slope sigma of ~0.3 rad/s^2 < 1 rad/s^2
    assert w.steady(0.3, 1.0, 5.0)
    assert not w.steady(0.3, 1.0, 13.0)  # below the required speed
    s = SteadyWindow()
    for k in range(31):
        t = k * 0.01
        s = s.add(k * 10 * MS, 12.727 * (1 - math.exp(-(t + 0.3) / 0.143)), window_s=0.3)
    # 0.3-0.6 s into the paper's spin-up the acceleration is still 10 to 1.3 rad/s^2
    assert not s.steady(0.3, 1.0, 5.0)


def test_short_window_is_not_steady() -> None:
    w = SteadyWindow().add(0, 10.0, 0.3).add(10 * MS, 10.0, 0.3).add(20 * MS, 10.0, 0.3)
    assert not w.steady(0.3, 1.0, 1.0)


def _obs(t0: int, bf: np.ndarray, slip: np.ndarray) -> EstimateObs:
    return EstimateObs(t_ns=t0, stamp_ns=t0, sample_period_s=0.001, slip=slip, brake_force_n=bf,
                       brake_force_corrected_n=bf * 0.9, mu=bf / 4675.0, mu_corrected=bf * 0.9 / 4675.0,
                       mu_tire=bf / 5350.4)


def _feed(tr: PeakTracker, bf: np.ndarray, slip: np.ndarray, cuts: list[int]) -> PeakTracker:
    edges = [0, *sorted(set(cuts)), bf.shape[0]]
    for a, b in itertools.pairwise(edges):
        if b > a:
            tr = tr.update(_obs(a * MS, bf[a:b], slip[a:b]))
    return tr


def test_triangle_peak_with_moving_average() -> None:
    # a triangle 0 -> 3000 N over 100 samples and back: the 5-sample average peaks at the apex
    # window: mean of 3000 - 30*[2,1,0,1,2] = 3000 - 30*6/5 = 2964 N
    up = np.linspace(0.0, 3000.0, 101)
    bf = np.concatenate([up, up[-2::-1]])
    slip = np.linspace(0.0, 0.4, bf.shape[0])
    tr = _feed(PeakTracker(5), bf, slip, [10 * k for k in range(1, 20)])
    assert abs(tr.peak_brake_force_n - 2964.0) < 1e-9
    assert abs(tr.peak_brake_force_corrected_n - 0.9 * 2964.0) < 1e-9
    assert abs(tr.slip_at_peak - slip[100]) < 1e-12  # window centred on the apex sample
    assert abs(tr.max_slip - 0.4) < 1e-12
    assert tr.samples == bf.shape[0]


def test_all_nan_corrected_values_fall_back_to_the_uncorrected_peak() -> None:
    bf = np.array([0.0, 100.0, 200.0, 100.0, 0.0])
    obs = EstimateObs(0, 0, 0.001, np.array([0.0, 0.1, 0.2, 0.3, 0.4]), bf, np.full(5, np.nan),
                      bf / 4675.0, np.full(5, np.nan), np.full(5, np.nan))
    tr = PeakTracker(1).update(obs)
    assert math.isnan(tr.peak_brake_force_corrected_n)
    assert tr.peak_brake_force_n == 200.0
    assert tr.reported_slip_at_peak == 0.2


@settings(max_examples=60, deadline=None)
@given(cuts=st.lists(st.integers(min_value=1, max_value=299), max_size=30), window=st.integers(1, 12),
       seed=st.integers(0, 2**16))
def test_peaks_do_not_depend_on_the_block_split(cuts: list[int], window: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    bf = 3000.0 * np.sin(np.linspace(0, math.pi, 300)) + rng.normal(0.0, 20.0, 300)
    slip = np.linspace(0.0, 1.0, 300)
    one = _feed(PeakTracker(window), bf, slip, [])
    split = _feed(PeakTracker(window), bf, slip, cuts)
    for name in ("peak_brake_force_n", "peak_brake_force_corrected_n", "peak_mu", "peak_mu_corrected",
                 "peak_mu_tire", "slip_at_peak", "max_slip"):
        assert math.isclose(getattr(one, name), getattr(split, name), rel_tol=1e-12, abs_tol=1e-12), name
