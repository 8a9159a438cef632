"""rbt_msgs block messages -> per-sample CDR messages (``rbt_tools.core.per_sample``).

The one conversion of the live bridge (``foxglove_bridge``) and the offline tool (``per_sample``).
Duck-typed on the field names, so rclpy messages and the rosbags typestore's classes convert alike
(no ROS import at module load); malformed messages raise ``rbt_common.errors.BlockError``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rbt_common.blocks import IDLER, ROLLER

from rbt_tools.core.per_sample import (
    ESTIMATE_FIELDS,
    SAMPLE_TOPICS,
    EstimateBlock,
    SampleMessages,
    estimate_samples,
    force_samples,
    speed_samples,
)
from rbt_tools.sensor_blocks import force_block, speed_block
from rbt_tools.stamps import stamp_ns

__all__ = ["BLOCK_TYPES", "estimate_block", "expand"]

#: block topic (relative) -> its message type
BLOCK_TYPES: dict[str, str] = {
    "sensors/roller_speed": "rbt_msgs/msg/SpeedSamples",
    "sensors/idler_speed": "rbt_msgs/msg/SpeedSamples",
    "sensors/load_cell": "rbt_msgs/msg/ForceSamples",
    "estimate": "rbt_msgs/msg/BrakeEstimate",
}
assert set(BLOCK_TYPES) == set(SAMPLE_TOPICS)


def _floats(values: Any) -> Any:
    return np.asarray(values, dtype=np.float64)


def estimate_block(msg: Any) -> EstimateBlock:
    """BrakeEstimate -> EstimateBlock (fields a message of an older estimator lacks: empty)."""
    columns = {name: _floats(getattr(msg, name, ())) for name in ESTIMATE_FIELDS}
    return EstimateBlock(stamp_ns=stamp_ns(msg.header.stamp), first_index=int(msg.first_index),
                         sample_period_s=float(msg.sample_period),
                         sample_status=np.asarray(getattr(msg, "sample_status", ()), dtype=np.uint32),
                         status=int(msg.status), **columns)


def expand(topic: str, msg: Any) -> SampleMessages:
    """The per-sample messages of one block ``msg`` of block topic ``topic`` (relative name)."""
    frame_id = str(msg.header.frame_id)
    if topic == "sensors/roller_speed":
        return speed_samples(speed_block(msg, ROLLER), frame_id)
    if topic == "sensors/idler_speed":
        return speed_samples(speed_block(msg, IDLER), frame_id)
    if topic == "sensors/load_cell":
        return force_samples(force_block(msg), frame_id)
    if topic == "estimate":
        return estimate_samples(estimate_block(msg), frame_id)
    raise KeyError(f"{topic!r} is not a block topic; block topics: {sorted(BLOCK_TYPES)}")
