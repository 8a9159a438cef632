"""rbt_msgs sensor messages -> the shared sample blocks of ``rbt_common.blocks``.

The one message-to-block conversion of the estimator (live node, offline tools) and the driver.
Duck-typed on the field names, so rclpy messages and the rosbags typestore's classes convert
alike; malformed messages raise ``rbt_common.errors.BlockError``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rbt_common.blocks import IDLER, ROLLER, ForceBlock, MotorEvent, PresenceSample, SpeedBlock
from rbt_common.errors import BlockError

from rbt_tools.stamps import stamp_ns

__all__ = ["force_block", "motor_event", "presence_sample", "speed_block"]


def speed_block(msg: Any, sensor: str) -> SpeedBlock:
    """SpeedSamples -> SpeedBlock of sensor ROLLER or IDLER."""
    if sensor not in (ROLLER, IDLER):
        raise BlockError(f"sensor = {sensor!r}: must be {ROLLER!r} or {IDLER!r}")
    return SpeedBlock(sensor, stamp_ns(msg.header.stamp), int(msg.first_index), float(msg.sample_period),
                      np.asarray(msg.angular_velocity, dtype=np.float64), np.asarray(msg.count, dtype=np.int64),
                      int(msg.counts_per_revolution))


def force_block(msg: Any) -> ForceBlock:
    """ForceSamples -> ForceBlock (with the range the load cell reports, NaN when absent)."""
    return ForceBlock(stamp_ns(msg.header.stamp), int(msg.first_index), float(msg.sample_period),
                      np.asarray(msg.force, dtype=np.float64), float(getattr(msg, "range_min", math.nan)),
                      float(getattr(msg, "range_max", math.nan)))


def presence_sample(msg: Any) -> PresenceSample:
    """PresenceSwitch -> PresenceSample."""
    return PresenceSample(stamp_ns(msg.header.stamp), bool(msg.present))


def motor_event(msg: Any) -> MotorEvent:
    """MotorCommand -> MotorEvent (the header stamp is the time the command takes effect)."""
    return MotorEvent(stamp_ns(msg.header.stamp), bool(msg.enable))
