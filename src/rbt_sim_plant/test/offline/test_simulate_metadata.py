"""simulate records both configurations in the bag's custom metadata (rbt.cell_yaml and
rbt.plant_yaml), so a later estimate or fit reads the bag's own cell and compares against the
bag's own plant (its tire), not whatever files are at hand then."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml
from rbt_common.cell import cell_from_tree, load_cell
from rbt_common.tire import BrushParams, BurckhardtParams, JulienParams, MagicFormulaParams
from rbt_sim_plant.core.params import (
    load_params,
    params_from_records,
    plant_tree,
    shipped_cell_file,
    shipped_plant_file,
)
from rbt_sim_plant.offline.simulate_cli import CELL_YAML_KEY, PLANT_YAML_KEY, main, parameter_records

rbt_bag = pytest.importorskip("rbt_bag.reader")


@pytest.mark.parametrize("curve", [JulienParams(mu_peak=0.9, mu_sliding=0.6),
                                   MagicFormulaParams(FNOMIN=5350.4, PCX1=1.6, PDX1=0.95, PEX1=0.2, PKX1=25.0),
                                   BrushParams(slip_stiffness_n=150000.0, mu=0.8), BurckhardtParams()])
def test_records_round_trip_every_tire_model(curve: object) -> None:
    base = load_params(shipped_cell_file(), shipped_plant_file())
    model = {JulienParams: "julien", MagicFormulaParams: "magic_formula", BrushParams: "brush",
             BurckhardtParams: "burckhardt"}[type(curve)]
    p = dataclasses.replace(base, tire=dataclasses.replace(base.tire, model=model, curve=curve))
    rec = parameter_records(p)
    assert set(rec) == {CELL_YAML_KEY, PLANT_YAML_KEY} == {"rbt.cell_yaml", "rbt.plant_yaml"}
    assert params_from_records(rec[CELL_YAML_KEY], rec[PLANT_YAML_KEY]) == p  # every field, floats exact
    # each record is a ROS parameter file holding its own section only
    cell_doc = yaml.safe_load(rec[CELL_YAML_KEY])["/**"]["ros__parameters"]
    plant_doc = yaml.safe_load(rec[PLANT_YAML_KEY])["/**"]["ros__parameters"]
    assert set(cell_doc) == {"cell"} and set(plant_doc) == {"plant"}
    # the tire section a reader without rbt_sim_plant needs: plant.tire.model and plant.tire.<model>
    assert plant_doc["plant"]["tire"] == {"model": model, "relaxation_length_m": 0.0,
                                          model: dataclasses.asdict(curve)}  # type: ignore[call-overload]


def test_cli_writes_the_cell_and_plant_it_was_given(tmp_path: Path) -> None:
    # the lane-B cell and a plant other than any shipped one: the bag must carry these files' values
    text = shipped_plant_file("lane_b_plant").read_text(encoding="utf-8").replace("PDX1: 0.88 ", "PDX1: 0.81 ")
    assert "PDX1: 0.81" in text
    pfile = tmp_path / "plant.yaml"
    pfile.write_text(text, encoding="utf-8")
    cfile = shipped_cell_file("lane_b_tester")
    out = tmp_path / "bag"
    assert main(["--cell", str(cfile), "--plant", str(pfile), "--scenario", "paper_spinup_no_wheel",
                 "--out", str(out), "--seed", "1"]) == 0
    with rbt_bag.open_bag(out) as bag:
        meta = dict(bag.custom_data)
        first = {}
        for m in bag.messages():
            first.setdefault(m.topic, bag.deserialize(m.data, m.msgtype))
    assert "rbt.params_yaml" not in meta  # the old combined record is gone
    assert {meta["rbt.source"], meta["rbt.scenario"], meta["rbt.seed"]} == {
        "rbt_sim_plant simulate", "paper_spinup_no_wheel", "1"}
    back = params_from_records(meta[CELL_YAML_KEY], meta[PLANT_YAML_KEY])
    assert back == load_params(cfile, pfile)
    assert back.cell == load_cell(cfile) == cell_from_tree(yaml.safe_load(meta[CELL_YAML_KEY]))
    assert isinstance(back.tire.curve, MagicFormulaParams) and back.tire.curve.PDX1 == 0.81
    assert plant_tree(back)["motor"]["model"] == "kloss"
    # the lane-B cell's sensors shape the messages (the paper's: 4096 counts/rev, +-2500 N)
    assert first["/rbt/sensors/idler_speed"].counts_per_revolution == 2048
    assert first["/rbt/sensors/roller_speed"].counts_per_revolution == 4096
    assert first["/rbt/sensors/load_cell"].range_max == 4000.0
    assert first["/rbt/sim/truth"].wheel_load == 6000.0 and first["/rbt/sim/truth"].inertia_jc == 2.55
