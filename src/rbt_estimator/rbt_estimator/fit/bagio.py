"""Read a cell bag into plain arrays and estimator input blocks (rosbags types stored in the bag).

One bag may hold several wheel stations (namespaces such as ``/rbt`` or ``/rbt/left`` and
``/rbt/right``): a station is every prefix that has ``<prefix>/sensors/roller_speed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rbt_estimator.core.types import CalibrationRecord, ForceBlock, MotorEvent, PresenceSample, SpeedBlock
from rbt_estimator.fit.errors import BagContentError
from rbt_estimator.ros import convert

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

ROLLER = "sensors/roller_speed"
IDLER = "sensors/idler_speed"
LOAD_CELL = "sensors/load_cell"
WHEEL_PRESENT = "sensors/wheel_present"
MOTOR = "motor/command"
TRUTH = "sim/truth"
ESTIMATE = "estimate"
CALIBRATION = "calibration"
CELL_STATE = "cell/state"
TEST_RESULT = "test/result"

#: CellState constants (rbt_msgs/msg/CellState)
STATE_NAMES = {0: "IDLE", 1: "WAITING_FOR_WHEEL", 2: "SPINNING_UP", 3: "READY", 4: "CALIBRATING",
               5: "TESTING", 6: "STOPPED", 7: "FAULT", 8: "EMERGENCY_STOP"}
STATE_TESTING = 5


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


@dataclass(frozen=True)
class CellStateEvent:
    stamp_ns: int
    state: int
    test_id: str
    reason: str
    #: the vehicle and tire of the test in ``test_id`` as the start_test request named them
    #: ('' = not given, or a bag recorded before CellState had these fields)
    vehicle_id: str = ""
    tire_id: str = ""


@dataclass
class StationData:
    """Everything one station's topics hold, in time order."""

    namespace: str
    #: estimator input in bag order, motor on/off commands (``motor/command``) as MotorEvent
    #: exactly as the ``estimate`` CLI passes them (known inputs of the filter)
    blocks: list[SpeedBlock | ForceBlock | PresenceSample | MotorEvent] = field(default_factory=list)
    #: number of motor/command messages; None when the station has no such topic
    motor_commands: int | None = None
    states: list[CellStateEvent] = field(default_factory=list)
    truth: dict[str, FloatArray] = field(default_factory=dict)
    truth_scalars: dict[str, float] = field(default_factory=dict)
    estimate: dict[str, FloatArray] = field(default_factory=dict)
    calibrations: list[CalibrationRecord] = field(default_factory=list)
    test_results: list[dict[str, Any]] = field(default_factory=list)
    #: calibration-topic records marked valid but refused (implausible Jc), with the reason
    refused_calibrations: list[str] = field(default_factory=list)

    @property
    def side(self) -> str:
        """'left' / 'right' when the namespace ends so (an axle), else the namespace."""
        last = self.namespace.rstrip("/").rsplit("/", 1)[-1]
        return last if last in ("left", "right") else self.namespace


@dataclass
class BagData:
    path: Path
    custom_data: dict[str, str]
    stations: dict[str, StationData]


def _concat(chunks: dict[str, list[Any]]) -> dict[str, FloatArray]:
    return {k: np.concatenate([np.asarray(p, dtype=np.float64) for p in parts])
            for k, parts in chunks.items() if parts}


def _grid_times(first: list[tuple[int, int, float]]) -> FloatArray:
    """Sample times [ns as float] of consecutive blocks (stamp, n, period)."""
    parts = [st + np.arange(n) * (dt * 1e9) for st, n, dt in first]
    return np.concatenate(parts) if parts else np.zeros(0)


def _calibration_of(msg: Any) -> CalibrationRecord:
    try:  # the whole record (load-cell noise, drive characteristic) when the bag's type has it
        return convert.calibration_from_msg(msg)
    except AttributeError:  # an older InertiaCalibration: the fields it has
        pass
    return CalibrationRecord(
        float(msg.inertia_jc), float(msg.inertia_jc_stddev), int(msg.sample_count),
        float(msg.residual_rms), str(msg.method), bool(msg.valid), str(msg.message),
        int(msg.stamp.sec) * 1_000_000_000 + int(msg.stamp.nanosec),
        str(getattr(msg, "data_source", "bag")), str(getattr(msg, "tester_configuration", "")))


def _checked(rec: CalibrationRecord, st: StationData) -> CalibrationRecord:
    """A topic record marked valid with an implausible Jc (CalibrationRecord.problem) is kept as
    invalid, never used; the refusal is noted on the station."""
    problem = rec.problem()
    if problem is None:
        return rec
    st.refused_calibrations.append(f"{st.namespace}/{CALIBRATION} record refused: {problem}")
    return replace(rec, valid=False, message=f"refused by the fit: {problem} (record said: {rec.message})")


