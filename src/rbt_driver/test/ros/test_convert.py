"""The driver's message conversion (ros/convert.py) on the generated rbt_msgs classes: the start_test
request's vehicle and tire reach CellState, TestResult and the result record."""

from __future__ import annotations

import json
import math

import pytest

msg = pytest.importorskip("rbt_msgs.msg")
srv = pytest.importorskip("rbt_msgs.srv")

from rbt_driver.core.types import Cell, Mode, StateAction, TestResult  # noqa: E402
from rbt_driver.ros.convert import fill_result, fill_state, result_dict  # noqa: E402


def _result() -> TestResult:
    return TestResult("t7", Mode.INSPECTION, 1_000_000_000, 3_500_000_000, 3200.0, 3250.0, 0.68, 0.7, 0.09, 0.61,
                      0.27, math.nan, "slip cut-off 27.4 %", False, 2500, vehicle_id="WVW ZZZ 1K", tire_id="DOT 4521")


def test_the_request_has_the_fields() -> None:
    req = srv.StartTest.Request(test_id="t7", mode=0, vehicle_id="WVW ZZZ 1K", tire_id="DOT 4521")
    assert (req.vehicle_id, req.tire_id) == ("WVW ZZZ 1K", "DOT 4521")
    assert srv.StartTest.Request().vehicle_id == "" == srv.StartTest.Request().tire_id  # '' = unknown


def test_cell_state_carries_the_test_ids() -> None:
    a = StateAction(Cell.TESTING, "test t7 started (inspection mode)", True, True, "t7", ("x",),
                    vehicle_id="WVW ZZZ 1K", tire_id="DOT 4521")
    m = fill_state(msg.CellState(), a, 2_000_000_001)
    assert (m.test_id, m.vehicle_id, m.tire_id, list(m.alarms)) == ("t7", "WVW ZZZ 1K", "DOT 4521", ["x"])
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (2, 1)


def test_the_result_and_its_record_carry_the_test_ids() -> None:
    r = _result()
    m = fill_result(msg.TestResult(), r)
    assert (m.test_id, m.vehicle_id, m.tire_id, m.duration) == ("t7", "WVW ZZZ 1K", "DOT 4521", 2.5)
    d = json.loads(json.dumps(result_dict(r)))  # the results_dir record
    assert (d["vehicle_id"], d["tire_id"], d["min_roller_surface_speed_m_s"]) == ("WVW ZZZ 1K", "DOT 4521", None)
