"""simulate stores the resolved parameters in the bag's custom metadata (rbt.params_yaml), so a
later fit compares against the bag's own tire, not whatever parameter file is at hand then."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml
from rbt_common.tire import BrushParams, BurckhardtParams, JulienParams, MagicFormulaParams
from rbt_sim_plant.core.params import load_params, params_from_dict, ros_parameters_section
from rbt_sim_plant.offline.simulate_cli import PARAMS_YAML_KEY, default_params_file, main, params_yaml

rbt_bag = pytest.importorskip("rbt_bag.reader")


def _parse(text: str):  # type: ignore[no-untyped-def]
    return params_from_dict(ros_parameters_section(yaml.safe_load(text), PARAMS_YAML_KEY))


@pytest.mark.parametrize("curve", [JulienParams(mu_peak=0.9, mu_sliding=0.6),
                                   MagicFormulaParams(FNOMIN=5350.4, PCX1=1.6, PDX1=0.95, PEX1=0.2, PKX1=25.0),
                                   BrushParams(slip_stiffness_n=150000.0, mu=0.8), BurckhardtParams()])
def test_params_yaml_round_trips_every_tire_model(curve: object) -> None:
    base = load_params(default_params_file())
    model = {JulienParams: "julien", MagicFormulaParams: "magic_formula", BrushParams: "brush",
             BurckhardtParams: "burckhardt"}[type(curve)]
    p = dataclasses.replace(base, tire=dataclasses.replace(base.tire, model=model, curve=curve))
    assert _parse(params_yaml(p)) == p  # every field, floats exact (repr round trip)


def test_cli_writes_the_resolved_parameters(tmp_path: Path) -> None:
    # a tire other than the shipped one: the bag must carry this file's values
    text = default_params_file().read_text().replace("mu_peak: 0.7 ", "mu_peak: 0.85")
    assert "mu_peak: 0.85" in text
    pfile = tmp_path / "p.yaml"
    pfile.write_text(text)
    out = tmp_path / "bag"
    assert main(["--params", str(pfile), "--scenario", "paper_spinup_no_wheel", "--out", str(out), "--seed", "1"]) == 0
    with rbt_bag.open_bag(out) as bag:
        stored = bag.custom_data[PARAMS_YAML_KEY]
    back = _parse(stored)
    assert back == load_params(pfile)
    assert isinstance(back.tire.curve, JulienParams) and back.tire.curve.mu_peak == 0.85
