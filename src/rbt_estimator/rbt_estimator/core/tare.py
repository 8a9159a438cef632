"""Load-cell tare at standstill before each motor switch-on, and the transient detector.

**Tare.** A load cell's zero drifts (temperature, creep, a knock): tens of newtons between tests
would bias mu by L*dF/(r_r*W) (0.018 for 20 N on the paper's tester). The zero is therefore taken
from the data before every test: the mean force over the samples at which the motor is off and
the roller angle does not change (standstill), accumulated since the last motor switch-off, and
frozen at the motor switch-on if at least ``tare_min_rest_s`` of such samples exist (otherwise the
previous zero stays, and the record says how old it is). Every output block carries the zero it
used (``EstimateBlock.load_cell_zero_n``). Motor switch-ons are the ``motor/command`` events; a
record without them keeps zero 0 (said by ``load_cell_zero_stamp_ns = -1``).

**Transients.** When the filter's model is wrong for a moment (a motor switch the estimator heard
of late or not at all, a sensor glitch, a mechanical shock), the load-cell innovation (measured
torque minus the filter's prediction) jumps far beyond its noise. Such samples, and every sample
within ``transient_hold_s`` after them or after a motor event, are flagged TRANSIENT: the output
there is either right or flagged.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

__all__ = ["TareState", "apply_tare", "transient_mask"]


@dataclass(frozen=True)
class TareState:
    zero_n: float = 0.0  # the zero in use
    zero_stamp_ns: int = -1  # when it was taken (-1: never)
    rest_sum_n: float = 0.0  # standstill samples since the last motor switch-off
    rest_count: int = 0
    last_angle_rad: float = math.nan
    motor_on: bool | None = None


def apply_tare(ts: TareState, t_ns: IntArray, angle_rad: FloatArray, force_n: FloatArray, *, valid: BoolArray,
               event: BoolArray, enabled: list[bool], min_rest_samples: int) -> tuple[TareState, FloatArray]:
    """The zero of every sample (piecewise constant, changing at motor switch-ons) and the new state.

    ``event`` marks the samples a motor on/off change applies from (as the filter's events) and
    ``enabled`` holds the motor state after each of them, in order.
    """
    n = len(t_ns)
    zero = np.empty(n)
    prev = np.concatenate(([ts.last_angle_rad], angle_rad[:-1])) if n else angle_rad
    still = (angle_rad == prev) & valid & np.isfinite(force_n)
    # pieces between events; an event on the first sample starts the first piece (listed once: it
    # must consume one entry of `enabled`, not two)
    starts = [0, *[i for i in np.flatnonzero(event).tolist() if i > 0], n]
    z, z_t, s, c, on = ts.zero_n, ts.zero_stamp_ns, ts.rest_sum_n, ts.rest_count, ts.motor_on
    k_event = 0
    for a, b in itertools.pairwise(starts):
        if a < n and event[a]:
            on = enabled[k_event] if k_event < len(enabled) else on
            k_event += 1
            if on and c >= min_rest_samples:  # switch-on after a long enough standstill: a new zero
                z, z_t = s / c, int(t_ns[a])
            s, c = 0.0, 0  # a new accumulation starts at every switch
        zero[a:b] = z
        if b > a and on is not True:
            m = still[a:b]
            # sequential sum (add.accumulate), not np.sum's pairwise one: the same bits whatever the
            # chunking of the record (streaming == batch)
            s = float(np.add.accumulate(np.concatenate(([s], force_n[a:b][m])))[-1])
            c += int(np.count_nonzero(m))
    last = float(angle_rad[-1]) if n else ts.last_angle_rad
    return TareState(z, z_t, s, c, last, on), zero


def transient_mask(innovation_nm: FloatArray, sigma_nm: float, *, n_sigmas: float, event: BoolArray,
                   hold_samples: int, carry: int, event_hold_samples: int | None = None) -> tuple[BoolArray, int]:
    """Samples to flag TRANSIENT, and the hold still running into the next chunk.

    A sample is flagged when |innovation| > n_sigmas*sigma, for ``hold_samples`` samples after it,
    and from a motor event sample for ``event_hold_samples`` samples (default: ``hold_samples``; the
    filter's event transient rings that long) (``carry`` = hold left over from the previous chunk).
    """
    n = len(innovation_nm)
    ev_hold = hold_samples if event_hold_samples is None else event_hold_samples
    flag = np.zeros(n, dtype=bool)
    flag[: min(carry, n)] = True
    rest = max(0, carry - n)
    idx_all = np.arange(n)
    for trigger, h in (((np.abs(np.nan_to_num(innovation_nm)) > n_sigmas * sigma_nm), hold_samples), (event, ev_hold)):
        idx = np.flatnonzero(trigger)
        if not len(idx):
            continue
        # each trigger flags [i, i + h]; a running max of the last trigger index does it vectorised
        last = np.full(n, -(10**12), dtype=np.int64)
        last[idx] = idx
        last = np.maximum.accumulate(last)
        flag |= (idx_all - last) <= h
        rest = max(rest, int(idx[-1]) + h + 1 - n)
    return flag, rest
