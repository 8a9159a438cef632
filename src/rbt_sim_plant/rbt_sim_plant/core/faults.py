"""Sensor fault injection for the live node (ROS-free): dead, frozen or saturated streams.

The mode numbers are those of ``rbt_msgs/srv/InjectFault`` (the node's ``sim/inject_fault``):

* ``DEAD`` — the stream publishes nothing (:meth:`SensorFaults.dead`); the simulation and the
  sample index go on, so the consumer sees a ``first_index`` gap when the fault is cleared.
* ``FREEZE`` — messages continue with the value of the last sample before the fault: load cell
  force held; encoder count held and angular velocity 0 (the count-difference speed of a stuck
  encoder); wheel switch state held. When cleared, counts resume at the true cumulative count.
* ``SATURATE_HIGH`` / ``SATURATE_LOW`` — load cell only: every sample at ``range_max`` /
  ``range_min`` (an overloaded or shorted bridge).

Only the measurement fields of a :class:`SampleBlock` change; the truth fields never do.
"""

from __future__ import annotations

import dataclasses
from enum import IntEnum

import numpy as np

from rbt_sim_plant.core.errors import FaultError
from rbt_sim_plant.core.simulator import SampleBlock

__all__ = ["SENSORS", "FaultMode", "SensorFaults"]

#: sensor names = the streams ``sensors/<name>``
SENSORS = ("roller_speed", "idler_speed", "load_cell", "wheel_present")


class FaultMode(IntEnum):
    NONE = 0
    DEAD = 1
    FREEZE = 2
    SATURATE_HIGH = 3
    SATURATE_LOW = 4


_ALLOWED: dict[str, frozenset[FaultMode]] = {
    "roller_speed": frozenset({FaultMode.NONE, FaultMode.DEAD, FaultMode.FREEZE}),
    "idler_speed": frozenset({FaultMode.NONE, FaultMode.DEAD, FaultMode.FREEZE}),
    "load_cell": frozenset(FaultMode),
    "wheel_present": frozenset({FaultMode.NONE, FaultMode.DEAD, FaultMode.FREEZE}),
}


class SensorFaults:
    """Current fault of each sensor and the values a freeze holds."""

    def __init__(self, load_cell_range_n: tuple[float, float]) -> None:
        self._range = load_cell_range_n
        self._mode: dict[str, FaultMode] = dict.fromkeys(SENSORS, FaultMode.NONE)
        # last output sample of each stream: roller/idler (count, omega), load cell force, switch
        self._last_count: dict[str, int | None] = {"roller_speed": None, "idler_speed": None}
        self._last_force: float | None = None
        self._last_switch: bool | None = None
        self._held: dict[str, float | int | bool | None] = {}

    def set(self, sensor: str, mode: int) -> None:
        """Set the fault of ``sensor`` (``"all"`` with NONE clears every fault).

        Raises:
            FaultError: unknown sensor or mode, or a mode that does not apply to the sensor.
        """
        try:
            m = FaultMode(mode)
        except ValueError:
            raise FaultError(f"mode = {mode!r}: allowed {', '.join(f'{x.value} ({x.name})' for x in FaultMode)}") \
                from None
        if sensor == "all":
            if m is not FaultMode.NONE:
                raise FaultError(f"sensor = 'all' with mode = {m.name}: 'all' only with NONE (clear every fault)")
            for s in SENSORS:
                self._mode[s] = FaultMode.NONE
            self._held.clear()
            return
        if sensor not in self._mode:
            raise FaultError(f"sensor = {sensor!r}: allowed {', '.join(SENSORS)} or 'all'")
        if m not in _ALLOWED[sensor]:
            raise FaultError(f"sensor = {sensor!r} with mode = {m.name}: allowed "
                             f"{', '.join(x.name for x in sorted(_ALLOWED[sensor]))}")
        if m is FaultMode.FREEZE and self._mode[sensor] is not FaultMode.FREEZE:
            self._held[sensor] = self._last_value(sensor)
        self._mode[sensor] = m

    def mode(self, sensor: str) -> FaultMode:
        return self._mode[sensor]

    def dead(self, sensor: str) -> bool:
        return self._mode[sensor] is FaultMode.DEAD

    def active(self) -> dict[str, FaultMode]:
        return {s: m for s, m in self._mode.items() if m is not FaultMode.NONE}

    def _last_value(self, sensor: str) -> float | int | bool | None:
        if sensor == "load_cell":
            return self._last_force
        if sensor == "wheel_present":
            return self._last_switch
        return self._last_count[sensor]

    def apply(self, block: SampleBlock) -> SampleBlock:
        """The block as the faulty sensors report it (truth fields unchanged)."""
        n = len(block)
        if n == 0:
            return block
        changes: dict[str, object] = {}
        for sensor, count_f, omega_f in (("roller_speed", "roller_count", "roller_omega_meas_rad_s"),
                                         ("idler_speed", "idler_count", "idler_omega_meas_rad_s")):
            if self._mode[sensor] is FaultMode.FREEZE:
                held = self._held.get(sensor)
                c0 = int(getattr(block, count_f)[0]) if held is None else int(held)
                self._held[sensor] = c0
                changes[count_f] = np.full(n, c0, dtype=np.int64)
                changes[omega_f] = np.zeros(n)
        lc = self._mode["load_cell"]
        if lc is FaultMode.FREEZE:
            held = self._held.get("load_cell")
            f0 = float(block.load_cell_force_meas_n[0]) if held is None else float(held)
            self._held["load_cell"] = f0
            changes["load_cell_force_meas_n"] = np.full(n, f0)
        elif lc is FaultMode.SATURATE_HIGH:
            changes["load_cell_force_meas_n"] = np.full(n, self._range[1])
        elif lc is FaultMode.SATURATE_LOW:
            changes["load_cell_force_meas_n"] = np.full(n, self._range[0])
        if self._mode["wheel_present"] is FaultMode.FREEZE:
            held = self._held.get("wheel_present")
            b0 = bool(block.wheel_present_meas[0]) if held is None else bool(held)
            self._held["wheel_present"] = b0
            changes["wheel_present_meas"] = np.full(n, b0, dtype=np.bool_)
        out = dataclasses.replace(block, **changes) if changes else block  # type: ignore[arg-type]
        self._last_count["roller_speed"] = int(out.roller_count[-1])
        self._last_count["idler_speed"] = int(out.idler_count[-1])
        self._last_force = float(out.load_cell_force_meas_n[-1])
        self._last_switch = bool(out.wheel_present_meas[-1])
        return out
