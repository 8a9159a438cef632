"""Alignment of the three sensor streams on the estimator grid (the roller encoder's samples).

Each stream is buffered in a `Stream` (immutable; arrays never written in place). Ingestion
checks the sample indices: a block that continues the stream is appended; one that lies
entirely before the next expected index is a duplicate (or a late out-of-order block when it
falls into a recorded gap) and only flags the next sample; a jump in the index is a gap (the
roller bridges gaps up to `max_bridged_gap_s` by interpolating the angle, longer ones restart
the filter). The load cell and the idler are linearly interpolated onto the roller's stamps
(`interp`), which also resamples streams of other rates; a roller sample is complete once both
partners have data up to its stamp or have timed out (`complete_samples`). Wheel-switch and
motor events are put on the grid by stamp (`presence_at`, `motor_events_at`).

Before all that, each stream's `rbt_common.continuity` guard judges the block against the stream
it follows: a block whose stamp disagrees with its index, or whose index jumps (a second
publisher on the topic, a replayed bag, a sensor whose index or clock jumped), is dropped and
flags the stream's next sample `STATUS_STREAM_CONFLICT`; a live stream is never taken over, a
silent one continues on the new track after `GuardLimits.switch_after_s` (the filter restarts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from rbt_common.blocks import BoolArray, FloatArray, ForceBlock, IntArray, SpeedBlock, UIntArray
from rbt_common.continuity import StreamGuard, Verdict, check
from rbt_common.stamps import NS_PER_S, sample_stamps_ns

from rbt_estimator.core.types import (
    STATUS_DUPLICATE,
    STATUS_GAP,
    STATUS_INVALID_INPUT,
    STATUS_NEGATIVE_SPEED,
    STATUS_OUT_OF_ORDER,
    STATUS_SATURATED,
    STATUS_SENSOR_TIMEOUT,
    STATUS_STREAM_CONFLICT,
    STATUS_STREAM_MISSING,
)

RESET = np.uint32(1 << 31)  # internal flag: the filter restarts at this sample (stripped from outputs)
PUBLIC_MASK = np.uint32((1 << 31) - 1)  # the published status bits
MAX_GAP_RECORDS = 32  # recent gaps remembered (a late block inside one is out of order, not a duplicate)
_EMPTY_F = np.zeros(0)
_EMPTY_I = np.zeros(0, dtype=np.int64)
_EMPTY_U = np.zeros(0, dtype=np.uint32)

Events = tuple[tuple[int, bool], ...]  # (stamp [ns], state) in stamp order


@dataclass(frozen=True)
class Stream:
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
    guard: StreamGuard = field(default_factory=StreamGuard)  # stream integrity


# ----------------------------------------------------------------------------------- ingestion
def _classify_old(s: Stream, first: int, n: int) -> int:
    for a, b in s.gaps:
        if first < b and first + n > a:
            return STATUS_OUT_OF_ORDER
    return STATUS_DUPLICATE


def ingest_samples(  # noqa: PLR0917
    s: Stream, stamp_ns: int, first: int, period_s: float, values: FloatArray, omega: FloatArray,
            flags: UIntArray, bridge_samples: int | None) -> Stream:
    """Append a block; bridge_samples: roller only (fill gaps up to that length, else restart)."""
    n = len(values)
    if n == 0:
        return s
    guard, verdict, skip, _why = check(s.guard, stamp_ns, first, n, period_s)
    if verdict is Verdict.FOREIGN:
        return replace(s, guard=guard, pending_flags=s.pending_flags | STATUS_STREAM_CONFLICT)
    s = replace(s, guard=guard)
    if verdict is Verdict.SWITCH:
        # a new track: its first `skip` samples stay dropped, the rest starts the stream afresh
        stamp_ns += round(skip * period_s * NS_PER_S)
        first += skip
        values, omega, flags = values[skip:], omega[skip:], flags[skip:].copy()
        n = len(values)
        flags[0] |= RESET | STATUS_GAP | STATUS_STREAM_CONFLICT
        s = replace(s, next_index=None)
    t = sample_stamps_ns(stamp_ns, n, period_s)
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
            gaps = (*gaps[-(MAX_GAP_RECORDS - 1):], (s.next_index, first))
            flags[0] |= STATUS_GAP
            if bridge_samples is not None and s.last_t_ns is not None and math.isfinite(s.last_value):
                if missing <= bridge_samples:
                    # fill the angle linearly (counts are cumulative, so the ends are exact)
                    tt = s.last_t_ns + np.round(np.arange(1, missing + 1) * (period_s * NS_PER_S)).astype(np.int64)
                    a0 = s.last_value
                    fill = a0 + (values[0] - a0) * np.arange(1, missing + 1) / (missing + 1)
                    t = np.concatenate((tt, t))
                    values = np.concatenate((fill, values))
                    omega = np.concatenate((np.full(missing, np.nan), omega))
                    flags = np.concatenate((np.full(missing, STATUS_GAP | STATUS_STREAM_MISSING, np.uint32),
                                            flags))
                else:
                    flags[0] |= RESET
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


def _speed_values(s: Stream, block: SpeedBlock) -> tuple[Stream, FloatArray, UIntArray]:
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


def ingest_speed(s: Stream, block: SpeedBlock, max_bridged_gap_s: float | None) -> Stream:
    """Append a speed block (angle from the counts, or the integrated speed of a speed-only sensor).

    max_bridged_gap_s: gaps up to this length are bridged (the roller); None: never (the idler)."""
    s2, angle, flags = _speed_values(s, block)
    bridge = None if max_bridged_gap_s is None else round(max_bridged_gap_s / block.sample_period_s)
    out = ingest_samples(s2, block.stamp_ns, block.first_index, block.sample_period_s, angle,
                         np.asarray(block.omega_rad_s, dtype=np.float64), flags, bridge)
    if out.guard.foreign_blocks > s.guard.foreign_blocks and out.guard.switches == s.guard.switches:
        # a foreign block changes nothing of the stream (its encoder resolution, its count base)
        return replace(s, guard=out.guard, pending_flags=out.pending_flags)
    return out


def ingest_force(s: Stream, block: ForceBlock, load_cell_range_n: float) -> Stream:
    """Append a load-cell block; saturation at the block's reported range (else +-load_cell_range_n)."""
    f = np.asarray(block.force_n, dtype=np.float64)
    flags = np.zeros(len(f), dtype=np.uint32)
    flags[~np.isfinite(f)] |= STATUS_INVALID_INPUT
    rng = load_cell_range_n
    hi = block.range_max_n if math.isfinite(block.range_max_n) else rng
    lo = block.range_min_n if math.isfinite(block.range_min_n) else -rng
    flags[np.isfinite(f) & ((f >= hi) | (f <= lo))] |= STATUS_SATURATED
    return ingest_samples(s, block.stamp_ns, block.first_index, block.sample_period_s, f, f, flags, None)


