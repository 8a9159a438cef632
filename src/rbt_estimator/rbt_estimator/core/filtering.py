"""Stepping the estimator's Kalman filters over aligned samples (the designs are in `lti`).

`design` builds the roller filter (drive or kinematic model, with the motor-event transient)
and the idler filter for a sample period and encoder resolutions. `run_filter` runs one of them
over measurement columns: it (re)starts at flagged samples, holds the last valid measurement
over invalid ones, and after a motor event switches to the event transient's tabulated
time-varying gains until the covariance is back at the steady state.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from rbt_estimator.core import lti
from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.types import BoolArray, FloatArray, IntArray


@dataclass(frozen=True)
class FilterState:
    """A designed filter and where it stands in the record."""

    filt: lti.SteadyStateFilter
    z: npt.NDArray[np.complex128] | None = None  # None: (re)start at the next sample
    since_start: int = 0
    hold: tuple[float, ...] = ()  # last valid measurement vector (held over invalid samples)
    transient: lti.EventTransient | None = None  # gains after a motor event (roller filter)
    tv: int = -1  # transient index of the next sample (-1: steady state, modal state z)
    x_tv: tuple[float, ...] = ()  # state of the last sample while in a transient


@functools.lru_cache(maxsize=32)
def design(config: EstimatorConfig, period_s: float, cpr_roller: int,
           cpr_idler: int) -> tuple[FilterState, FilterState]:
    """(roller filter, idler filter) for a sample period and encoder resolutions (0: speed-only)."""
    def angle_var(cpr: int) -> float:
        if cpr > 0:
            q = 2.0 * math.pi / cpr
            return q * q / 12.0
        return (config.speed_sigma_rad_s * period_s) ** 2  # speed-only: integrated noise (approx.)

    tv = (config.load_cell_sigma_n * config.lever_arm_m) ** 2
    if config.use_drive_model:
        m = lti.drive_model(period_s, angle_var(cpr_roller), tv, config.drive_inertia_kg_m2,
                            config.q_drive_nm2_s3, config.q_load_nm2_s, config.drive_damping_nm_s_rad)
    else:
        m = lti.kinematic_model(period_s, angle_var(cpr_roller), tv, config.q_snap_rad2_s7, config.q_load_nm2_s)
    mi = lti.speed_model(period_s, angle_var(cpr_idler), config.q_idler_jerk_rad2_s5)
    filt = lti.SteadyStateFilter.design(m)
    # a motor event steps the drive torque (drive model) or the acceleration (kinematic model), and
    # the load-cell torque U (the gearbox reaction loses the motor's share): process-noise impulse
    # on that state, its rate and U
    step_sigma = config.event_drive_sigma_nm if config.use_drive_model else config.event_alpha_sigma_rad_s2
    impulse = [0.0, 0.0, step_sigma**2, (step_sigma / config.event_rate_time_s) ** 2,
               config.event_drive_sigma_nm**2]
    tr = lti.EventTransient.design(filt, impulse)
    return FilterState(filt, transient=tr), FilterState(lti.SteadyStateFilter.design(mi))


def off_config(config: EstimatorConfig) -> EstimatorConfig | None:
    """The drive-off model's configuration (no torque-speed slope: the motor is off), or None when
    it equals the drive-on model (kinematic filter, or an identified slope of 0)."""
    if not config.use_drive_model or config.drive_damping_nm_s_rad == 0.0:
        return None
    return config.replace(drive_damping_nm_s_rad=0.0)


def _fill_invalid(col: FloatArray, first_val: float) -> FloatArray:
    """Hold the last valid value over non-finite samples (first_val before the first valid one)."""
    bad = ~np.isfinite(col)
    if not bad.any():
        return col
    idx = np.maximum.accumulate(np.where(bad, -1, np.arange(len(bad))))
    return np.where(idx >= 0, col[np.maximum(idx, 0)], first_val)


def _modal_to_state(filt: lti.SteadyStateFilter, z: npt.NDArray[np.complex128]) -> tuple[float, ...]:
    """x = Re(V z) in plain Python (fixed summation order)."""
    V = filt.V.tolist()
    zz = z.tolist()
    out = []
    for row in V:
        acc = 0.0
        for v, zj in zip(row, zz, strict=True):
            acc += (v * zj).real
        out.append(acc)
    return tuple(out)


def state_to_modal(filt: lti.SteadyStateFilter, x: Sequence[float]) -> npt.NDArray[np.complex128]:
    """z = V^-1 x in plain Python (fixed summation order)."""
    out = []
    for row in filt.Vinv.tolist():
        acc = 0j
        for v, xj in zip(row, x, strict=True):
            acc += v * xj
        out.append(acc)
    return np.array(out, dtype=np.complex128)


def run_filter(f: FilterState, y: Sequence[FloatArray], x0_of: tuple[float, ...], restart: BoolArray,
               event: BoolArray | None = None) -> tuple[FilterState, FloatArray, IntArray, IntArray]:
    """Filter measurement columns y (m arrays of n) with restarts and motor events (roller filter).

    Returns the filter, states, samples-since-start and the transient index per sample."""
    n = len(y[0])
    nx = f.filt.model.A.shape[0]
    restarts = np.flatnonzero(restart).tolist()
    events = np.flatnonzero(event).tolist() if event is not None and f.transient is not None else []
    # the common case is one piece: the states are then the filter's own array
    cuts = [0, n] if not restarts or restarts == [0] else [0, *restarts, n]
    simple = len(cuts) == 2 and not events and f.tv < 0
    xs: FloatArray | None = None if simple else np.empty((n, nx), order="F")
    since = np.empty(n, dtype=np.int64)
    tvi = np.full(n, -1, dtype=np.int64)
    inner = set(restarts)  # pieces that start with a restart
    cur = f
    for a, b in itertools.pairwise(cuts):
        if b <= a:
            continue
        # hold the last valid measurement over invalid ones (flagged outputs)
        hold = cur.hold if cur.hold and (cur.z is not None or cur.tv >= 0) and a not in inner else None
        yy = []
        for col_i, col in enumerate(y):
            c = col[a:b]
            if hold is not None:
                first_val = hold[col_i]
            else:
                good = np.flatnonzero(np.isfinite(c))
                first_val = float(c[good[0]]) if len(good) else 0.0
            yy.append(_fill_invalid(c, first_val))
        z = cur.z
        since0 = cur.since_start
        tv, x_tv = cur.tv, cur.x_tv
        started = False
        if (z is None and tv < 0) or a in inner or (a == 0 and restart[0]):
            x0 = np.array(x0_of, dtype=np.float64)
            x0[0] = yy[0][0] - x0[1] * f.filt.model.A[0, 1]
            x0 = _init_state(f, np.array([c[0] for c in yy]), x0)
            z = f.filt.initial_modal_state(x0)
            since0 = 0
            tv, x_tv = -1, ()
            started = True  # an event at a (re)start sample changes nothing: the filter starts fresh
        tr = f.transient
        ev = [e - a for e in events if a <= e < b and not (started and e == a)]
        pos, m = 0, b - a
        while pos < m:
            nxt = next((e for e in ev if e > pos), m)
            if tr is not None and pos in ev:  # motor event: impulse on the drive states
                if tv < 0:
                    assert z is not None
                    x_tv = _modal_to_state(f.filt, z)
                tv = 0
            if tr is not None and tv >= 0:
                end = min(nxt, pos + tr.samples - tv)
                x = lti.transient_filter(tr, x_tv, tv, [c[pos:end] for c in yy])
                tvi[a + pos:a + end] = tv + np.arange(end - pos)
                tv += end - pos
                x_tv = tuple(float(v) for v in x[-1])
                if tv >= tr.samples:  # covariance back at the steady state: constant gain again
                    z = state_to_modal(f.filt, x_tv)
                    tv, x_tv = -1, ()
            else:
                assert z is not None
                end = nxt
                x, z = f.filt.run_columns(yy if end - pos == m else [c[pos:end] for c in yy], z)
            if xs is None:
                xs = x
            else:
                xs[a + pos:a + end] = x
            pos = end
        since[a:b] = since0 + np.arange(b - a)
        cur = replace(cur, z=z if tv < 0 else None, since_start=since0 + (b - a),
                      hold=tuple(float(c[-1]) for c in yy), tv=tv, x_tv=x_tv)
    assert xs is not None
    return cur, xs, since, tvi


def _init_state(f: FilterState, y0: FloatArray, x0: FloatArray) -> FloatArray:
    """Initial state: measured components from y0 (angle, load torque), speed guess, zero accel."""
    H = f.filt.model.H
    out = x0.copy()
    for row in range(H.shape[0]):
        col = int(np.argmax(H[row]))
        if col != 0:
            out[col] = y0[row]
    if H.shape[0] == 2 and f.filt.model.C[1, 2] != 0.0 and f.filt.model.C[1, 4] != 0.0:
        # drive model: T0 - b omega = U (zero acceleration), b = -C[1,1] / C[1,2] the torque-speed slope
        out[2] = y0[1] - f.filt.model.C[1, 1] / f.filt.model.C[1, 2] * out[1]
    return out