def read_bag(path: str | Path) -> BagData:
    """Read every station of a bag. BagContentError when there is no station at all."""
    from rbt_bag.reader import open_bag

    p = Path(path)
    with open_bag(p) as bag:
        topics = bag.topics()
        prefixes = sorted(t[: -len(ROLLER)].rstrip("/") for t in topics if t.endswith("/" + ROLLER) or t == ROLLER)
        if not prefixes:
            raise BagContentError(f"{p}: no '<namespace>/{ROLLER}' topic; topics: {sorted(topics)}")
        stations = {ns: StationData(ns) for ns in prefixes}
        route: dict[str, tuple[str, str]] = {}
        for ns in prefixes:
            for rel in (ROLLER, IDLER, LOAD_CELL, WHEEL_PRESENT, MOTOR, TRUTH, ESTIMATE, CALIBRATION, CELL_STATE,
                        TEST_RESULT):
                name = f"{ns}/{rel}"
                if name in topics:
                    route[name] = (ns, rel)
            if f"{ns}/{MOTOR}" in topics:
                stations[ns].motor_commands = 0
        truth_parts: dict[str, dict[str, list[Any]]] = {ns: {} for ns in prefixes}
        truth_grid: dict[str, list[tuple[int, int, float]]] = {ns: [] for ns in prefixes}
        est_parts: dict[str, dict[str, list[Any]]] = {ns: {} for ns in prefixes}
        est_grid: dict[str, list[tuple[int, int, float]]] = {ns: [] for ns in prefixes}
        for m in bag.messages(list(route)):
            ns, rel = route[m.topic]
            st = stations[ns]
            msg = bag.deserialize(m.data, m.msgtype)
            if rel in (ROLLER, IDLER):
                sensor = "roller" if rel == ROLLER else "idler"
                st.blocks.append(SpeedBlock(sensor, _stamp_ns(msg.header), int(msg.first_index),
                                            float(msg.sample_period), np.asarray(msg.angular_velocity, float),
                                            np.asarray(msg.count, dtype=np.int64), int(msg.counts_per_revolution)))
            elif rel == LOAD_CELL:
                st.blocks.append(ForceBlock(_stamp_ns(msg.header), int(msg.first_index), float(msg.sample_period),
                                            np.asarray(msg.force, float)))
            elif rel == WHEEL_PRESENT:
                st.blocks.append(PresenceSample(_stamp_ns(msg.header), bool(msg.present)))
            elif rel == MOTOR:
                st.blocks.append(convert.motor_event(msg))
                st.motor_commands = (st.motor_commands or 0) + 1
            elif rel == TRUTH:
                d = truth_parts[ns]
                for k in ("roller_angular_velocity", "roller_angular_acceleration", "wheel_angular_velocity",
                          "slip", "friction_force", "brake_torque", "load_cell_force", "idler_angular_velocity"):
                    if hasattr(msg, k):
                        d.setdefault(k, []).append(getattr(msg, k))
                truth_grid[ns].append((_stamp_ns(msg.header), len(msg.slip), float(msg.sample_period)))
                st.truth_scalars = {"wheel_load_n": float(msg.wheel_load), "normal_force_n": float(msg.normal_force),
                                    "inertia_jc_kg_m2": float(msg.inertia_jc)}
            elif rel == ESTIMATE:
                d = est_parts[ns]
                for k in ("roller_angular_acceleration", "slip", "brake_force", "brake_force_corrected", "mu",
                          "mu_corrected", "mu_tire", "sample_status", "roller_angular_velocity",
                          "idler_angular_velocity"):
                    if hasattr(msg, k):
                        d.setdefault(k, []).append(getattr(msg, k))
                d.setdefault("inertia_jc", []).append(np.full(len(msg.slip), float(msg.inertia_jc)))
                est_grid[ns].append((_stamp_ns(msg.header), len(msg.slip), float(msg.sample_period)))
            elif rel == CALIBRATION:
                st.calibrations.append(_checked(_calibration_of(msg), st))
            elif rel == CELL_STATE:
                st.states.append(CellStateEvent(_stamp_ns(msg.header), int(msg.state), str(msg.test_id),
                                                str(msg.reason), str(getattr(msg, "vehicle_id", "")).strip(),
                                                str(getattr(msg, "tire_id", "")).strip()))
            elif rel == TEST_RESULT:
                st.test_results.append({k: getattr(msg, k) for k in (
                    "test_id", "peak_brake_force", "peak_brake_force_corrected", "peak_efficiency",
                    "peak_efficiency_corrected", "slip_at_peak", "cutoff_reason", "duration", "vehicle_id",
                    "tire_id") if hasattr(msg, k)})
        for ns in prefixes:
            st = stations[ns]
            if truth_grid[ns]:
                st.truth = _concat(truth_parts[ns])
                st.truth["t_ns"] = _grid_times(truth_grid[ns])
            if est_grid[ns]:
                st.estimate = _concat(est_parts[ns])
                st.estimate["t_ns"] = _grid_times(est_grid[ns])
        return BagData(p, bag.custom_data, stations)


def last_valid_calibration(st: StationData) -> CalibrationRecord | None:
    good = [c for c in st.calibrations if c.valid and math.isfinite(c.inertia_jc_kg_m2)]
    return good[-1] if good else None