# ------------------------------------------------------------------------------------ alignment
def _now_ns(*streams: Stream) -> int | None:
    ts = [s.last_t_ns for s in streams if s.last_t_ns is not None]
    return max(ts) if ts else None


def _dead(s: Stream, now_ns: int, timeout_ns: int, t_first_ns: int) -> bool:
    if s.last_t_ns is None:
        return now_ns - t_first_ns > timeout_ns
    return now_ns - s.last_t_ns > timeout_ns


def complete_samples(roller: Stream, idler: Stream, force: Stream, sensor_timeout_s: float,
                     final: bool) -> tuple[int, bool, bool]:
    """(k, force dead, idler dead): the first k pending roller samples are complete.

    A partner stream is dead when its newest sample is older than the newest sample of any
    stream by more than the timeout (or at the end of data, final); a live partner must have
    data up to a roller sample's stamp. roller must hold pending samples."""
    now = _now_ns(roller, idler, force)
    assert now is not None
    timeout_ns = round(sensor_timeout_s * NS_PER_S)
    t0 = int(roller.t_ns[0])
    f_dead = final or _dead(force, now, timeout_ns, t0)
    i_dead = final or _dead(idler, now, timeout_ns, t0)
    horizon = int(roller.t_ns[-1])
    if not f_dead and force.last_t_ns is not None:
        horizon = min(horizon, force.last_t_ns)
    elif not f_dead:
        horizon = t0 - 1
    if not i_dead and idler.last_t_ns is not None:
        horizon = min(horizon, idler.last_t_ns)
    elif not i_dead:
        horizon = t0 - 1
    return int(np.searchsorted(roller.t_ns, horizon, side="right")), f_dead, i_dead


