"""Offline (zero-phase) estimates: the RTS smoother over the filtered states of a causal run.

Each filter segment of the run is smoothed on its own: the steady-state modal smoother where
the filter ran with its constant gain, the tabulated time-varying gains of the motor-event
transient after each event. The outputs are then recomputed from the smoothed states
(`outputs.compute_outputs`), optionally with another Jc (`reestimate`)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from rbt_estimator.core import lti
from rbt_estimator.core.config import EstimatorConfig
from rbt_estimator.core.filtering import FilterState, design, off_config
from rbt_estimator.core.outputs import compute_outputs
from rbt_estimator.core.types import (
    STATUS_LOW_SPEED,
    STATUS_NOT_CALIBRATED,
    STATUS_TRANSIENT,
    STATUS_WARMUP,
    EstimateBlock,
    FloatArray,
    IntArray,
    UIntArray,
)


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
    rf, fi = design(config, b0.sample_period_s, b0.roller_counts_per_rev,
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
        off = np.concatenate([b.drive_off if len(b.drive_off) == len(b) else np.zeros(len(b), dtype=bool)
                              for b in seg])
        xr_causal = xr
        if zero_phase:
            # the drive-on model's pieces are smoothed each on its own (a drive-off piece holds the
            # other model's states: nothing is smoothed across a switch), the drive-off ones stay causal
            xr = xr.copy()
            edges = [0, *(np.flatnonzero(off[1:] != off[:-1]) + 1).tolist(), len(off)]
            for a, c in itertools.pairwise(edges):
                if not off[a]:
                    xr[a:c] = smooth_roller(rf, xr_causal[a:c], tvi[a:c])
            xi = fi.filt.smooth(xi) if np.all(np.isfinite(xi)) else xi
        # flags that depend on the outputs are recomputed; the smoother has no warm-up
        clear = STATUS_NOT_CALIBRATED | STATUS_LOW_SPEED | (STATUS_WARMUP if zero_phase else 0)
        flags = np.concatenate([b.sample_status for b in seg]) & ~np.uint32(clear)
        if zero_phase:  # the smoother carries a transient backwards too: flag the hold before it
            flags = _dilate_back(flags, round(config.transient_hold_s / b0.sample_period_s))
        idler_ok = np.isfinite(np.concatenate([b.idler_omega_rad_s for b in seg]))
        outs, new_flags = compute_outputs(config, jc, xr, xi, rf.filt.model.C, flags, idler_ok)
        off_cfg = off_config(config)
        if off_cfg is not None and np.any(off):
            # after a known switch-off the drive-off model's causal states (the smoother's model is the
            # drive-on one, and nothing is smoothed across the switch)
            rf_off = design(off_cfg, b0.sample_period_s, b0.roller_counts_per_rev,
                            b0.idler_counts_per_rev or b0.roller_counts_per_rev)[0]
            outs_off, flags_off = compute_outputs(config, jc, xr_causal, xi, rf_off.filt.model.C, flags, idler_ok)
            outs = {key: np.where(off, outs_off[key], v) for key, v in outs.items()}
            new_flags = np.where(off, flags_off, new_flags)
            xr = np.where(off[:, None], xr_causal, xr)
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


def _dilate_back(flags: UIntArray, hold: int) -> UIntArray:
    """TRANSIENT also on the ``hold`` samples before every TRANSIENT sample."""
    t = (flags & STATUS_TRANSIENT) != 0
    if hold <= 0 or not np.any(t):
        return flags
    idx = np.arange(len(t))
    nxt = np.where(t, idx, len(t) + hold + 1)
    nxt = np.minimum.accumulate(nxt[::-1])[::-1]  # index of the next flagged sample at or after each
    out = flags.copy()
    out[(nxt - idx) <= hold] |= np.uint32(STATUS_TRANSIENT)
    return out


def smooth_roller(f: FilterState, xf: FloatArray, tvi: IntArray) -> FloatArray:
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
