"""builtin_interfaces/Time <-> integer nanoseconds: the one conversion for every message converter.

Duck-typed on the ``sec`` / ``nanosec`` fields, so it serves rclpy messages and the rosbags
typestore's classes alike (no ROS import at module load: the offline tools run without a
sourced ROS environment). Stamps are ints of nanoseconds (``rbt_common.stamps``).
"""

from __future__ import annotations

from typing import Any

from rbt_common.stamps import from_sec_nanosec, to_sec_nanosec

__all__ = ["set_stamp", "stamp_ns", "time_msg"]


def stamp_ns(t: Any) -> int:
    """The stamp [ns] of a builtin_interfaces/Time (or anything with sec and nanosec)."""
    return from_sec_nanosec(t.sec, t.nanosec)


def set_stamp(t: Any, ns: int) -> None:
    """Write stamp ns [ns] into a builtin_interfaces/Time in place."""
    t.sec, t.nanosec = to_sec_nanosec(ns)


def time_msg(ns: int, cls: Any = None) -> Any:
    """A new Time of stamp ns; cls: the Time class to build (default rclpy's builtin_interfaces Time)."""
    if cls is None:
        from builtin_interfaces.msg import Time

        cls = Time
    sec, nanosec = to_sec_nanosec(ns)
    return cls(sec=sec, nanosec=nanosec)