def interp(s: Stream, t: IntArray, dead: bool) -> tuple[FloatArray, UIntArray]:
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
    period_ns = s.period_s * NS_PER_S
    if period_ns > 0 and len(s.t_ns) > 1:
        span = s.t_ns[j] - s.t_ns[jp]
        inside = (span > 1.5 * period_ns) & (t != s.t_ns[j]) & ~outside
        flags[inside] |= STATUS_GAP | STATUS_STREAM_MISSING
    bad = (flags & STATUS_INVALID_INPUT) != 0
    v[bad] = np.nan
    return v, flags


def drop_first(s: Stream, k: int) -> Stream:
    """The stream without its first k pending samples (the roller after emitting them)."""
    return replace(s, t_ns=s.t_ns[k:], value=s.value[k:], omega=s.omega[k:], flags=s.flags[k:])


def trim(s: Stream, t_upto: int) -> Stream:
    """Drop samples no longer needed for interpolation at times > t_upto (keep one before)."""
    if len(s.t_ns) == 0:
        return s
    k = int(np.searchsorted(s.t_ns, t_upto, side="right")) - 1
    if k <= 0:
        return s
    return drop_first(s, k)


# --------------------------------------------------------------------------------------- events
def motor_events_at(events: Events, motor_on: bool | None, t: IntArray) -> tuple[BoolArray, Events, bool | None]:
    """Samples of t that motor events apply from, the events still pending, the motor state after.

    Rule: an event applies from the first sample with stamp >= the event's stamp (an event that
    arrives after that sample was emitted applies from the next emitted one). Only changes of the
    motor state are events (a repeated command is not); the first one seen is taken as a change."""
    event = np.zeros(len(t), dtype=bool)
    if not events:
        return event, (), motor_on
    t_last = int(t[-1])
    for stamp, enabled in events:
        if stamp > t_last:
            break
        if enabled != motor_on:
            event[int(np.searchsorted(t, stamp, side="left"))] = True
        motor_on = enabled
    pending = tuple(e for e in events if e[0] > t_last)
    return event, pending, motor_on


def motor_changes(events: Events, motor_on: bool | None, t_last_ns: int) -> list[bool]:
    """The motor state after each change `motor_events_at` marks up to t_last_ns, in order."""
    out: list[bool] = []
    for stamp, enabled in events:
        if stamp > t_last_ns:
            break
        if enabled != motor_on:
            out.append(enabled)
        motor_on = enabled
    return out


def presence_at(events: Events, t: IntArray) -> BoolArray:
    """Wheel switch state at times t (the last event at or before t; before any event: false)."""
    if not events:
        return np.zeros(len(t), dtype=bool)
    ts = np.array([e[0] for e in events], dtype=np.int64)
    vs = np.array([e[1] for e in events], dtype=bool)
    j = np.searchsorted(ts, t, side="right") - 1
    return np.where(j >= 0, vs[np.maximum(j, 0)], False)


def trim_presence(events: Events, t_last: int) -> Events:
    """The events still needed after the samples up to t_last were emitted (the last one before)."""
    keep = [e for e in events if e[0] > t_last]
    before = [e for e in events if e[0] <= t_last]
    return (*before[-1:], *keep)
