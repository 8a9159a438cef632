"""The estimator core: one block-streaming `step` for the live node and for offline processing.

    state = initial_state(config, jc)
    state, estimates = step(state, block)      # block: SpeedBlock | ForceBlock | PresenceSample

Blocks of the three sensor streams may arrive in any interleaving; `step` aligns them on time
stamps (the roller encoder defines the estimator grid; the load cell and the idler are linearly
interpolated onto it, which also resamples streams of other rates), detects index gaps,
duplicates and out-of-order blocks, and emits estimates for every roller sample whose partners
have arrived (or whose partner stream has timed out). The filter is the constant-gain Kalman
filter of `lti` (causal). Offline, `smooth` runs the steady-state RTS smoother over the filtered
states of the same run (zero-phase). `run_batch` = `step` over a whole record.

State objects are immutable (frozen dataclasses holding arrays that are never written), so
`step` is a pure function; `Estimator` is the stateful wrapper.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np
import numpy.typing as npt

from rbt_estimator.core import lti
from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.errors import InputError
from rbt_estimator.core.inertia import InertiaSamples
from rbt_estimator.core.types import (
    IDLER,
    ROLLER,
    STATUS_DUPLICATE,
    STATUS_GAP,
    STATUS_INVALID_INPUT,
    STATUS_LOW_SPEED,
    STATUS_NEGATIVE_SPEED,
    STATUS_NOT_CALIBRATED,
    STATUS_OUT_OF_ORDER,
    STATUS_SATURATED,
    STATUS_SENSOR_TIMEOUT,
    STATUS_STREAM_MISSING,
    STATUS_WARMUP,
    EstimateBlock,
    ForceBlock,
    MotorEvent,
    PresenceSample,
    SpeedBlock,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
UIntArray = npt.NDArray[np.uint32]
BoolArray = npt.NDArray[np.bool_]

_RESET = np.uint32(1 << 31)  # internal: the filter restarts at this sample (stripped from outputs)
_PUBLIC_MASK = np.uint32((1 << 31) - 1)
_MAX_GAP_RECORDS = 32
_NS = 1_000_000_000
_EMPTY_F = np.zeros(0)
_EMPTY_I = np.zeros(0, dtype=np.int64)
_EMPTY_U = np.zeros(0, dtype=np.uint32)


@dataclass(frozen=True)
class _Stream:
    """Pending samples of one sensor stream (arrays never written in place)."""

    next_index: int | None = None
    period_s: float = 0.0
    last_t_ns: int | None = None
    # pending samples (roller) / interpolation window (others)
    t_ns: IntArray = field(default_factory=lambda: _EMPTY_I)
    value: FloatArray = field(default_factory=lambda: _EMPTY_F)  # angle [rad] or force [N]
    omega: FloatArray = field(default_factory=lambda: _EMPTY_F)  # measured speed [rad/s] (speed streams)
    flags: UIntArray = field(default_factory=lambda: _EMPTY_U)
    pending_flags: int = 0  # to put on the next sample (duplicates, out of order)
    gaps: tuple[tuple[int, int], ...] = ()  # recent missing index ranges [a, b)
    last_value: float = math.nan  # last received value (gap bridging)
    last_omega: float = math.nan
    count0: int | None = None  # first encoder count (angles are relative to it)
    counts_per_rev: int = 0


@dataclass(frozen=True)
class _Filter:
    filt: lti.SteadyStateFilter
    z: npt.NDArray[np.complex128] | None = None  # None: (re)start at the next sample
    since_start: int = 0
    hold: tuple[float, ...] = ()  # last valid measurement vector (held over invalid samples)
    transient: lti.EventTransient | None = None  # gains after a motor event (roller filter)
    tv: int = -1  # transient index of the next sample (-1: steady state, modal state z)
    x_tv: tuple[float, ...] = ()  # state of the last sample while in a transient


@dataclass(frozen=True)
class EstimatorState:
    config: EstimatorConfig
    inertia_jc_kg_m2: float
    roller: _Stream = field(default_factory=_Stream)
    idler: _Stream = field(default_factory=_Stream)
    force: _Stream = field(default_factory=_Stream)
    presence: tuple[tuple[int, bool], ...] = ()  # wheel-switch events (stamp, present), time ordered
    motor: tuple[tuple[int, bool], ...] = ()  # pending motor events (stamp, enabled), time ordered
    motor_on: bool | None = None  # motor state after the last applied event (None: unknown)
    roller_filter: _Filter | None = None
    idler_filter: _Filter | None = None
    design_key: tuple[float, int, int] | None = None
    segment: int = -1
    emitted_index: int | None = None


def initial_state(config: EstimatorConfig, inertia_jc_kg_m2: float = math.nan) -> EstimatorState:
    """State before any sample; Jc NaN means not calibrated (corrected values NaN)."""
    return EstimatorState(config, float(inertia_jc_kg_m2))


def with_inertia(state: EstimatorState, inertia_jc_kg_m2: float) -> EstimatorState:
    """Use a new Jc from the next sample on."""
    return replace(state, inertia_jc_kg_m2=float(inertia_jc_kg_m2))


# ----------------------------------------------------------------------------------- ingestion
def _times(stamp_ns: int, n: int, period_s: float) -> IntArray:
    return stamp_ns + np.round(np.arange(n) * (period_s * _NS)).astype(np.int64)


def _classify_old(s: _Stream, first: int, n: int) -> int:
    for a, b in s.gaps:
        if first < b and first + n > a:
            return STATUS_OUT_OF_ORDER
    return STATUS_DUPLICATE


def _ingest(  # noqa: PLR0917
    s: _Stream, stamp_ns: int, first: int, period_s: float, values: FloatArray, omega: FloatArray,
            flags: UIntArray, bridge_samples: int | None) -> _Stream:
    """Append a block; bridge_samples: roller only (fill gaps up to that length, else restart)."""
    n = len(values)
    if n == 0:
        return s
    t = _times(stamp_ns, n, period_s)
    pending = s.pending_flags
    gaps = s.gaps
    if s.next_index is not None:
        if first + n <= s.next_index:
            return replace(s, pending_flags=pending | _classify_old(s, first, n))
        if first < s.next_index:
            k = s.next_index - first
            pending |= _classify_old(s, first, k)
            t, values, omega, flags, first = t[k:], values[k:], omega[k:], flags[k:], s.next_index
        if s.last_t_ns is not None and t[0] <= s.last_t_ns:
            return replace(s, pending_flags=pending | STATUS_OUT_OF_ORDER)
        flags = flags.copy()
        n_new = len(values)
        if first > s.next_index:
            missing = first - s.next_index
            gaps = (*gaps[-(_MAX_GAP_RECORDS - 1):], (s.next_index, first))
            flags[0] |= STATUS_GAP
            if bridge_samples is not None and s.last_t_ns is not None and math.isfinite(s.last_value):
                if missing <= bridge_samples:
                    # fill the angle linearly (counts are cumulative, so the ends are exact)
                    tt = s.last_t_ns + np.round(np.arange(1, missing + 1) * (period_s * _NS)).astype(np.int64)
                    a0 = s.last_value
                    fill = a0 + (values[0] - a0) * np.arange(1, missing + 1) / (missing + 1)
                    t = np.concatenate((tt, t))
                    values = np.concatenate((fill, values))
                    omega = np.concatenate((np.full(missing, np.nan), omega))
                    flags = np.concatenate((np.full(missing, STATUS_GAP | STATUS_STREAM_MISSING, np.uint32),
                                            flags))
                else:
                    flags[0] |= _RESET
    else:
        flags = flags.copy()
        n_new = len(values)
    if pending:
        flags[0] |= np.uint32(pending)
    end_index = first + n_new
    return replace(s, next_index=end_index, period_s=period_s, last_t_ns=int(t[-1]),
                   t_ns=np.concatenate((s.t_ns, t)), value=np.concatenate((s.value, values)),
                   omega=np.concatenate((s.omega, omega)), flags=np.concatenate((s.flags, flags)),
                   pending_flags=0, gaps=gaps, last_value=float(values[-1]), last_omega=float(omega[-1]))


def _speed_values(s: _Stream, block: SpeedBlock) -> tuple[_Stream, FloatArray, UIntArray]:
    """Angle [rad] relative to the first count (or integrated speed for speed-only sensors)."""
    omega = np.asarray(block.omega_rad_s, dtype=np.float64)
    flags = np.zeros(len(omega), dtype=np.uint32)
    flags[~np.isfinite(omega)] |= STATUS_INVALID_INPUT
    flags[np.isfinite(omega) & (omega < 0.0)] |= STATUS_NEGATIVE_SPEED
    if block.counts_per_rev > 0:
        count = np.asarray(block.count, dtype=np.int64)
        count0 = s.count0 if s.count0 is not None else int(count[0])
        angle = (count - count0).astype(np.float64) * (2.0 * math.pi / block.counts_per_rev)
        return replace(s, count0=count0, counts_per_rev=block.counts_per_rev), angle, flags
    # speed-only sensor: trapezoidal integral of the speed (invalid samples contribute zero)
    w = np.where(np.isfinite(omega), omega, 0.0)
    prev_w = s.last_omega if math.isfinite(s.last_omega) else float(w[0])
    prev_a = s.last_value if math.isfinite(s.last_value) else 0.0
    inc = 0.5 * (np.concatenate(([prev_w], w[:-1])) + w) * block.sample_period_s
    if not math.isfinite(s.last_value):
        inc[0] = 0.0
    return replace(s, counts_per_rev=0), prev_a + np.cumsum(inc), flags


def _ingest_speed(state: EstimatorState, block: SpeedBlock) -> EstimatorState:
    s = state.roller if block.sensor == ROLLER else state.idler
    s, angle, flags = _speed_values(s, block)
    bridge = (round(state.config.max_bridged_gap_s / block.sample_period_s) if block.sensor == ROLLER else None)
    s = _ingest(s, block.stamp_ns, block.first_index, block.sample_period_s, angle,
                np.asarray(block.omega_rad_s, dtype=np.float64), flags, bridge)
    return replace(state, roller=s) if block.sensor == ROLLER else replace(state, idler=s)


def _ingest_force(state: EstimatorState, block: ForceBlock) -> EstimatorState:
    f = np.asarray(block.force_n, dtype=np.float64)
    flags = np.zeros(len(f), dtype=np.uint32)
    flags[~np.isfinite(f)] |= STATUS_INVALID_INPUT
    rng = state.config.load_cell_range_n
    hi = block.range_max_n if math.isfinite(block.range_max_n) else rng
    lo = block.range_min_n if math.isfinite(block.range_min_n) else -rng
    flags[np.isfinite(f) & ((f >= hi) | (f <= lo))] |= STATUS_SATURATED
    s = _ingest(state.force, block.stamp_ns, block.first_index, block.sample_period_s, f, f, flags, None)
    return replace(state, force=s)


# ------------------------------------------------------------------------------------ alignment
def _now_ns(state: EstimatorState) -> int | None:
    ts = [s.last_t_ns for s in (state.roller, state.idler, state.force) if s.last_t_ns is not None]
    return max(ts) if ts else None


def _dead(s: _Stream, now_ns: int, timeout_ns: int, t_first_ns: int) -> bool:
    if s.last_t_ns is None:
        return now_ns - t_first_ns > timeout_ns
    return now_ns - s.last_t_ns > timeout_ns


def _interp(s: _Stream, t: IntArray, dead: bool) -> tuple[FloatArray, UIntArray]:
    """Values and flags of stream s at times t (NaN + flags where it has no data)."""
    n = len(t)
    flags = np.zeros(n, dtype=np.uint32)
    if len(s.t_ns) == 0:
        flags |= STATUS_STREAM_MISSING | (STATUS_SENSOR_TIMEOUT if dead else 0)
        return np.full(n, np.nan), flags
    ref = s.t_ns[0]
    x = (s.t_ns - ref).astype(np.float64)
    tx = (t - ref).astype(np.float64)
    v = np.interp(tx, x, s.value)
    j = np.clip(np.searchsorted(s.t_ns, t, side="left"), 0, len(s.t_ns) - 1)
    jp = np.clip(j - 1, 0, len(s.t_ns) - 1)
    flags |= s.flags[j] | np.where(s.t_ns[j] == t, np.uint32(0), s.flags[jp])
    outside = (t < s.t_ns[0]) | (t > s.t_ns[-1])
    v[outside] = np.nan
    flags[outside] |= STATUS_STREAM_MISSING | (STATUS_SENSOR_TIMEOUT if dead else 0)
    # a gap in the partner stream: mark interpolated samples inside it
    period_ns = s.period_s * _NS
    if period_ns > 0 and len(s.t_ns) > 1:
        span = s.t_ns[j] - s.t_ns[jp]
        inside = (span > 1.5 * period_ns) & (t != s.t_ns[j]) & ~outside
        flags[inside] |= STATUS_GAP | STATUS_STREAM_MISSING
    bad = (flags & STATUS_INVALID_INPUT) != 0
    v[bad] = np.nan
    return v, flags


def _trim(s: _Stream, t_upto: int) -> _Stream:
    """Drop samples no longer needed for interpolation at times > t_upto (keep one before)."""
    if len(s.t_ns) == 0:
        return s
    k = int(np.searchsorted(s.t_ns, t_upto, side="right")) - 1
    if k <= 0:
        return s
    return replace(s, t_ns=s.t_ns[k:], value=s.value[k:], omega=s.omega[k:], flags=s.flags[k:])


# --------------------------------------------------------------------------------- the filters
@functools.lru_cache(maxsize=32)
def _design(config: EstimatorConfig, period_s: float, cpr_roller: int, cpr_idler: int) -> tuple[_Filter, _Filter]:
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
    return _Filter(filt, transient=tr), _Filter(lti.SteadyStateFilter.design(mi))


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


def _state_to_modal(filt: lti.SteadyStateFilter, x: Sequence[float]) -> npt.NDArray[np.complex128]:
    """z = V^-1 x in plain Python (fixed summation order)."""
    out = []
    for row in filt.Vinv.tolist():
        acc = 0j
        for v, xj in zip(row, x, strict=True):
            acc += v * xj
        out.append(acc)
    return np.array(out, dtype=np.complex128)


def _run_filter(f: _Filter, y: Sequence[FloatArray], x0_of: tuple[float, ...],
                restart: BoolArray, event: BoolArray | None = None) -> tuple[_Filter, FloatArray, IntArray, IntArray]:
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
                    z = _state_to_modal(f.filt, x_tv)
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


def _init_state(f: _Filter, y0: FloatArray, x0: FloatArray) -> FloatArray:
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


# ------------------------------------------------------------------------------------ outputs
def compute_outputs(  # noqa: PLR0917
    config: EstimatorConfig, jc: float, xr: FloatArray, xi: FloatArray,
                    C_roller: FloatArray, flags_in: UIntArray,
                    idler_ok: BoolArray) -> tuple[dict[str, FloatArray], UIntArray]:
    """Per-sample outputs from filter states (shared by the causal and the smoothed path)."""
    flags = flags_in.copy()
    rows = []
    for i in range(C_roller.shape[0]):  # fixed summation order (block-split invariant)
        acc: FloatArray | None = None
        for j in range(C_roller.shape[1]):
            c = float(C_roller[i, j])
            if c == 0.0:  # exact zeros add nothing (the states are finite)
                continue
            term = xr[:, j].copy() if c == 1.0 else xr[:, j] * c
            acc = term if acc is None else np.add(acc, term, out=acc)
        rows.append(acc if acc is not None else np.zeros(len(xr)))
    omega_r, alpha, U = rows[0], rows[1], rows[2]
    omega_i = np.where(idler_ok, xi[:, 1], np.nan)
    rr = config.roller_radius_m
    bf = U / rr
    if math.isfinite(jc):
        bfc = (U - jc * alpha) / rr
    else:
        bfc = np.full(len(U), np.nan)
        flags |= STATUS_NOT_CALIBRATED
    slow = ~(omega_r > config.min_slip_speed_rad_s)
    flags[slow] |= STATUS_LOW_SPEED
    flags[omega_r < -config.min_slip_speed_rad_s] |= STATUS_NEGATIVE_SPEED
    with np.errstate(divide="ignore", invalid="ignore"):
        slip = 1.0 - (config.idler_radius_m * omega_i) / (rr * omega_r)
    slip[slow] = np.nan
    invalid = (flags & STATUS_INVALID_INPUT) != 0
    missing_force = (flags & STATUS_SENSOR_TIMEOUT) != 0
    for arr in (bf, bfc, alpha):
        arr[invalid | missing_force] = np.nan
    W = config.wheel_load_n
    return {"roller_omega_rad_s": omega_r, "idler_omega_rad_s": omega_i, "roller_alpha_rad_s2": alpha,
            "slip": slip, "brake_force_n": bf, "brake_force_corrected_n": bfc, "mu": bf / W,
            "mu_corrected": bfc / W, "mu_tire": bfc / config.normal_force_n}, flags


# --------------------------------------------------------------------------------------- step
def _emit(state: EstimatorState, final: bool) -> tuple[EstimatorState, list[EstimateBlock]]:
    r = state.roller
    if len(r.t_ns) == 0 or state.design_key is None:
        return state, []
    cfg = state.config
    now = _now_ns(state)
    assert now is not None and state.design_key is not None
    timeout_ns = round(cfg.sensor_timeout_s * _NS)
    t0 = int(r.t_ns[0])
    f_dead = final or _dead(state.force, now, timeout_ns, t0)
    i_dead = final or _dead(state.idler, now, timeout_ns, t0)
    horizon = int(r.t_ns[-1])
    if not f_dead and state.force.last_t_ns is not None:
        horizon = min(horizon, state.force.last_t_ns)
    elif not f_dead:
        horizon = t0 - 1
    if not i_dead and state.idler.last_t_ns is not None:
        horizon = min(horizon, state.idler.last_t_ns)
    elif not i_dead:
        horizon = t0 - 1
    k = int(np.searchsorted(r.t_ns, horizon, side="right"))
    if k == 0:
        return state, []
    t = r.t_ns[:k]
    angle = r.value[:k]
    omega_meas = r.omega[:k]
    flags = r.flags[:k].copy()
    fv, ff = _interp(state.force, t, f_dead)
    iv, fi = _interp(state.idler, t, i_dead)
    # the idler's invalid samples only void the slip, not the force outputs
    idler_ok = np.isfinite(iv)
    flags |= ff | (fi & ~np.uint32(STATUS_INVALID_INPUT | STATUS_SATURATED))
    U = fv * cfg.lever_arm_m
    restart = (flags & _RESET) != 0
    rf, ifl = state.roller_filter, state.idler_filter
    assert rf is not None and ifl is not None
    w0 = float(omega_meas[0]) if math.isfinite(float(omega_meas[0])) else 0.0
    nx = rf.filt.model.A.shape[0]
    x0r = tuple([0.0, w0] + [0.0] * (nx - 2))
    event, motor_pending, motor_on = _motor_events_at(state, t)
    rf, xr, since, tvi = _run_filter(rf, (angle, U), x0r, restart, event)
    iw = float(np.nan_to_num(state.idler.omega[0])) if len(state.idler.omega) else 0.0
    ifl, xi, _, _ = _run_filter(ifl, (np.where(idler_ok, iv, np.nan),), (0.0, iw, 0.0), restart)
    flags[since < rf.filt.warmup_samples] |= STATUS_WARMUP
    outs, sample_status = compute_outputs(cfg, state.inertia_jc_kg_m2, xr, xi, rf.filt.model.C, flags, idler_ok)
    wheel = _presence_at(state.presence, t) | (np.abs(np.nan_to_num(xi[:, 1])) > cfg.calib_max_idler_speed_rad_s)
    # split into contiguous blocks at restarts (index jumps)
    first_index = (r.next_index or 0) - len(r.t_ns)
    idx = first_index + np.arange(k)
    cuts = [0, *np.flatnonzero(restart[1:] | (np.diff(idx) != 1)).__add__(1).tolist(), k]
    blocks: list[EstimateBlock] = []
    seg = state.segment
    for a, b in itertools.pairwise(cuts):
        if b <= a:
            continue
        if restart[a] or state.emitted_index is None or (a == 0 and state.segment < 0):
            seg += 1
        sl = slice(a, b)
        blocks.append(EstimateBlock(
            stamp_ns=int(t[a]), first_index=int(idx[a]), sample_period_s=r.period_s, segment=seg,
            roller_omega_rad_s=outs["roller_omega_rad_s"][sl], idler_omega_rad_s=outs["idler_omega_rad_s"][sl],
            roller_alpha_rad_s2=outs["roller_alpha_rad_s2"][sl], slip=outs["slip"][sl],
            brake_force_n=outs["brake_force_n"][sl], brake_force_corrected_n=outs["brake_force_corrected_n"][sl],
            mu=outs["mu"][sl], mu_corrected=outs["mu_corrected"][sl], mu_tire=outs["mu_tire"][sl],
            sample_status=sample_status[sl] & _PUBLIC_MASK, inertia_jc_kg_m2=state.inertia_jc_kg_m2,
            roller_counts_per_rev=state.design_key[1], idler_counts_per_rev=state.design_key[2],
            roller_angle_rad=angle[sl], idler_angle_rad=iv[sl], load_torque_nm=U[sl], wheel_present=wheel[sl],
            roller_state=xr[sl], idler_state=xi[sl], transient_index=tvi[sl]))
    t_last = int(t[-1])
    r2 = replace(r, t_ns=r.t_ns[k:], value=r.value[k:], omega=r.omega[k:], flags=r.flags[k:])
    keep = [e for e in state.presence if e[0] > t_last]
    before = [e for e in state.presence if e[0] <= t_last]
    presence = (*before[-1:], *keep)
    state = replace(state, roller=r2, force=_trim(state.force, t_last), idler=_trim(state.idler, t_last),
                    presence=presence, motor=motor_pending, motor_on=motor_on,
                    roller_filter=rf, idler_filter=ifl, segment=seg, emitted_index=int(idx[-1]))
    return state, blocks


def _motor_events_at(state: EstimatorState, t: IntArray) -> tuple[BoolArray, tuple[tuple[int, bool], ...], bool | None]:
    """Samples of t that motor events apply from, the events still pending, the motor state after.

    Rule: an event applies from the first sample with stamp >= the event's stamp (an event that
    arrives after that sample was emitted applies from the next emitted one). Only changes of the
    motor state are events (a repeated command is not); the first one seen is taken as a change."""
    event = np.zeros(len(t), dtype=bool)
    motor_on = state.motor_on
    if not state.motor:
        return event, (), motor_on
    t_last = int(t[-1])
    for stamp, enabled in state.motor:
        if stamp > t_last:
            break
        if enabled != motor_on:
            event[int(np.searchsorted(t, stamp, side="left"))] = True
        motor_on = enabled
    pending = tuple(e for e in state.motor if e[0] > t_last)
    return event, pending, motor_on


def _presence_at(events: tuple[tuple[int, bool], ...], t: IntArray) -> BoolArray:
    """Wheel switch state at times t (the last event at or before t; before any event: false)."""
    if not events:
        return np.zeros(len(t), dtype=bool)
    ts = np.array([e[0] for e in events], dtype=np.int64)
    vs = np.array([e[1] for e in events], dtype=bool)
    j = np.searchsorted(ts, t, side="right") - 1
    return np.where(j >= 0, vs[np.maximum(j, 0)], False)


Block = SpeedBlock | ForceBlock | PresenceSample | MotorEvent


def step(state: EstimatorState, block: Block) -> tuple[EstimatorState, list[EstimateBlock]]:
    """Feed one block; returns the new state and the estimates that became complete."""
    state = ingest(state, block)
    if isinstance(block, PresenceSample | MotorEvent) or len(block) == 0:
        return state, []
    return _emit(state, final=False)


def ingest(state: EstimatorState, block: Block) -> EstimatorState:
    """Buffer one block without emitting (the batch path: ingest everything, then `flush`)."""
    if isinstance(block, MotorEvent):
        ev = (int(block.stamp_ns), bool(block.enabled))
        # stable in stamp order: two commands with one stamp keep their arrival order
        return replace(state, motor=tuple(sorted((*state.motor, ev), key=lambda e: e[0])))
    if isinstance(block, PresenceSample):
        ev = (int(block.stamp_ns), bool(block.present))
        events = tuple(sorted((*state.presence, ev)))
        return replace(state, presence=events)
    if isinstance(block, SpeedBlock | ForceBlock) and len(block) == 0:
        return state
    if isinstance(block, ForceBlock):
        state = _ingest_force(state, block)
    elif isinstance(block, SpeedBlock):
        state = _ingest_speed(state, block)
        cpr_r, cpr_i = state.roller.counts_per_rev, state.idler.counts_per_rev
        if block.sensor == IDLER and state.design_key is not None and cpr_i != state.design_key[2]:
            state = _redesign(state)
        if block.sensor == ROLLER and (state.design_key is None or
                                       (block.sample_period_s, cpr_r) != state.design_key[:2]):
            state = _redesign(state)
    else:
        raise InputError(f"unsupported block type {type(block).__name__}")
    return state


def _redesign(state: EstimatorState) -> EstimatorState:
    r = state.roller
    if r.period_s <= 0.0:
        return state
    rf, fi = _design(state.config, r.period_s, r.counts_per_rev, state.idler.counts_per_rev or r.counts_per_rev)
    flags = r.flags.copy()
    if len(flags):
        flags[0] |= _RESET
    return replace(state, roller_filter=rf, idler_filter=fi,
                   design_key=(r.period_s, r.counts_per_rev, state.idler.counts_per_rev),
                   roller=replace(r, flags=flags))


def flush(state: EstimatorState) -> tuple[EstimatorState, list[EstimateBlock]]:
    """End of data: emit the remaining roller samples (partners missing -> flagged)."""
    return _emit(state, final=True)


def run_batch(config: EstimatorConfig, blocks: Iterable[Block],
              inertia_jc_kg_m2: float = math.nan, streaming: bool = False) -> list[EstimateBlock]:
    """The causal path over a whole record (what the live node computes).

    streaming=False (batch): contiguous blocks of each stream are merged, ingested, and emitted
    once at the end (`flush`) - the same code as `step`, vectorised over the record.
    streaming=True: `step` block by block, then `flush`. Both give the same estimates as long as
    no stream lags another by more than sensor_timeout_s (a test checks any block split).
    """
    state = initial_state(config, inertia_jc_kg_m2)
    out: list[EstimateBlock] = []
    if streaming:
        for b in blocks:
            state, est = step(state, b)
            out.extend(est)
    else:
        for b in merge_contiguous(blocks):
            state = ingest(state, b)
    state, est = flush(state)
    out.extend(est)
    return out


def merge_contiguous(blocks: Iterable[Block]) -> list[Block]:
    """Per stream, merge runs of blocks that continue each other exactly (index and stamp).

    Output order: wheel-switch samples, then each stream (in order of first appearance) run by
    run. The contiguity test is vectorised over the blocks of a stream (a bag holds ~100 blocks
    per second per stream)."""
    other: list[Block] = []
    streams: dict[str, list[SpeedBlock | ForceBlock]] = {}
    meta: dict[str, list[tuple[int, int, int, float, int]]] = {}
    for b in blocks:
        if isinstance(b, SpeedBlock):
            nb, name, cpr_b = len(b.omega_rad_s), b.sensor, b.counts_per_rev
        elif isinstance(b, ForceBlock):
            nb, name, cpr_b = len(b.force_n), "force", 0
        else:
            other.append(b)
            continue
        if nb:
            if name not in streams:
                streams[name], meta[name] = [], []
            streams[name].append(b)
            meta[name].append((nb, b.first_index, b.stamp_ns, b.sample_period_s, cpr_b))
    out: list[Block] = list(other)
    for name, lst in streams.items():
        speed = name != "force"
        m = meta[name]
        n = np.array([t[0] for t in m], dtype=np.int64)
        first = np.array([t[1] for t in m], dtype=np.int64)
        stamp = np.array([t[2] for t in m], dtype=np.int64)
        period = np.array([t[3] for t in m], dtype=np.float64)
        cpr = np.array([t[4] for t in m], dtype=np.int64)
        # same rule as a block-by-block check: same key, index and stamp continue the previous block
        # (the expected stamp is rounded half to even like Python's round)
        expect = stamp[:-1] + np.rint((n[:-1] * period[:-1]) * _NS).astype(np.int64)
        cont = ((period[1:] == period[:-1]) & (cpr[1:] == cpr[:-1]) & (first[1:] == first[:-1] + n[:-1])
                & (stamp[1:] == expect))
        starts = [0, *(np.flatnonzero(~cont) + 1).tolist(), len(lst)]
        for s0, s1 in itertools.pairwise(starts):
            g0 = lst[s0]
            if s1 - s0 == 1:
                out.append(g0)
            elif speed:
                sb = [x for x in lst[s0:s1] if isinstance(x, SpeedBlock)]
                assert isinstance(g0, SpeedBlock)
                out.append(SpeedBlock(g0.sensor, g0.stamp_ns, g0.first_index, g0.sample_period_s,
                                      np.concatenate([x.omega_rad_s for x in sb]),
                                      np.concatenate([x.count for x in sb]).astype(np.int64), g0.counts_per_rev))
            else:
                fb = [x for x in lst[s0:s1] if isinstance(x, ForceBlock)]
                out.append(ForceBlock(g0.stamp_ns, g0.first_index, g0.sample_period_s,
                                      np.concatenate([x.force_n for x in fb]), fb[0].range_min_n, fb[0].range_max_n))
    return out


class Estimator:
    """Stateful wrapper of `step` (the live node holds one)."""

    def __init__(self, config: EstimatorConfig, inertia_jc_kg_m2: float = math.nan) -> None:
        self.state = initial_state(config, inertia_jc_kg_m2)

    def step(self, block: Block) -> list[EstimateBlock]:
        self.state, est = step(self.state, block)
        return est

    def flush(self) -> list[EstimateBlock]:
        self.state, est = flush(self.state)
        return est

    def set_inertia(self, inertia_jc_kg_m2: float) -> None:
        self.state = with_inertia(self.state, inertia_jc_kg_m2)


# ------------------------------------------------------------------------------ offline helpers
def smooth(config: EstimatorConfig, blocks: Sequence[EstimateBlock],
           inertia_jc_kg_m2: float | None = None) -> list[EstimateBlock]:
    """Zero-phase estimates: steady-state RTS smoother over each filter segment of a causal run."""
    return reestimate(config, blocks, inertia_jc_kg_m2, zero_phase=True)


def reestimate(config: EstimatorConfig, blocks: Sequence[EstimateBlock], inertia_jc_kg_m2: float | None = None,
               zero_phase: bool = True) -> list[EstimateBlock]:
    """Outputs of a causal run recomputed with another Jc, smoothed (zero_phase) or not (causal)."""
    if not blocks:
        return []
    jc = blocks[-1].inertia_jc_kg_m2 if inertia_jc_kg_m2 is None else float(inertia_jc_kg_m2)
    b0 = blocks[0]
    rf, fi = _design(config, b0.sample_period_s, b0.roller_counts_per_rev,
                     b0.idler_counts_per_rev or b0.roller_counts_per_rev)
    out: list[EstimateBlock] = []
    i = 0
    while i < len(blocks):
        j = i
        while j < len(blocks) and blocks[j].segment == blocks[i].segment:
            j += 1
        seg = blocks[i:j]
        xr = np.concatenate([b.roller_state for b in seg])
        xi = np.concatenate([b.idler_state for b in seg])
        tvi = np.concatenate([b.transient_index if len(b.transient_index) == len(b)
                              else np.full(len(b), -1, dtype=np.int64) for b in seg])
        if zero_phase:
            xr = _smooth_roller(rf, xr, tvi)
            xi = fi.filt.smooth(xi) if np.all(np.isfinite(xi)) else xi
        # flags that depend on the outputs are recomputed; the smoother has no warm-up
        clear = STATUS_NOT_CALIBRATED | STATUS_LOW_SPEED | (STATUS_WARMUP if zero_phase else 0)
        flags = np.concatenate([b.sample_status for b in seg]) & ~np.uint32(clear)
        idler_ok = np.isfinite(np.concatenate([b.idler_omega_rad_s for b in seg]))
        outs, new_flags = compute_outputs(config, jc, xr, xi, rf.filt.model.C, flags, idler_ok)
        k = 0
        for b in seg:
            n = len(b)
            sl = slice(k, k + n)
            out.append(replace(b, roller_omega_rad_s=outs["roller_omega_rad_s"][sl],
                               idler_omega_rad_s=outs["idler_omega_rad_s"][sl],
                               roller_alpha_rad_s2=outs["roller_alpha_rad_s2"][sl], slip=outs["slip"][sl],
                               brake_force_n=outs["brake_force_n"][sl],
                               brake_force_corrected_n=outs["brake_force_corrected_n"][sl], mu=outs["mu"][sl],
                               mu_corrected=outs["mu_corrected"][sl], mu_tire=outs["mu_tire"][sl],
                               sample_status=new_flags[sl],
                               inertia_jc_kg_m2=jc, roller_state=xr[sl], idler_state=xi[sl]))
            k += n
        i = j
    return out


def _smooth_roller(f: _Filter, xf: FloatArray, tvi: IntArray) -> FloatArray:
    """RTS smoother over one filter segment with motor events (tvi: transient index per sample).

    Backward over the pieces between events: the steady-state modal smoother on the steady part
    of a piece, the tabulated time-varying gains on its transient part (the first samples after
    its event), and across an event the gain of the impulse (the drive torque after the event
    tells the smoother nothing about the one before: no smoothing across the step)."""
    tr = f.transient
    events = np.flatnonzero(tvi == 0).tolist()
    if tr is None or (not events and not np.any(tvi >= 0)):
        return f.filt.smooth(xf)
    n = len(xf)
    bounds = [0, *[e for e in events if e > 0], n]
    xs = np.empty_like(xf, order="F")
    following: FloatArray | None = None  # smoothed state of the first sample of the next piece
    for a, b in reversed(list(itertools.pairwise(bounds))):
        if following is None:
            x_last = xf[b - 1]
        else:
            j = int(tvi[b - 1])
            gain = tr.cross[j] if j >= 0 else tr.cross_steady
            x_last = np.array(lti.smoother_step(tr, gain, xf[b - 1].tolist(), following.tolist()))
        in_tr = tvi[a:b] >= 0
        s = a + (int(np.argmin(in_tr)) if not in_tr.all() else b - a)  # transient part [a, s)
        if s < b:
            xs[s:b] = f.filt.smooth(xf[s:b], x_last)
            top = s
        else:
            xs[b - 1] = x_last
            top = b - 1
        for k in range(top - 1, a - 1, -1):
            xs[k] = lti.smoother_step(tr, tr.S[int(tvi[k])], xf[k].tolist(), xs[k + 1].tolist())
        following = xs[a]
    return xs


def inertia_samples(blocks: Sequence[EstimateBlock], config: EstimatorConfig) -> InertiaSamples:
    """The aligned data of a run, as the Jc fit wants them."""
    status = np.concatenate([b.sample_status for b in blocks]) if blocks else _EMPTY_U
    wheel = np.concatenate([b.wheel_present for b in blocks]) if blocks else np.zeros(0, bool)
    sat = (status & STATUS_SATURATED) != 0
    bad = (status & (STATUS_INVALID_INPUT | STATUS_GAP | STATUS_STREAM_MISSING | STATUS_SENSOR_TIMEOUT)) != 0
    dt = blocks[0].sample_period_s if blocks else 1e-3
    return InertiaSamples(dt, np.concatenate([b.roller_angle_rad for b in blocks]) if blocks else _EMPTY_F,
                          np.concatenate([b.load_torque_nm for b in blocks]) if blocks else _EMPTY_F,
                          ~wheel & ~sat & ~bad, wheel, sat)


def blocks_in_interval(blocks: Sequence[EstimateBlock], start_ns: int, end_ns: int) -> list[EstimateBlock]:
    """The samples of `blocks` with stamps in [start_ns, end_ns] (blocks cut at the ends), in order.

    Selects the data of a calibration run by its stamps (e.g. the CALIBRATING interval of the
    cell state plus a margin), whatever the blocks' arrival times were."""
    if end_ns < start_ns:
        raise InputError(f"interval end {end_ns} ns is before its start {start_ns} ns")
    out: list[EstimateBlock] = []
    for b in blocks:
        n = len(b)
        if n == 0:
            continue
        t = _times(b.stamp_ns, n, b.sample_period_s)
        a = int(np.searchsorted(t, start_ns, side="left"))
        c = int(np.searchsorted(t, end_ns, side="right"))
        if c <= a:
            continue
        if a == 0 and c == n:
            out.append(b)
            continue
        sl = slice(a, c)
        arrays = {f.name: getattr(b, f.name)[sl] for f in fields(EstimateBlock)
                  if isinstance(getattr(b, f.name), np.ndarray) and len(getattr(b, f.name)) == n}
        out.append(replace(b, stamp_ns=int(t[a]), first_index=b.first_index + a, **arrays))
    return out


def split_blocks(blocks: Sequence[EstimateBlock], size: int) -> list[EstimateBlock]:
    """Re-cut estimate blocks into pieces of `size` samples aligned on first_index % size == 0
    (the offline tool publishes blocks shaped like the live node's)."""
    if size <= 0:
        raise InputError(f"block size {size} must be > 0")
    out: list[EstimateBlock] = []
    array_fields = [f for f in fields(EstimateBlock) if isinstance(getattr(blocks[0], f.name), np.ndarray)] \
        if blocks else []
    period_ns = 0.0
    for b in blocks:
        period_ns = b.sample_period_s * _NS
        n = len(b)
        a = 0
        while a < n:
            c = min(n, a + size - ((b.first_index + a) % size))
            sl = slice(a, c)
            out.append(replace(b, stamp_ns=b.stamp_ns + round(a * period_ns), first_index=b.first_index + a,
                               **{f.name: getattr(b, f.name)[sl] for f in array_fields}))
            a = c
    return out
