"""Topic names, QoS and the block -> message-field mapping shared by the live node and the bag writer.

No rclpy and no message classes here: :func:`block_messages` returns plain field dictionaries
(numpy arrays for sequences) that ``ros/convert.py`` copies into rclpy messages and
``offline/simulate_cli.py`` into rosbags dataclasses, so both paths carry the same content.

Stamps: ``stamp_ns = time_offset_ns + round(t_s * 1e9)`` where ``t_s`` is the time of the first
sample of the block from the scenario start (integer nanoseconds from a fixed epoch: the
scenario's ``time_offset_ns``, default 0; the live node uses its clock at start instead).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from rbt_common.stamps import s_to_ns, to_sec_nanosec

from rbt_sim_plant.core.params import PlantParams
from rbt_sim_plant.core.simulator import SampleBlock

ROLLER_SPEED = "sensors/roller_speed"
IDLER_SPEED = "sensors/idler_speed"
LOAD_CELL = "sensors/load_cell"
WHEEL_PRESENT = "sensors/wheel_present"
TRUTH = "sim/truth"
MOTOR_COMMAND = "motor/command"

MSGTYPES = {
    ROLLER_SPEED: "rbt_msgs/msg/SpeedSamples",
    IDLER_SPEED: "rbt_msgs/msg/SpeedSamples",
    LOAD_CELL: "rbt_msgs/msg/ForceSamples",
    WHEEL_PRESENT: "rbt_msgs/msg/PresenceSwitch",
    TRUTH: "rbt_msgs/msg/PlantTruth",
}

#: sensors and truth: reliable, transient local, keep last 100 (late subscribers lose no blocks)
SENSOR_QOS_DEPTH = 100


def stamp(ns: int) -> dict[str, int]:
    sec, nanosec = to_sec_nanosec(ns)
    return {"sec": sec, "nanosec": nanosec}


def header(ns: int, frame_id: str) -> dict[str, Any]:
    return {"stamp": stamp(ns), "frame_id": frame_id}


@dataclass
class SwitchState:
    """Publication schedule of the wheel-present switch: on every change and every period."""

    period_ns: int
    last_value: bool | None = None
    last_pub_ns: int | None = None

    def events(self, block: SampleBlock, time_offset_ns: int) -> list[tuple[int, bool]]:
        out: list[tuple[int, bool]] = []
        vals = block.wheel_present_meas.tolist()
        ts = block.t_s.tolist()
        for t, v in zip(ts, vals, strict=True):
            ns = time_offset_ns + s_to_ns(t)
            due = self.last_pub_ns is None or ns - self.last_pub_ns >= self.period_ns
            if v != self.last_value or due:
                out.append((ns, bool(v)))
                self.last_value = bool(v)
                self.last_pub_ns = ns
        return out


def block_messages(block: SampleBlock, params: PlantParams, time_offset_ns: int,
                   switch: SwitchState, with_truth: bool = True) -> list[tuple[str, int, dict[str, Any]]]:
    """(relative topic, stamp_ns, fields) of every message one block produces, in publish order."""
    if len(block) == 0:
        return []
    ns = time_offset_ns + s_to_ns(float(block.t_s[0]))
    T = params.sample_period_s
    c = params.cell
    out: list[tuple[str, int, dict[str, Any]]] = [
        (ROLLER_SPEED, ns, {
            "header": header(ns, "roller"), "first_index": block.first_index, "sample_period": T,
            "angular_velocity": block.roller_omega_meas_rad_s, "count": block.roller_count,
            "counts_per_revolution": c.roller_encoder_counts_per_rev}),
        (IDLER_SPEED, ns, {
            "header": header(ns, "idler"), "first_index": block.first_index, "sample_period": T,
            "angular_velocity": block.idler_omega_meas_rad_s, "count": block.idler_count,
            "counts_per_revolution": c.idler_encoder_counts_per_rev}),
        (LOAD_CELL, ns, {
            "header": header(ns, "load_cell"), "first_index": block.first_index, "sample_period": T,
            "force": block.load_cell_force_meas_n, "range_min": c.load_cell_range_min_n,
            "range_max": c.load_cell_range_max_n}),
    ]
    for sns, present in switch.events(block, time_offset_ns):
        out.append((WHEEL_PRESENT, sns, {"header": header(sns, "wheel_switch"), "present": present}))
    if with_truth:
        out.append((TRUTH, ns, {
            "header": header(ns, "truth"), "first_index": block.first_index, "sample_period": T,
            "roller_angular_velocity": block.roller_omega_rad_s,
            "roller_angular_acceleration": block.roller_alpha_rad_s2,
            "wheel_angular_velocity": block.wheel_omega_rad_s,
            "slip": block.slip,
            "friction_force": block.friction_force_n,
            "brake_torque": block.brake_torque_nm,
            "load_cell_force": block.load_cell_force_n,
            "wheel_load": params.vehicle.wheel_load_n,
            "normal_force": params.normal_force_n,
            "inertia_jc": params.inertia_jc_kg_m2,
            "idler_angular_velocity": block.idler_omega_rad_s,
            "motor_torque": block.motor_torque_nm,
            "wheel_present": np.asarray(block.wheel_present, dtype=np.bool_),
        }))
    return out
