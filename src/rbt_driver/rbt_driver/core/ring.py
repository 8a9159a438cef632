"""Reading the PLC's ring buffer: sequence accounting, gap counting and sample stamps (ROS-free).

The ring (docs/device.md) holds the last N samples; slot ``s mod N`` holds sample ``s`` and its
tag ``s mod 65536``. :class:`RingCursor` keeps the sequence number of the next sample the node
expects and reads *speculatively*: it asks for the slots from there on without reading the
PLC's newest-sample register first, because each slot says by its tag what it holds:

* tag == expected mod 65536: the expected sample (new);
* tag == (expected - N) mod 65536: the sample one ring lap older, i.e. the expected one is not
  written yet (the reader caught up);
* anything else: an anomaly, resolved with the newest-sample register (:meth:`RingCursor.sync`):
  the ring overran (the PLC wrote past the expected sample: a gap of exactly the overwritten
  samples), or the slot is corrupt (that one sample is missing), or it is not written yet.

Tags alias after 65536 samples (65.5 s at 1 kHz): the poller re-reads the newest-sample register
whenever the last ring read is older than half a ring lap, so a speculative read never spans
more than one lap. Sequence numbers are uint32 on the wire and unwrapped to Python ints here.

:class:`SampleClock` stamps samples on the host clock from their sequence numbers:
``stamp(i) = anchor + i * T``. The anchor is the lower envelope of ``receive time - i_newest * T``
over the reads that caught up (a sample is never stamped after the host received it); it follows a
device clock that runs slower than the host's by slewing at most ``slew_ppm``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from rbt_common.plc_map import SLOT_REGS, TAG_MOD, U32_MOD, Identity, Slot

__all__ = ["ReadResult", "RingCursor", "SampleClock", "Verdict", "unwrap_u32"]


def unwrap_u32(value: int, reference: int) -> int:
    """The integer nearest to ``reference`` that is congruent to ``value`` mod 2^32."""
    d = ((int(value) - int(reference) + (1 << 31)) % U32_MOD) - (1 << 31)
    return int(reference) + d


class Verdict(Enum):
    CAUGHT_UP = "caught up"  # the read reached a slot not written yet
    MORE = "more"  # every slot read was new: there may be more
    ANOMALY = "anomaly"  # a slot neither new nor one lap old: ask the newest-sample register


@dataclass(frozen=True)
class ReadResult:
    samples: list[tuple[int, Slot]]  # (sequence number, slot) of the new samples, in order
    verdict: Verdict
    anomaly_seq: int | None = None  # the sequence number of the anomalous slot


class RingCursor:
    """Where the node is in the PLC's ring and how many samples it lost (see the module docstring)."""

    def __init__(self, identity: Identity, samples_per_read: int) -> None:
        self.n = identity.ring_slots
        self.base = identity.ring_base
        self.k = max(1, min(int(samples_per_read), self.n))
        #: slots never read right behind the PLC's writing position after an overrun: at a restart
        #: the oldest slots are the next the PLC overwrites (one poll period at most is enough;
        #: 1/16 of the ring leaves ~60 ms at 1 kHz with N = 1024)
        self.margin = max(2, self.n // 16)
        self.next_seq: int | None = None
        self.missing_total = 0

    def plan(self) -> tuple[int, int]:
        """(register address, slot count) of the next read, up to the ring's end (no wrap)."""
        if self.next_seq is None:
            raise RuntimeError("plan() before the first sync()")
        slot = self.next_seq % self.n
        return self.base + slot * SLOT_REGS, min(self.k, self.n - slot)

    def newest(self, newest_u32: int) -> int:
        """The unwrapped sequence number of the PLC's newest sample (-1: none yet)."""
        ref = -1 if self.next_seq is None else self.next_seq - 1
        return unwrap_u32(newest_u32, ref)

    def sync(self, newest_u32: int) -> tuple[int, bool]:
        """Take the newest-sample register into account: (samples skipped, consistent).

        First sync: start with the next sample the PLC writes. Later: when the expected sample
        was overwritten already (overrun), skip to the oldest sample still safe to read and
        return how many were lost. ``consistent`` is False when the PLC is *behind* the samples
        already received (a restart, or a wrong register): the caller decides.
        """
        newest = self.newest(newest_u32)
        if self.next_seq is None:
            self.next_seq = newest + 1
            return 0, True
        if newest < self.next_seq - 1:
            return 0, False
        oldest_safe = newest - self.n + 1 + self.margin
        if self.next_seq < oldest_safe:
            lost = oldest_safe - self.next_seq
            self.next_seq = oldest_safe
            self.missing_total += lost
            return lost, True
        return 0, True

    def skip(self, count: int = 1) -> None:
        """The expected sample(s) are corrupt: count them as missing and move on."""
        if self.next_seq is None:
            raise RuntimeError("skip() before the first sync()")
        self.next_seq += count
        self.missing_total += count

    def restart(self, newest_u32: int) -> None:
        """A new device session (boot id changed): follow its sequence from its newest sample."""
        self.next_seq = None
        self.sync(newest_u32)

    def accept(self, slots: Sequence[Slot]) -> ReadResult:
        """Classify the slots of a read made by :meth:`plan` and advance past the new ones."""
        if self.next_seq is None:
            raise RuntimeError("accept() before the first sync()")
        first = self.next_seq
        new: list[tuple[int, Slot]] = []
        verdict = Verdict.MORE
        anomaly = None
        for j, sl in enumerate(slots):
            seq = first + j
            if sl.tag == seq % TAG_MOD:
                new.append((seq, sl))
                continue
            if sl.tag == (seq - self.n) % TAG_MOD:
                verdict = Verdict.CAUGHT_UP
            else:
                verdict, anomaly = Verdict.ANOMALY, seq
            break
        self.next_seq = first + len(new)
        return ReadResult(new, verdict, anomaly)


class SampleClock:
    """Host stamps of device samples from their sequence numbers (see the module docstring)."""

    def __init__(self, period_s: float, *, slew_ppm: float = 200.0, window_s: float = 2.0,
                 tolerance_s: float = 2e-4) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s = {period_s!r} must be positive")
        self.period_ns = period_s * 1e9
        self.slew_ppm = slew_ppm
        self.window_ns = round(window_s * 1e9)
        self.tolerance_ns = round(tolerance_s * 1e9)
        self.anchor_ns: int | None = None
        self._win_start: int = 0
        self._win_min: int | None = None
        self.slewed_ns = 0  # total forward correction (a device clock slower than the host's)
        self.stepped_back_ns = 0  # total backward steps after the first window (a faster device clock)

    def reset(self) -> None:
        self.anchor_ns = None
        self._win_min = None

    @property
    def anchored(self) -> bool:
        return self.anchor_ns is not None

    def observe(self, newest_index: int, recv_ns: int) -> None:
        """``newest_index`` was the newest sample of the device when the host received it at ``recv_ns``."""
        cand = int(recv_ns) - round(newest_index * self.period_ns)
        if self.anchor_ns is None:
            self.anchor_ns = cand
            self._win_start, self._win_min = int(recv_ns), None
            return
        if cand < self.anchor_ns:
            if recv_ns - self._win_start > self.window_ns:
                self.stepped_back_ns += self.anchor_ns - cand
            self.anchor_ns = cand
        self._win_min = cand if self._win_min is None else min(self._win_min, cand)
        if recv_ns - self._win_start >= self.window_ns:
            excess = self._win_min - self.anchor_ns
            if excess > self.tolerance_ns:
                step = min(excess - self.tolerance_ns, round(self.slew_ppm * 1e-6 * (recv_ns - self._win_start)))
                self.anchor_ns += step
                self.slewed_ns += step
            self._win_start, self._win_min = int(recv_ns), None

    def stamp_ns(self, index: int) -> int:
        if self.anchor_ns is None:
            raise RuntimeError("stamp_ns() before the first observe()")
        return self.anchor_ns + round(index * self.period_ns)
