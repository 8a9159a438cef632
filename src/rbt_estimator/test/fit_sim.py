"""Simulated bags for the fit tests (helpers; the fixtures are in fit/conftest.py).

Every bag records what the simulator records (``rbt.cell_yaml``, ``rbt.plant_yaml``): the fit reads
its cell configuration and, for the truth comparison, its plant tire from there. ``simulate_bag``
makes a bag of any shipped scenario with plant-model overrides (another tire), an optional
truncation (a recovered bag that lost its end) and a scaled brake ramp.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[3]
PAPER_CELL = ROOT / "src/rbt_common/config/cells/paper_tester.yaml"
LANE_B_CELL = ROOT / "src/rbt_common/config/cells/lane_b_tester.yaml"
PAPER_PLANT = ROOT / "src/rbt_sim_plant/config/plant/paper_plant.yaml"
CASES = ("paper_spinup_no_wheel", "paper_100", "paper_25", "paper_2p5")

#: tires the fitter was never tuned to (not the paper's Julien 0.7 curve); normal loads differ per cell
MF_TIRE = {"model": "magic_formula",
           "magic_formula": {"FNOMIN": 5000.0, "PCX1": 1.55, "PDX1": 0.82, "PEX1": 0.2, "PKX1": 26.0}}
BRUSH_TIRE = {"model": "brush", "brush": {"slip_stiffness_n": 110000.0, "mu": 0.62}}
BURCKHARDT_TIRE = {"model": "burckhardt", "burckhardt": {"c1": 0.95, "c2": 31.0, "c3": 0.30}}
#: a grippy tire: mu_p 0.95 > sin(beta) = 0.8499 of the paper's tester (Eq. 23-24: retainer needed)
GRIPPY_TIRE = {"model": "julien", "julien": {"mu_peak": 0.95, "mu_sliding": 0.75}}


def simulate_bag(out: Path, scenario: str, *, seed: int = 1, cell: Path = PAPER_CELL,
                 plant_overrides: Mapping[str, Any] | None = None, duration_s: float | None = None,
                 brake_scale: float = 1.0) -> Path:
    """Write one simulated bag (``duration_s`` cuts the scenario short, as a recovered bag;
    ``brake_scale`` scales an open-loop brake torque profile)."""
    from rbt_sim_plant.core.params import load_params, with_plant
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.offline.simulate_cli import write_bag

    params = load_params(cell, PAPER_PLANT)
    if plant_overrides:
        params = with_plant(params, plant_overrides)
    scn = load_scenario(scenario)
    if duration_s is not None:
        scn = dataclasses.replace(scn, duration_s=duration_s)
    if brake_scale != 1.0:
        pts = tuple((t, y * brake_scale) for t, y in scn.brake.points)
        scn = dataclasses.replace(scn, brake=dataclasses.replace(scn.brake, points=pts))
    write_bag(params, scn, out, seed=seed)
    return out


def tire_override(tire: Mapping[str, Any]) -> dict[str, Any]:
    return {"tire": dict(tire)}
