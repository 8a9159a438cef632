"""Sensor models applied block-wise to the true signals on the DAQ grid (numpy, seeded).

* Encoder: cumulative counts ``floor(theta cpr / 2 pi + phase)`` with a random initial phase
  (the encoder does not start on a count edge) and optional sampling-instant jitter
  (``theta(t_k + d_k) ~ theta + omega d_k``); speed from the count difference to the previous
  sample, ``2 pi (c_k - c_{k-1}) / (cpr T)`` (a backward difference: the mean speed over the last
  period, i.e. delayed by T/2). The very first sample reports 0 rad/s.
* Load cell: optional first-order low-pass (exact discretisation), + bias + Gaussian noise,
  ADC quantisation to the cell's ``load_cell_resolution_n``, saturation to its
  [load_cell_range_min_n, load_cell_range_max_n].
* Wheel switch: the true presence delayed by ``delay_s``.

Random streams are drawn sample by sample in order, so results do not depend on the block size.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from rbt_sim_plant.core.params import EncoderParams, LoadCellParams

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

TWO_PI = 2.0 * math.pi


class Encoder:
    """An incremental encoder of ``counts_per_rev`` (cell configuration) with the plant's jitter."""

    def __init__(self, counts_per_rev: int, p: EncoderParams, period_s: float, rng: np.random.Generator) -> None:
        self._cpr = counts_per_rev
        self._jitter = p.timing_jitter_s
        self._period = period_s
        self._rng = rng
        self._phase = float(rng.uniform(0.0, 1.0))
        self._last: int | None = None

    def sample(self, theta_rad: F64, omega_rad_s: F64) -> tuple[I64, F64]:
        x = theta_rad
        if self._jitter > 0.0:
            x = x + omega_rad_s * (self._jitter * self._rng.standard_normal(x.shape[0]))
        counts = np.floor(x * (self._cpr / TWO_PI) + self._phase).astype(np.int64)
        prev = np.empty_like(counts)
        prev[1:] = counts[:-1]
        prev[0] = counts[0] if self._last is None else self._last
        self._last = int(counts[-1])
        omega = (counts - prev).astype(np.float64) * (TWO_PI / (self._cpr * self._period))
        return counts, omega


class LoadCell:
    """The load cell: range, ADC step and amplifier low-pass of the cell configuration (configured
    settings), noise and bias of the plant."""

    def __init__(self, p: LoadCellParams, range_n: tuple[float, float], resolution_n: float, period_s: float,
                 rng: np.random.Generator, *, lowpass_cutoff_hz: float = 0.0) -> None:
        self._p = p
        self._range_min_n, self._range_max_n = range_n
        self._resolution_n = resolution_n
        self._rng = rng
        self._alpha = 1.0 - math.exp(-TWO_PI * lowpass_cutoff_hz * period_s) if lowpass_cutoff_hz > 0 else 1.0
        self._y: float | None = None

    def sample(self, force_n: F64) -> F64:
        p = self._p
        x = force_n
        if self._alpha < 1.0:
            y = np.empty_like(x)
            state = float(x[0]) if self._y is None else self._y
            a = self._alpha
            for i, xi in enumerate(x.tolist()):
                state += a * (xi - state)
                y[i] = state
            self._y = state
            x = y
        out = x + p.bias_n
        if p.noise_sigma_n > 0.0:
            out = out + p.noise_sigma_n * self._rng.standard_normal(x.shape[0])
        res = self._resolution_n
        if res > 0.0:
            out = np.round(out / res) * res
        return np.clip(out, self._range_min_n, self._range_max_n)
