"""Sensor fault injection (core/faults.py): modes per sensor, held values, truth untouched."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rbt_sim_plant.core.errors import FaultError
from rbt_sim_plant.core.faults import SENSORS, FaultMode, SensorFaults
from rbt_sim_plant.core.params import load_params, shipped_cell_file, shipped_plant_file
from rbt_sim_plant.core.scenario import load_scenario
from rbt_sim_plant.core.simulator import PlantSimulator, SampleBlock

P = load_params(shipped_cell_file(), shipped_plant_file())
LC_RANGE = (P.cell.load_cell_range_min_n, P.cell.load_cell_range_max_n)
TRUTH_FIELDS = [f.name for f in dataclasses.fields(SampleBlock)
                if f.name not in ("roller_count", "roller_omega_meas_rad_s", "idler_count",
                                  "idler_omega_meas_rad_s", "load_cell_force_meas_n", "wheel_present_meas")]


def _blocks(n: int) -> list[SampleBlock]:
    sim = PlantSimulator(P, load_scenario("paper_100"), seed=2)
    return [sim.advance_block() for _ in range(n)]


def test_freeze_holds_the_last_sample_before_the_fault_and_clears() -> None:
    b = _blocks(30)  # 0.3 s of spin-up: the rollers turn, counts increase
    f = SensorFaults(LC_RANGE)
    for blk in b[:20]:
        assert f.apply(blk) is blk  # no fault: the block passes unchanged
    for s in ("roller_speed", "idler_speed", "load_cell", "wheel_present"):
        f.set(s, FaultMode.FREEZE)
    out = [f.apply(blk) for blk in b[20:25]]
    for o in out:
        assert np.all(o.roller_count == b[19].roller_count[-1])
        assert np.all(o.roller_omega_meas_rad_s == 0.0)  # count difference of a stuck encoder
        assert np.all(o.idler_count == b[19].idler_count[-1])
        assert np.all(o.load_cell_force_meas_n == b[19].load_cell_force_meas_n[-1])
        assert np.all(o.wheel_present_meas == b[19].wheel_present_meas[-1])
    for o, blk in zip(out, b[20:25], strict=True):  # the truth is never faulted
        for name in TRUTH_FIELDS:
            assert np.array_equal(np.asarray(getattr(o, name)), np.asarray(getattr(blk, name))), name
    assert b[24].roller_count[-1] > b[19].roller_count[-1]  # the true count did move
    f.set("all", FaultMode.NONE)
    assert f.apply(b[25]) is b[25] and not f.active()


def test_saturate_dead_and_invalid_requests() -> None:
    b = _blocks(2)
    f = SensorFaults(LC_RANGE)
    f.set("load_cell", FaultMode.SATURATE_HIGH)
    assert np.all(f.apply(b[0]).load_cell_force_meas_n == LC_RANGE[1])
    f.set("load_cell", FaultMode.SATURATE_LOW)
    assert np.all(f.apply(b[1]).load_cell_force_meas_n == LC_RANGE[0])
    f.set("roller_speed", FaultMode.DEAD)
    assert f.dead("roller_speed") and not f.dead("load_cell")
    assert set(f.active()) == {"roller_speed", "load_cell"}
    for sensor, mode, words in [("strain_gauge", 1, "allowed roller_speed"), ("load_cell", 9, "mode = 9"),
                                ("roller_speed", FaultMode.SATURATE_HIGH, "SATURATE_HIGH"),
                                ("all", FaultMode.DEAD, "only with NONE")]:
        with pytest.raises(FaultError, match=words):
            f.set(sensor, mode)
    assert f.mode("roller_speed") is FaultMode.DEAD  # a rejected request changes nothing
    assert set(SENSORS) == {"roller_speed", "idler_speed", "load_cell", "wheel_present"}
