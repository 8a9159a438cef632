"""The estimator core: one block-streaming `step` for the live node and for offline processing.

    state = initial_state(config, jc)
    state, estimates = step(state, block)      # block: SpeedBlock | ForceBlock | PresenceSample | MotorEvent

Blocks of the three sensor streams may arrive in any interleaving; `step` aligns them on time
stamps (`align`: the roller encoder defines the estimator grid; the load cell and the idler are
linearly interpolated onto it; index gaps, duplicates, out-of-order blocks, timed-out streams),
runs the constant-gain Kalman filters (`filtering`, designs in `lti`; causal) over every roller
sample whose partners have arrived (or whose partner stream has timed out), and computes the
outputs (`outputs`). `run_batch` = `step` over a whole record (`merge` joins its contiguous
blocks). Offline, `smoothing.smooth` runs the RTS smoother over the filtered states of the same
run (zero-phase); `selection` cuts estimate blocks.

This module is the orchestrator and the public API: the names of the modules above that users
need are re-exported here. State objects are immutable (frozen dataclasses holding arrays that
are never written), so `step` is a pure function; `Estimator` is the stateful wrapper.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np
from rbt_common.blocks import IDLER, ROLLER, Block, ForceBlock, MotorEvent, PresenceSample, SpeedBlock

from rbt_estimator.core import align, filtering, smoothing, tare
from rbt_estimator.core.align import PUBLIC_MASK, RESET, Events, Stream
from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.errors import InputError
from rbt_estimator.core.filtering import FilterState
from rbt_estimator.core.merge import merge_contiguous
from rbt_estimator.core.outputs import compute_outputs
from rbt_estimator.core.selection import blocks_in_interval, inertia_samples, split_blocks
from rbt_estimator.core.smoothing import reestimate, smooth
from rbt_estimator.core.types import (
    STATUS_DRIVE_UNIDENTIFIED,
    STATUS_INVALID_INPUT,
    STATUS_SATURATED,
    STATUS_SENSOR_TIMEOUT,
    STATUS_STREAM_MISSING,
    STATUS_TRANSIENT,
    STATUS_WARMUP,
    BoolArray,
    EstimateBlock,
    FloatArray,
    IntArray,
)

__all__ = [
    "Block",
    "Estimator",
    "EstimatorState",
    "blocks_in_interval",
    "compute_outputs",
    "flush",
    "inertia_samples",
    "ingest",
    "initial_state",
    "merge_contiguous",
    "reestimate",
    "run_batch",
    "smooth",
    "split_blocks",
    "step",
    "with_inertia",
]

# the filter internals under their former names (tests check them against textbook loops)
_design = filtering.design
_run_filter = filtering.run_filter
_smooth_roller = smoothing.smooth_roller


@dataclass(frozen=True)
class EstimatorState:
    config: EstimatorConfig
    inertia_jc_kg_m2: float
    roller: Stream = field(default_factory=Stream)
    idler: Stream = field(default_factory=Stream)
    force: Stream = field(default_factory=Stream)
    presence: Events = ()  # wheel-switch events (stamp, present), time ordered
    motor: Events = ()  # pending motor events (stamp, enabled), time ordered
    motor_on: bool | None = None  # motor state after the last applied event (None: unknown)
    roller_filter: FilterState | None = None
    roller_filter_off: FilterState | None = None  # the drive-off model, run beside (filtering.off_config)
    idler_filter: FilterState | None = None
    design_key: tuple[float, int, int] | None = None
    segment: int = -1
    emitted_index: int | None = None
    tare: tare.TareState = field(default_factory=tare.TareState)
    transient_carry: int = 0  # TRANSIENT hold left over for the next samples
    last_load_post_nm: float = math.nan  # the filter's last U estimate (the next innovation's prediction)
    last_roller_x: tuple[float, ...] = ()  # the drive-on filter's last state (starts the drive-off one)


def initial_state(config: EstimatorConfig, inertia_jc_kg_m2: float = math.nan) -> EstimatorState:
    """State before any sample; Jc NaN means not calibrated (corrected values NaN)."""
    return EstimatorState(config, float(inertia_jc_kg_m2))


def with_inertia(state: EstimatorState, inertia_jc_kg_m2: float) -> EstimatorState:
    """Use a new Jc from the next sample on."""
    return replace(state, inertia_jc_kg_m2=float(inertia_jc_kg_m2))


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
        state = replace(state, force=align.ingest_force(state.force, block, state.config.load_cell_range_n))
    elif isinstance(block, SpeedBlock):
        if block.sensor == ROLLER:
            state = replace(state, roller=align.ingest_speed(state.roller, block, state.config.max_bridged_gap_s))
        else:
            state = replace(state, idler=align.ingest_speed(state.idler, block, None))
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
    cpr_i = state.idler.counts_per_rev or r.counts_per_rev
    rf, fi = filtering.design(state.config, r.period_s, r.counts_per_rev, cpr_i)
    off = filtering.off_config(state.config)
    rf_off = filtering.design(off, r.period_s, r.counts_per_rev, cpr_i)[0] if off is not None else None
    flags = r.flags.copy()
    if len(flags):
        flags[0] |= RESET
    return replace(state, roller_filter=rf, idler_filter=fi, roller_filter_off=rf_off,
                   design_key=(r.period_s, r.counts_per_rev, state.idler.counts_per_rev),
                   roller=replace(r, flags=flags))


def flush(state: EstimatorState) -> tuple[EstimatorState, list[EstimateBlock]]:
    """End of data: emit the remaining roller samples (partners missing -> flagged)."""
    return _emit(state, final=True)


def _emit(state: EstimatorState, final: bool) -> tuple[EstimatorState, list[EstimateBlock]]:
    """Filter the complete roller samples and cut their estimates into blocks."""
    r = state.roller
    if len(r.t_ns) == 0 or state.design_key is None:
        return state, []
    cfg = state.config
    k, f_dead, i_dead = align.complete_samples(r, state.idler, state.force, cfg.sensor_timeout_s, final)
    if k == 0:
        return state, []
    # align the partners on the roller's samples
    t = r.t_ns[:k]
    angle = r.value[:k]
    omega_meas = r.omega[:k]
    flags = r.flags[:k].copy()
    fv, ff = align.interp(state.force, t, f_dead)
    iv, fi = align.interp(state.idler, t, i_dead)
    # the idler's invalid samples only void the slip, not the force outputs
    idler_ok = np.isfinite(iv)
    flags |= ff | (fi & ~np.uint32(STATUS_INVALID_INPUT | STATUS_SATURATED))
    event, motor_pending, motor_on = align.motor_events_at(state.motor, state.motor_on, t)
    enabled = align.motor_changes(state.motor, state.motor_on, int(t[-1]))
    force_ok = (ff & (STATUS_INVALID_INPUT | STATUS_SATURATED | STATUS_SENSOR_TIMEOUT | STATUS_STREAM_MISSING)) == 0
    tare_state, zero = tare.apply_tare(state.tare, t, angle, fv, valid=force_ok, event=event, enabled=enabled,
                                       min_rest_samples=max(1, round(cfg.tare_min_rest_s / r.period_s)))
    U = (fv - zero) * cfg.lever_arm_m
    restart = (flags & RESET) != 0
    # filter
    rf, ifl = state.roller_filter, state.idler_filter
    assert rf is not None and ifl is not None
    w0 = float(omega_meas[0]) if math.isfinite(float(omega_meas[0])) else 0.0
    nx = rf.filt.model.A.shape[0]
    x0r = tuple([0.0, w0] + [0.0] * (nx - 2))
    sigma_u = cfg.load_cell_sigma_n * cfg.lever_arm_m
    known_event = event
    rf, xr, since, tvi, event = _filter_detecting_events(rf, angle, U, x0r, restart, event, state.last_load_post_nm,
                                                         cfg.event_detect_sigmas * sigma_u)
    # the drive-off model beside it, on the same events; its states are used after a known switch-off
    rf_off = state.roller_filter_off
    drive_off = np.zeros(k, dtype=bool)
    xr_off: FloatArray | None = None
    if rf_off is not None:
        drive_off = _motor_off_mask(known_event, enabled, state.motor_on)
        if np.any(drive_off):
            # the drive-off model runs only while the motor is off: at the switch it starts from the
            # drive-on filter's state (same state vector), the switch's event impulse does the rest
            k0 = int(np.argmax(drive_off))
            if k0 > 0 or (rf_off.z is None and rf_off.tv < 0):
                x_prev = tuple(float(v) for v in xr[k0 - 1]) if k0 > 0 else state.last_roller_x
                if x_prev:
                    # the drive-on state's T_drive is T0 in T = T0 - b*omega: the drive-off model's is T
                    b_slope = cfg.drive_damping_nm_s_rad
                    alpha = (x_prev[2] - b_slope * x_prev[1] - x_prev[4]) / cfg.drive_inertia_kg_m2
                    x_prev = (x_prev[0], x_prev[1], x_prev[2] - b_slope * x_prev[1], x_prev[3] - b_slope * alpha,
                              *x_prev[4:])
                    rf_off = replace(rf_off, z=filtering.state_to_modal(rf_off.filt, x_prev), tv=-1, x_tv=(),
                                     hold=(float(angle[max(k0 - 1, 0)]), float(U[max(k0 - 1, 0)])))
            rf_off, part, _, _ = filtering.run_filter(rf_off, (angle[k0:], U[k0:]), x0r, restart[k0:], event[k0:])
            xr_off = np.empty_like(xr)
            xr_off[:k0] = xr[:k0]
            xr_off[k0:] = part
        if not drive_off[-1]:  # the motor is on again: the drive-off filter is idle
            rf_off = replace(rf_off, z=None, tv=-1, x_tv=(), hold=())
    iw = float(np.nan_to_num(state.idler.omega[0])) if len(state.idler.omega) else 0.0
    ifl, xi, _, _ = filtering.run_filter(ifl, (np.where(idler_ok, iv, np.nan),), (0.0, iw, 0.0), restart)
    flags[since < rf.filt.warmup_samples] |= STATUS_WARMUP
    if not cfg.use_drive_model:  # the kinematic filter: the drive is not identified (yet)
        flags |= np.uint32(STATUS_DRIVE_UNIDENTIFIED)
    # transients: the load-cell innovation against the filter's own prediction of U (a random walk:
    # the previous estimate), restarts excepted
    u_post = xr @ rf.filt.model.C[2]
    u_pred = np.concatenate(([state.last_load_post_nm], u_post[:-1]))
    u_pred[restart] = np.nan
    hold = round(cfg.transient_hold_s / r.period_s)
    trans, carry = tare.transient_mask(U - u_pred, sigma_u, n_sigmas=cfg.transient_sigmas, event=event,
                                       hold_samples=hold, carry=state.transient_carry,
                                       event_hold_samples=round(cfg.event_hold_s / r.period_s))
    flags[trans] |= STATUS_TRANSIENT
    xr_on_last = xr[-1]
    # outputs
    outs, sample_status = compute_outputs(cfg, state.inertia_jc_kg_m2, xr, xi, rf.filt.model.C, flags, idler_ok)
    if xr_off is not None and rf_off is not None and np.any(drive_off):
        outs_off, status_off = compute_outputs(cfg, state.inertia_jc_kg_m2, xr_off, xi, rf_off.filt.model.C, flags,
                                               idler_ok)
        outs = {key: np.where(drive_off, outs_off[key], v) for key, v in outs.items()}
        sample_status = np.where(drive_off, status_off, sample_status)
        xr = np.where(drive_off[:, None], xr_off, xr)
    wheel = align.presence_at(state.presence, t) | (np.abs(np.nan_to_num(xi[:, 1])) > cfg.calib_max_idler_speed_rad_s)
    # split into contiguous blocks at restarts (index jumps) and where a new tare starts (a block's
    # load_cell_zero_n is then the zero of every one of its samples)
    first_index = (r.next_index or 0) - len(r.t_ns)
    idx = first_index + np.arange(k)
    cuts = [0, *np.flatnonzero(restart[1:] | (np.diff(idx) != 1) | (np.diff(zero) != 0)).__add__(1).tolist(), k]
    blocks: list[EstimateBlock] = []
    seg = state.segment
    for a, b in itertools.pairwise(cuts):
        if b <= a:
            continue
        if restart[a] or (a == 0 and (state.emitted_index is None or state.segment < 0)):
            seg += 1  # a new filter segment (a tare cut is not one)
        sl = slice(a, b)
        blocks.append(EstimateBlock(
            stamp_ns=int(t[a]), first_index=int(idx[a]), sample_period_s=r.period_s, segment=seg,
            roller_omega_rad_s=outs["roller_omega_rad_s"][sl], idler_omega_rad_s=outs["idler_omega_rad_s"][sl],
            roller_alpha_rad_s2=outs["roller_alpha_rad_s2"][sl], slip=outs["slip"][sl],
            brake_force_n=outs["brake_force_n"][sl], brake_force_corrected_n=outs["brake_force_corrected_n"][sl],
            mu=outs["mu"][sl], mu_corrected=outs["mu_corrected"][sl], mu_tire=outs["mu_tire"][sl],
            sample_status=sample_status[sl] & PUBLIC_MASK, inertia_jc_kg_m2=state.inertia_jc_kg_m2,
            roller_counts_per_rev=state.design_key[1], idler_counts_per_rev=state.design_key[2],
            roller_angle_rad=angle[sl], idler_angle_rad=iv[sl], load_torque_nm=U[sl], wheel_present=wheel[sl],
            roller_state=xr[sl], idler_state=xi[sl], transient_index=tvi[sl], drive_off=drive_off[sl],
            load_cell_zero_n=float(zero[b - 1])))
    t_last = int(t[-1])
    state = replace(state, roller=align.drop_first(r, k), force=align.trim(state.force, t_last),
                    idler=align.trim(state.idler, t_last), presence=align.trim_presence(state.presence, t_last),
                    motor=motor_pending, motor_on=motor_on,
                    roller_filter=rf, idler_filter=ifl, roller_filter_off=rf_off, segment=seg,
                    emitted_index=int(idx[-1]),
                    tare=tare_state, transient_carry=carry, last_load_post_nm=float(u_post[-1]),
                    last_roller_x=tuple(float(v) for v in xr_on_last))
    return state, blocks


def _motor_off_mask(event: BoolArray, enabled: list[bool], motor_on: bool | None) -> BoolArray:
    """Per sample: the motor is known to be off (after a known switch-off, before the next switch-on)."""
    n = len(event)
    off = np.zeros(n, dtype=bool)
    state_off = motor_on is False
    starts = sorted({0, *np.flatnonzero(event).tolist(), n})  # an event on sample 0 is one start
    k_event = 0
    for a, b in itertools.pairwise(starts):
        if event[a]:
            if k_event < len(enabled):
                state_off = not enabled[k_event]
            k_event += 1
        off[a:b] = state_off
    return off


#: the filter runs in pieces of this many samples while it looks for unannounced events (bounds the
#: cost of re-running a piece; the filter is bit-exact for any split, so the outputs do not depend on it)
DETECT_PIECE = 4096


def _filter_detecting_events(  # noqa: PLR0917
        rf: FilterState, angle: FloatArray, U: FloatArray, x0r: tuple[float, ...], restart: BoolArray,
        event: BoolArray, last_u_post: float, threshold_nm: float,
) -> tuple[FilterState, FloatArray, IntArray, IntArray, BoolArray]:
    """The roller filter, with a sample whose load-cell innovation exceeds ``threshold_nm`` and lies
    outside every known event's transient treated as an event of its own (the drive switched, or the
    load jumped, without the estimator being told): the filter then re-converges within the event
    transient instead of the ~130 ms its random walks need. Causal: the decision at a sample depends
    only on the samples before it, so streaming and batch agree."""
    if threshold_nm <= 0.0 or rf.transient is None:
        out = filtering.run_filter(rf, (angle, U), x0r, restart, event)
        return (*out, event)
    n = len(U)

    def first_hit(cur: FilterState, a: int, xr: FloatArray, since: IntArray, tvi: IntArray,  # noqa: PLR0917
                  last: float) -> int:
        u_post = xr @ cur.filt.model.C[2]
        u_pred = np.concatenate(([last], u_post[:-1]))
        u_pred[restart[a:a + len(xr)]] = np.nan
        # outside known transients and the filter's warm-up (its first predictions are not yet a model)
        big = ((np.abs(np.nan_to_num(U[a:a + len(xr)] - u_pred)) > threshold_nm) & (tvi < 0)
               & ~event[a:a + len(xr)] & (since >= cur.filt.warmup_samples))
        hit = np.flatnonzero(big)
        return int(hit[0]) if len(hit) else -1

    whole = filtering.run_filter(rf, (angle, U), x0r, restart, event)
    if first_hit(rf, 0, whole[1], whole[2], whole[3], last_u_post) < 0:  # the common case: one pass
        return (*whole, event)
    event = event.copy()
    xs, sinces, tvis = [], [], []
    cur = rf
    for a in range(0, n, DETECT_PIECE):
        b = min(n, a + DETECT_PIECE)
        while True:
            nxt, xr, since, tvi = filtering.run_filter(cur, (angle[a:b], U[a:b]), x0r, restart[a:b], event[a:b])
            hit = first_hit(cur, a, xr, since, tvi, last_u_post)
            if hit < 0:
                break
            event[a + hit] = True
        xs.append(xr)
        sinces.append(since)
        tvis.append(tvi)
        cur = nxt
        last_u_post = float((xr @ cur.filt.model.C[2])[-1])
    return cur, np.concatenate(xs), np.concatenate(sinces), np.concatenate(tvis), event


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
