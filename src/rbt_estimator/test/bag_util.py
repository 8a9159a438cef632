"""Write a simulator run into a sensor bag (tests only; mirrors what `simulate --out` records)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def write_sensor_bag(r: Any, path: Path, block: int = 10, presence_every: int = 100,
                     motor_commands: bool = False, *,
                     cell_states: Sequence[tuple[int, int, str, str]] = (),
                     custom_metadata: Mapping[str, str] | None = None) -> None:
    """motor_commands: also /rbt/motor/command (MotorCommand) at every change of the plant's
    motor_enabled truth, stamped at the first sample with the new state (tests only: the product
    gets the commands from the cell controller). cell_states: (stamp ns, state, test_id, reason)
    written to /rbt/cell/state (CellState) as the cell controller publishes them. custom_metadata:
    the bag's custom data (e.g. sim_util.records(): the rbt.cell_yaml / rbt.plant_yaml records of
    `simulate --out`; none by default, a bag that records no configuration)."""
    from rbt_bag.qos import qos_profile
    from rbt_bag.testing import message
    from rbt_bag.types import typestore
    from rbt_bag.writer import BagWriter

    # messages through rbt_bag.testing.message: the fields set here, every other one at its zero
    # value (the interfaces may gain fields)
    store = typestore()
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    w = BagWriter(path, custom_metadata=dict(custom_metadata or {}))
    q = [qos_profile("reliable", "transient_local", "keep_last", 100)]
    for name, typ in (("/rbt/sensors/roller_speed", "rbt_msgs/msg/SpeedSamples"),
                      ("/rbt/sensors/idler_speed", "rbt_msgs/msg/SpeedSamples"),
                      ("/rbt/sensors/load_cell", "rbt_msgs/msg/ForceSamples"),
                      ("/rbt/sensors/wheel_present", "rbt_msgs/msg/PresenceSwitch")):
        w.add_topic(name, typ, qos=q)
    if motor_commands:
        w.add_topic("/rbt/motor/command", "rbt_msgs/msg/MotorCommand", qos=q)
    if cell_states:
        w.add_topic("/rbt/cell/state", "rbt_msgs/msg/CellState",
                    qos=[qos_profile("reliable", "transient_local", "keep_last", 1)])
    dt = r.sample_period_s

    def hdr(ns: int, frame: str) -> Any:
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    if motor_commands:
        on = np.asarray(r.motor_enabled, dtype=bool)
        for k in [0, *(np.flatnonzero(on[1:] != on[:-1]) + 1).tolist()]:
            ns = round(float(r.t_s[k]) * 1e9)
            c = message("rbt_msgs/msg/MotorCommand", header=hdr(ns, ""), enable=bool(on[k]), reason="test")
            w.write("/rbt/motor/command", store.serialize_cdr(c, "rbt_msgs/msg/MotorCommand"), ns, ns)
    for ns, state, tid, reason in cell_states:
        c = message("rbt_msgs/msg/CellState", header=hdr(ns, ""), state=state, wheel_present=True, motor_on=True,
                    test_id=tid, reason=reason)
        w.write("/rbt/cell/state", store.serialize_cdr(c, "rbt_msgs/msg/CellState"), ns, ns)
    for a in range(0, len(r.t_s), block):
        b = slice(a, a + block)
        ns = round(float(r.t_s[a]) * 1e9)
        log = round(float(r.t_s[min(a + block, len(r.t_s)) - 1]) * 1e9)
        for topic, frame, om, cnt, cpr in (
                ("/rbt/sensors/roller_speed", "roller", r.roller_omega_meas_rad_s, r.roller_count,
                 r.roller_counts_per_rev),
                ("/rbt/sensors/idler_speed", "idler", r.idler_omega_meas_rad_s, r.idler_count, r.idler_counts_per_rev)):
            m = message("rbt_msgs/msg/SpeedSamples", header=hdr(ns, frame), first_index=a, sample_period=dt,
                        angular_velocity=np.asarray(om[b], np.float64), count=np.asarray(cnt[b], np.int64),
                        counts_per_revolution=cpr)
            w.write(topic, store.serialize_cdr(m, "rbt_msgs/msg/SpeedSamples"), log, log)
        m = message("rbt_msgs/msg/ForceSamples", header=hdr(ns, "load_cell"), first_index=a, sample_period=dt,
                    force=np.asarray(r.load_cell_force_meas_n[b], np.float64), range_min=-2500.0, range_max=2500.0)
        w.write("/rbt/sensors/load_cell", store.serialize_cdr(m, "rbt_msgs/msg/ForceSamples"), log, log)
        if a % presence_every == 0:
            p = message("rbt_msgs/msg/PresenceSwitch", header=hdr(ns, "idler"), present=bool(r.wheel_present_meas[a]))
            w.write("/rbt/sensors/wheel_present", store.serialize_cdr(p, "rbt_msgs/msg/PresenceSwitch"), log, log)
    w.close()
