"""Where the fitter's inputs come from: only the cell configuration, the true tire only from a
bag's recorded plant model, and no rbt_sim_plant import (the layering rule)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rbt_common.cell import cell_to_yaml, load_cell
from rbt_common.tire import BrushParams, JulienParams
from rbt_estimator.fit import sources as S  # noqa: N812
from rbt_estimator.fit.errors import CellConfigError

ROOT = Path(__file__).resolve().parents[4]
PAPER_CELL = ROOT / "src/rbt_common/config/cells/paper_tester.yaml"
LANE_B_CELL = ROOT / "src/rbt_common/config/cells/lane_b_tester.yaml"


def _plant_yaml(tire: dict) -> str:
    return yaml.safe_dump({"/**": {"ros__parameters": {"plant": {"tire": tire}}}})


def test_fit_never_imports_the_simulator() -> None:
    """The fitter, its CLI and the report are importable without rbt_sim_plant being loaded."""
    code = ("import sys; import rbt_estimator.offline.fit_cli, rbt_estimator.fit.report, rbt_estimator.fit.pipeline, "
            "rbt_estimator.fit.sources; print(any(m.startswith('rbt_sim_plant') for m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip() == "False", out.stderr
    for p in (ROOT / "src/rbt_estimator/rbt_estimator/fit").glob("*.py"):
        assert "rbt_sim_plant" not in p.read_text(), p


def test_cell_from_file_and_from_the_bags_metadata() -> None:
    given = S.cell_source_from_file(LANE_B_CELL)
    assert given.cell == load_cell(LANE_B_CELL) and given.source == f"--cell {LANE_B_CELL}"
    paper = load_cell(PAPER_CELL)
    custom = {"rbt.cell_yaml": cell_to_yaml(paper)}
    src, notes = S.resolve_cell(custom, None, "bag")
    assert src.cell == paper and src.source.startswith("bag metadata rbt.cell_yaml") and not notes
    # the recorder's --tester-config text holding a cell section
    src, _ = S.resolve_cell({"tester_configuration": PAPER_CELL.read_text()}, None, "bag")
    assert src.cell == paper and "tester_configuration" in src.source
    # --cell wins over the bag's record, and the report is told they differ (wheel load, geometry ...)
    src, notes = S.resolve_cell(custom, given, "bag")
    assert src is given and len(notes) == 1 and "wheel_load_n" in notes[0] and "beta_rad" in notes[0]


@pytest.mark.parametrize("custom", [{}, {"rbt.params_yaml": "/**: {ros__parameters: {tester: {}}}"},
                                    {"tester_configuration": "/**:\n  ros__parameters:\n    driver: {}\n"}])
def test_no_cell_configuration_is_refused(custom: dict[str, str]) -> None:
    with pytest.raises(CellConfigError, match="--cell FILE") as err:
        S.resolve_cell(custom, None, "b.mcap")
    assert "nothing falls back to the paper's tester" in str(err.value)


def test_missing_cell_key_is_refused_not_defaulted(tmp_path: Path) -> None:
    """A cell file without beta_rad: refused by name (the paper's Table 1 value is never taken)."""
    text = PAPER_CELL.read_text().replace("      beta_rad:", "      # beta_rad:")
    p = tmp_path / "cell.yaml"
    p.write_text(text)
    with pytest.raises(CellConfigError, match=r"cell\.beta_rad"):
        S.cell_source_from_file(p)
    src, problems = S.cell_from_metadata({"rbt.cell_yaml": text})
    assert src is None and any("beta_rad" in x for x in problems)


def test_true_tire_only_from_a_recorded_plant_model() -> None:
    brush = {"model": "brush", "brush": {"slip_stiffness_n": 110000.0, "mu": 0.62}}
    t = S.true_tire_from_metadata({"rbt.plant_yaml": _plant_yaml(brush)})
    assert t.params == BrushParams(110000.0, 0.62) and t.source.startswith("bag metadata rbt.plant_yaml plant.tire")
    # legacy simulator record (section tire at the top)
    legacy = yaml.safe_dump({"/**": {"ros__parameters": {"tire": {"model": "julien", "julien": {"mu_peak": 0.8}}}}})
    t = S.true_tire_from_metadata({"rbt.params_yaml": legacy})
    assert isinstance(t.params, JulienParams) and t.params.mu_peak == 0.8
    # nothing recorded, or a cell-only record: no truth curve, said plainly (never the paper's tire)
    for custom in ({}, {"rbt.cell_yaml": PAPER_CELL.read_text()}):
        t = S.true_tire_from_metadata(custom)
        assert t.params is None and t.source.startswith("no true tire curve")
    bad = S.true_tire_from_metadata({"rbt.plant_yaml": _plant_yaml({"model": "brush", "brush": {"muu": 1.0}})})
    assert bad.params is None and "muu" in bad.source


def test_tire_identity() -> None:
    brush = S.true_tire_from_metadata({"rbt.plant_yaml": _plant_yaml({"model": "brush", "brush": {"mu": 0.62}})})
    other = S.true_tire_from_metadata({"rbt.plant_yaml": _plant_yaml({"model": "brush", "brush": {"mu": 0.63}})})
    none = S.TrueTire(None, "no")
    assert S.tire_identity({}, brush) != S.tire_identity({}, other)
    assert S.tire_identity({}, none) is None
    assert S.tire_identity({"rbt.tire_id": " DOT 1234 "}, none) == "tire_id DOT 1234"
    # the test's own tire_id (its start_test request) wins over the bag's; a label on a simulated
    # tire keeps the plant tire beside it (one label on two simulated tires: two identities)
    assert S.tire_identity({"rbt.tire_id": "DOT 1234"}, none, " T-7 ") == "tire_id T-7"
    assert S.tire_identity({}, brush, "T-7") != S.tire_identity({}, other, "T-7")
    assert str(S.tire_identity({}, brush, "T-7")).startswith("tire_id T-7; recorded plant tire BrushParams")


def test_vehicle_and_tire_of_a_test() -> None:
    none = S.TrueTire(None, "no")
    bag = {"rbt.vehicle_id": "WVW-1", "rbt.tire_id": "DOT 1234"}
    assert S.vehicle_and_tire({}, none) == {"vehicle_id": None, "tire_id": None, "tire_identity": None}
    assert S.vehicle_and_tire(bag, none) == {"vehicle_id": "WVW-1", "tire_id": "DOT 1234",
                                             "tire_identity": "tire_id DOT 1234"}
    assert S.vehicle_and_tire(bag, none, "car-9", "front-left") == {
        "vehicle_id": "car-9", "tire_id": "front-left", "tire_identity": "tire_id front-left"}
