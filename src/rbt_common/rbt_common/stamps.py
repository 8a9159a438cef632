"""Integer-nanosecond time stamps (ROS-free).

Every stamp in rbt is an ``int`` of nanoseconds (``*_ns``); durations and times in seconds are
floats (``*_s``). The conversions live here so that a name means one thing everywhere:
``NS_PER_S`` is the number of nanoseconds in a second. Message ``Time`` fields (sec, nanosec)
are converted by ``rbt_tools.stamps`` (the ROS side) with `to_sec_nanosec` / `from_sec_nanosec`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

NS_PER_S = 1_000_000_000  # nanoseconds per second

__all__ = ["NS_PER_S", "from_sec_nanosec", "ns_to_s", "s_to_ns", "sample_stamps_ns", "to_sec_nanosec"]


def s_to_ns(t_s: float) -> int:
    """Seconds -> integer nanoseconds, rounded to the nearest (half to even, as `round`)."""
    return round(t_s * NS_PER_S)


def ns_to_s(t_ns: int) -> float:
    """Integer nanoseconds -> seconds (correctly rounded)."""
    return t_ns / NS_PER_S


def to_sec_nanosec(t_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a stamp, nanosec in [0, 1e9) (the fields of builtin_interfaces/Time)."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return sec, nanosec


def from_sec_nanosec(sec: int, nanosec: int) -> int:
    """The stamp [ns] of (sec, nanosec)."""
    return int(sec) * NS_PER_S + int(nanosec)


def sample_stamps_ns(stamp_ns: int, n: int, period_s: float) -> npt.NDArray[np.int64]:
    """Stamps [ns] of the n samples of a block whose first sample is at stamp_ns.

    Sample i is at ``stamp_ns + round(i * (period_s * 1e9))`` (rounded half to even)."""
    return stamp_ns + np.round(np.arange(n) * (period_s * NS_PER_S)).astype(np.int64)
