"""Field dicts of rbt_sim_plant.topics -> rclpy messages (no maths here)."""

from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from rbt_msgs.msg import ForceSamples, PlantTruth, PresenceSwitch, SpeedSamples
from rbt_sim_plant.topics import IDLER_SPEED, LOAD_CELL, ROLLER_SPEED, TRUTH, WHEEL_PRESENT

MSG_CLASSES: dict[str, Any] = {
    ROLLER_SPEED: SpeedSamples,
    IDLER_SPEED: SpeedSamples,
    LOAD_CELL: ForceSamples,
    WHEEL_PRESENT: PresenceSwitch,
    TRUTH: PlantTruth,
}


def to_msg(topic: str, fields: dict[str, Any]) -> Any:
    msg = MSG_CLASSES[topic]()
    for name, value in fields.items():
        if name == "header":
            msg.header = Header(stamp=Time(sec=int(value["stamp"]["sec"]), nanosec=int(value["stamp"]["nanosec"])),
                                frame_id=value["frame_id"])
        elif hasattr(value, "tolist"):
            setattr(msg, name, value.tolist())
        else:
            setattr(msg, name, value)
    return msg
