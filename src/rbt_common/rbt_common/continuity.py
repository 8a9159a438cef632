"""Stream integrity: is a sample block part of the stream we follow? (ROS-free, pure)

A sensor stream numbers its samples (``first_index``) and stamps them; within one stream the two
move together: a block that follows index ``i`` is stamped ``period`` later per index. A second
publisher on the same topic (a foreign tool, a replayed bag, a second plant), or a sensor whose
index or clock jumps, breaks that relation. :func:`check` follows one stream (the **locked**
track) and judges every block against it:

* **accept** -- it continues the track: the next index with the expected stamp, a plausible gap
  (indices missing, the stamp advanced with them, at most ``max_gap_s``), or an older block with
  a consistent stamp (a duplicate or a late block: the consumer's own duplicate handling);
* **foreign** -- its stamp disagrees with its index by more than ``stamp_tolerance_s``, its
  sample period differs, or its index jumps by more than ``max_gap_s``: the block is dropped
  (the caller flags and logs it). Foreign blocks form a **candidate** track;
* **switch** -- the locked track fell silent while the candidate delivered ``switch_after_s``
  of samples that continue each other and lie after the locked track in time: the candidate
  becomes the locked track (a restarted sensor, a re-based clock). The first samples of the
  candidate up to that amount stay dropped (``skip``), whatever the block split, so a consumer's
  batch and streaming paths agree.

So a foreign stream never takes a live stream over: every block of the locked track resets the
candidate's count. Decisions depend on the stream's own blocks only, in their order, and count
samples (not blocks).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from rbt_common.stamps import NS_PER_S

__all__ = ["GuardLimits", "StreamGuard", "Track", "Verdict", "check"]


class Verdict(enum.Enum):
    ACCEPT = "accept"
    FOREIGN = "foreign"
    SWITCH = "switch"


@dataclass(frozen=True)
class GuardLimits:
    """Tolerances of :func:`check` (defaults: 1 kHz sensors stamped by their DAQ; see the module doc)."""

    #: a block's stamp may differ this much from the stamp its index implies [s] (DAQ clock
    #: jitter and drift over a gap; a second publisher started at another time is seconds off)
    stamp_tolerance_s: float = 0.05
    #: longest plausible gap (missing samples) or late block [s]; longer is a jump
    max_gap_s: float = 2.0
    #: a candidate delivering this much while the locked track is silent takes over [s]
    switch_after_s: float = 0.25


@dataclass(frozen=True)
class Track:
    """Where a stream goes next: the index and stamp of its next sample, its period."""

    next_index: int
    next_stamp_ns: int
    period_s: float
    last_stamp_ns: int  # stamp of its newest sample

    @staticmethod
    def of(stamp_ns: int, first_index: int, n: int, period_s: float) -> Track:
        return Track(first_index + n, stamp_ns + round(n * period_s * NS_PER_S), period_s,
                     stamp_ns + round((n - 1) * period_s * NS_PER_S))

    def judge(self, stamp_ns: int, first_index: int, period_s: float, lim: GuardLimits) -> str:
        """'' when the block is consistent with the track, else why not."""
        if not math.isclose(period_s, self.period_s, rel_tol=1e-9):
            return f"sample period {period_s:g} s, the stream's is {self.period_s:g} s"
        d = first_index - self.next_index
        expected = self.next_stamp_ns + round(d * period_s * NS_PER_S)
        dt_s = (stamp_ns - expected) / NS_PER_S
        if abs(dt_s) > lim.stamp_tolerance_s:
            return (f"index {first_index} stamped {dt_s:+.3f} s off the stream's time for that index "
                    f"(next index {self.next_index})")
        if abs(d) * period_s > lim.max_gap_s:
            what = "ahead of" if d > 0 else "behind"
            return f"index {first_index} is {abs(d) * period_s:.3f} s {what} the stream (next index {self.next_index})"
        return ""

    def advanced(self, stamp_ns: int, first_index: int, n: int, period_s: float) -> Track:
        if first_index + n <= self.next_index:
            return self  # an old block: the track stays where it is
        return Track.of(stamp_ns, first_index, n, period_s)


@dataclass(frozen=True)
class StreamGuard:
    """The locked track of one stream and the candidate track of foreign blocks."""

    locked: Track | None = None
    candidate: Track | None = None
    candidate_samples: int = 0  # candidate samples since the locked track's last block
    foreign_blocks: int = 0  # blocks judged foreign so far
    switches: int = 0
    last_reason: str = ""  # why the last foreign block (or switch) was judged so


def check(g: StreamGuard, stamp_ns: int, first_index: int, n: int, period_s: float, *,
          lim: GuardLimits = GuardLimits()) -> tuple[StreamGuard, Verdict, int, str]:
    """Judge one block of ``n`` samples: (new guard, verdict, samples to skip, why).

    ``skip`` is the number of leading samples of the block to drop (all of a foreign block;
    on a switch those the candidate still needed to reach ``switch_after_s``)."""
    if n <= 0:
        return g, Verdict.ACCEPT, 0, ""
    if g.locked is None:
        return replace(g, locked=Track.of(stamp_ns, first_index, n, period_s)), Verdict.ACCEPT, 0, ""
    locked = g.locked
    why = locked.judge(stamp_ns, first_index, period_s, lim)
    if not why:
        return (replace(g, locked=locked.advanced(stamp_ns, first_index, n, period_s), candidate_samples=0),
                Verdict.ACCEPT, 0, "")
    cand, count = g.candidate, g.candidate_samples
    if cand is None or cand.judge(stamp_ns, first_index, period_s, lim) or first_index + n <= cand.next_index:
        cand, count = Track.of(stamp_ns, first_index, n, period_s), 0
    else:
        cand = cand.advanced(stamp_ns, first_index, n, period_s)
    need = max(0, round(lim.switch_after_s / period_s) - count)
    g = replace(g, candidate=cand, candidate_samples=count + n, foreign_blocks=g.foreign_blocks + 1,
                last_reason=why)
    if need < n and stamp_ns > locked.last_stamp_ns:
        # the locked track stayed silent while the candidate delivered switch_after_s: it takes over
        why = f"{why}: the stream continues on the new track (the old one fell silent)"
        g = replace(g, locked=cand, candidate=None, candidate_samples=0, switches=g.switches + 1, last_reason=why)
        return g, Verdict.SWITCH, need, why
    return g, Verdict.FOREIGN, n, why
