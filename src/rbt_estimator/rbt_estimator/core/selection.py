"""Cutting and selecting estimate blocks: by stamp interval, into fixed-size pieces, and the
samples of a run that the Jc identification may use."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields, replace

import numpy as np
from rbt_common.stamps import NS_PER_S, sample_stamps_ns

from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.errors import InputError
from rbt_estimator.core.inertia import InertiaSamples
from rbt_estimator.core.types import STATUS_NOT_MEASURED, STATUS_SATURATED, EstimateBlock, FloatArray

_EMPTY_F = np.zeros(0)
_EMPTY_U = np.zeros(0, dtype=np.uint32)


def untared_torque_nm(blocks: Sequence[EstimateBlock], lever_arm_m: float) -> FloatArray:
    """L*F_l as measured, the tare added back: one constant zero over a run (the Jc fit has its own
    offset term), whereas a tare taken at a late switch-on command would step inside the spin-up."""
    if not blocks:
        return _EMPTY_F
    return np.concatenate([b.load_torque_nm + b.load_cell_zero_n * lever_arm_m for b in blocks])


def inertia_samples(blocks: Sequence[EstimateBlock], config: EstimatorConfig) -> InertiaSamples:
    """The aligned data of a run, as the Jc fit wants them."""
    status = np.concatenate([b.sample_status for b in blocks]) if blocks else _EMPTY_U
    wheel = np.concatenate([b.wheel_present for b in blocks]) if blocks else np.zeros(0, bool)
    sat = (status & STATUS_SATURATED) != 0
    bad = (status & STATUS_NOT_MEASURED) != 0
    dt = blocks[0].sample_period_s if blocks else 1e-3
    return InertiaSamples(dt, np.concatenate([b.roller_angle_rad for b in blocks]) if blocks else _EMPTY_F,
                          untared_torque_nm(blocks, config.lever_arm_m), ~wheel & ~sat & ~bad, wheel, sat)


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
        t = sample_stamps_ns(b.stamp_ns, n, b.sample_period_s)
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
        period_ns = b.sample_period_s * NS_PER_S
        n = len(b)
        a = 0
        while a < n:
            c = min(n, a + size - ((b.first_index + a) % size))
            sl = slice(a, c)
            out.append(replace(b, stamp_ns=b.stamp_ns + round(a * period_ns), first_index=b.first_index + a,
                               **{f.name: getattr(b, f.name)[sl] for f in array_fields}))
            a = c
    return out
