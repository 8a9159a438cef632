"""Raw PLC values -> SI samples, with the cell configuration and the device settings (ROS-free).

* :class:`EncoderChannel`: a PLC counter (int32, wrapping) -> the cumulative count (Python int,
  never wrapping) and the speed from the count difference to the previous delivered sample,
  ``2 pi dc / (cpr T gap)`` (the simulator's encoder model for consecutive samples, the mean speed
  across a gap otherwise; the first sample reports 0 rad/s). A step larger than
  ``max_encoder_speed_rad_s`` allows over the samples between is garbage: the sample is not
  published. If the counter stays off the plausible track for ``rebaseline_after`` samples
  (a counter that really jumped: a module reset), the channel starts again from the new value and
  the published count continues from the last published one (zero motion assumed across the
  gap; the first sample again reports 0 rad/s).
* :class:`LoadCellChannel`: ``force = (raw - adc_zero_counts) * adc_gain_n_per_count``. A sample
  the PLC flags over-range (the amplifier saturated) is published at the range bound on its side,
  as the contract of ``ForceSamples`` asks; a value beyond the range without the flag is clipped to
  the bound when it is within 10 % of the range span of it, and garbage (not published) beyond.
"""

from __future__ import annotations

import math

from rbt_common.plc_map import U32_MOD

__all__ = ["EncoderChannel", "LoadCellChannel"]

TWO_PI = 2.0 * math.pi
#: a value beyond the load-cell range by more than this fraction of the span is garbage
LOAD_CELL_GARBAGE_FRACTION = 0.1


def wrap_delta_i32(a: int, b: int) -> int:
    """a - b of two int32 counter readings, across a wrap of the counter."""
    return ((int(a) - int(b) + (1 << 31)) % U32_MOD) - (1 << 31)


class EncoderChannel:
    """One encoder stream of the device (see the module docstring)."""

    def __init__(self, counts_per_rev: int, period_s: float, max_speed_rad_s: float, rebaseline_after: int = 3) -> None:
        self.cpr = int(counts_per_rev)
        self.period_s = float(period_s)
        self.max_counts_per_sample = max(1.0, max_speed_rad_s * self.cpr * self.period_s / TWO_PI)
        self.rebaseline_after = int(rebaseline_after)
        self._raw: int | None = None
        self._index = 0
        self._count: int | None = None  # last published cumulative count
        self._rejected_run = 0
        self.rejected = 0
        self.rebaselines = 0

    def restart(self) -> None:
        """A new device session: the counter starts afresh; published counts continue."""
        self._raw = None
        self._rejected_run = 0

    def process(self, index: int, raw: int) -> tuple[int, float] | None:
        """(cumulative count, speed [rad/s]) of the sample, or None when it is garbage."""
        if self._raw is None:
            self._start(index, raw)
            assert self._count is not None
            return self._count, 0.0
        gap = index - self._index
        if gap < 1:
            raise ValueError(f"encoder sample {index} is not after {self._index}")
        d = wrap_delta_i32(raw, self._raw)
        if abs(d) > self.max_counts_per_sample * gap:
            self.rejected += 1
            self._rejected_run += 1
            if self._rejected_run < self.rebaseline_after:
                return None
            self.rebaselines += 1
            self._start(index, raw)
            assert self._count is not None
            return self._count, 0.0
        self._rejected_run = 0
        assert self._count is not None
        self._count += d
        self._raw, self._index = int(raw), int(index)
        return self._count, d * TWO_PI / (self.cpr * self.period_s * gap)

    def _start(self, index: int, raw: int) -> None:
        if self._count is None:
            self._count = int(raw)
        self._raw, self._index = int(raw), int(index)
        self._rejected_run = 0


class LoadCellChannel:
    """The load cell (see the module docstring)."""

    def __init__(self, gain_n_per_count: float, zero_counts: float, range_n: tuple[float, float]) -> None:
        self.gain = float(gain_n_per_count)
        self.zero = float(zero_counts)
        self.lo, self.hi = float(range_n[0]), float(range_n[1])
        if not self.lo < self.hi:
            raise ValueError(f"load-cell range {range_n} is empty")
        margin = LOAD_CELL_GARBAGE_FRACTION * (self.hi - self.lo)
        self.garbage_lo, self.garbage_hi = self.lo - margin, self.hi + margin
        self.rejected = 0
        self.saturated = 0

    def process(self, raw: int, overrange: bool) -> float | None:
        f = (int(raw) - self.zero) * self.gain
        if overrange:
            self.saturated += 1
            return self.hi if f >= 0.5 * (self.lo + self.hi) else self.lo
        if not self.garbage_lo <= f <= self.garbage_hi:
            self.rejected += 1
            return None
        if f <= self.lo or f >= self.hi:
            self.saturated += 1
        return min(max(f, self.lo), self.hi)
