"""Parameters: the shipped cell + plant files, derived values of docs/model.md, strict validation."""

from __future__ import annotations

import copy
import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import pytest
import yaml
from rbt_common.cell import cell_to_yaml, load_cell
from rbt_common.errors import ConfigError, ParameterError
from rbt_common.tire import BrushParams, JulienParams, MagicFormulaParams
from rbt_sim_plant.core.params import (
    PlantParams,
    load_params,
    load_plant,
    params_from_dict,
    params_from_records,
    params_to_tree,
    plant_from_tree,
    plant_to_yaml,
    plant_tree,
    shipped_cell_file,
    shipped_plant_file,
    with_plant,
)

PAPER = load_params(shipped_cell_file(), shipped_plant_file())
SHIPPED = [("paper_tester", "paper_plant"), ("paper_tester", "paper_plant_kloss"), ("lane_b_tester", "lane_b_plant")]


def _tree() -> dict[str, Any]:
    """The paper's plant section as a mutable tree (read from the shipped file, not from the code)."""
    doc = yaml.safe_load(shipped_plant_file().read_text(encoding="utf-8"))
    return copy.deepcopy(doc["/**"]["ros__parameters"]["plant"])


def _load(tree: dict[str, Any]) -> PlantParams:
    return plant_from_tree(PAPER.cell, {"/**": {"ros__parameters": {"plant": tree}}})


def _set(tree: dict[str, Any], dotted: str, value: object) -> dict[str, Any]:
    *path, last = dotted.split(".")
    node = tree
    for k in path:
        node = node[k]
    node[last] = value
    return tree


def _drop(tree: dict[str, Any], dotted: str) -> dict[str, Any]:
    *path, last = dotted.split(".")
    node = tree
    for k in path:
        node = node[k]
    del node[last]
    return tree


# ----------------------------------------------------------------------------- shipped files
def test_paper_plant_reproduces_the_derived_table_of_docs_model() -> None:
    p = PAPER
    # docs/model.md derived table (values quoted to 4-5 significant figures -> rel 1e-4)
    assert p.inertia_jc_kg_m2 == pytest.approx(3.8250, rel=1e-12)  # exact sum 0.225 + 2 * 1.8
    assert p.roller_frame_inertia_kg_m2 == pytest.approx(9.911, rel=1e-4)
    assert p.normal_force_n == pytest.approx(5350.4, rel=1e-4)
    assert p.rolling_resistance_torque_nm == pytest.approx(34.13, rel=1e-3)
    assert math.sin(p.beta_rad) == pytest.approx(0.8499, rel=1e-4)
    assert not p.retainer_required  # mu_p 0.7 < sin(beta) 0.85 (paper, after Eq. 24)
    assert p.motor.inertia_kg_m2 == 0.01  # E1: Table 1's value
    assert p.cell.idler_radius_m == pytest.approx(0.25 * p.vehicle.tire_radius_m, rel=1e-12)  # E2
    assert isinstance(p.tire.curve, JulienParams) and p.tire.relaxation_length_m == 0.0
    assert p.motor.model == "paper" and p.motor.kloss is None  # only the selected law is held
    assert p.sensors.load_cell.noise_sigma_n == 5.0
    assert p.cell.sample_rate_hz == 1000.0 and p.cell.block_size == 10
    # no-load roller speed Tm / (Cm G) = 12.727 rad/s = 5.498 km/h (rel 1e-4: quoted digits)
    assert p.motor.paper is not None
    w = p.motor.paper.torque_nm / (p.motor.paper.viscous_nm_s_rad * p.cell.gear_ratio)
    assert w == pytest.approx(12.727, rel=1e-4)
    assert w * p.cell.roller_radius_m * 3.6 == pytest.approx(5.498, rel=1e-4)


def test_kloss_plant_is_the_paper_plant_with_an_induction_motor() -> None:
    pk = load_params(shipped_cell_file(), shipped_plant_file("paper_plant_kloss"))
    assert dataclasses.replace(pk, motor=PAPER.motor) == PAPER
    k = pk.motor.kloss
    assert k is not None and pk.motor.paper is None
    # Kloss through the rated point: T_r = 2 T_b / (s_r/s_b + s_b/s_r) must hold for the derived s_b
    s_r = 1.0 - k.rated_speed_rad_s / k.synchronous_speed_rad_s
    s_b = k.breakdown_slip_effective
    t = 2.0 * k.breakdown_torque_nm / (s_r / s_b + s_b / s_r)
    assert t == pytest.approx(k.rated_torque_nm, rel=1e-12)
    assert k.rated_torque_nm == pytest.approx(11000.0 / 308.4, rel=1e-3)  # Table 1's 11 kW at 2945 rpm


def test_lane_b_plant_values_quoted_in_its_file() -> None:
    p = load_params(shipped_cell_file("lane_b_tester"), shipped_plant_file("lane_b_plant"))
    assert p.inertia_jc_kg_m2 == pytest.approx(2.55, rel=1e-12)  # 0.15 + 2 * 1.2
    assert p.roller_frame_inertia_kg_m2 == pytest.approx(0.013 * 32.0**2 + 2.55, rel=1e-12)
    assert p.normal_force_n == pytest.approx(6000.0 / math.cos(math.radians(32.0)), rel=1e-9)  # beta = 64 deg
    assert isinstance(p.tire.curve, MagicFormulaParams)
    # the Magic Formula's peak is D / Fz = PDX1 + PDX2 dfz (1 < C < 2: the sine reaches 1); the
    # 5e-5 slip grid of peak_mu misses the flat top by < 1e-6 in mu
    dfz = (p.normal_force_n - 7000.0) / 7000.0
    assert p.peak_mu == pytest.approx(0.88 - 0.05 * dfz, abs=1e-6)
    assert not p.retainer_required  # 0.8795 < sin(64 deg) = 0.8988
    assert p.motor.model == "kloss" and p.motor.kloss is not None
    assert p.motor.kloss.rated_speed_rad_s == pytest.approx(2910.0 * math.pi / 30.0, rel=1e-12)
    assert p.vehicle.wheel_load_n == p.cell.wheel_load_n  # the file says the axle scale is right


@pytest.mark.parametrize(("cell", "plant"), SHIPPED)
def test_shipped_files_round_trip_through_the_tree_and_the_bag_records(cell: str, plant: str) -> None:
    p = load_params(shipped_cell_file(cell), shipped_plant_file(plant))
    assert params_from_dict(params_to_tree(p)) == p  # every field, floats exact
    assert params_from_records(cell_to_yaml(p.cell), plant_to_yaml(p)) == p
    # the record is itself a plant-model file
    assert set(yaml.safe_load(plant_to_yaml(p))["/**"]["ros__parameters"]) == {"plant"}


def test_plant_wheel_load_is_the_true_load_not_the_cells() -> None:
    # plant.vehicle.wheel_load_n shares the name of cell.wheel_load_n but is not refused: the plant
    # has the true load, the cell what the tester is told; the physics uses the true one
    p = _load(_set(_tree(), "vehicle.wheel_load_n", 5000.0))
    assert p.cell.wheel_load_n == 4675.0
    assert p.normal_force_n == pytest.approx(5000.0 / math.cos(p.beta_rad / 2.0), rel=1e-15)
    assert p.rolling_resistance_torque_nm == pytest.approx(0.02 * 5000.0 * 0.365, rel=1e-15)


def test_retainer_condition_uses_the_cells_beta() -> None:
    # Eq. 23: retainer when mu_p >= sin(beta); beta = 40 deg -> sin = 0.643 < 0.7
    p = dataclasses.replace(PAPER, cell=PAPER.cell.replace(beta_rad=math.radians(40.0)))
    assert p.retainer_required


# ----------------------------------------------------------------------------- strictness
@pytest.mark.parametrize(
    ("dotted", "value", "pattern"),
    [
        ("tester.roller_inertia", 1.8, r"plant\.tester\.roller_inertia = 1\.8: unknown key"),
        ("sensors.load_cell.noise_sigma", 5.0, r"plant\.sensors\.load_cell\.noise_sigma = 5\.0: unknown key"),
        ("motor.dc", {}, r"plant\.motor\.dc = \{\}: unknown key"),
        ("tire.pacejka", {}, r"plant\.tire\.pacejka = \{\}: unknown key"),
        ("tire.julien.mu_peek", 0.7, r"plant\.tire\.julien\.mu_peek = 0\.7: unknown key"),
        ("wheels", {}, r"plant\.wheels = \{\}: unknown key"),
    ],
)
def test_unknown_key_refused_by_name(dotted: str, value: object, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        _load(_set(_tree(), dotted, value))


@pytest.mark.parametrize(
    "dotted",
    ["tester.idler_inertia_kg_m2", "vehicle.wheel_load_n", "motor.inertia_kg_m2", "motor.paper.viscous_nm_s_rad",
     "tire.relaxation_length_m", "tire.julien.mu_sliding", "sensors.load_cell.bias_n",
     "sensors.idler_encoder.timing_jitter_s", "sensors.wheel_switch.delay_s", "integrator.method",
     "sensors.wheel_switch", "integrator"],
)
def test_missing_key_refused_by_name(dotted: str) -> None:
    with pytest.raises(ConfigError, match=rf"missing .*plant\.{re.escape(dotted)}\b"):
        _load(_drop(_tree(), dotted))


@pytest.mark.parametrize(
    ("dotted", "value", "cell_key"),
    [
        ("tester.gear_ratio", 24.67, "gear_ratio"),
        ("tester.roller_radius_m", 0.12, "roller_radius_m"),
        ("tester.beta_rad", 1.0, "beta_rad"),
        ("tester.roller_centre_distance_m", 0.47, "beta_rad"),
        ("sensors.sample_rate_hz", 1000.0, "sample_rate_hz"),
        ("sensors.block_size", 10, "block_size"),
        ("sensors.roller_encoder.counts_per_rev", 4096, "roller_encoder_counts_per_rev"),
        ("sensors.load_cell.range_max_n", 2500.0, "load_cell_range_max_n"),
        ("sensors.load_cell.resolution_n", 0.1, "load_cell_resolution_n"),
        ("sensors.load_cell.lowpass_cutoff_hz", 0.0, "load_cell_lowpass_cutoff_hz"),
        ("vehicle.lever_arm_m", 0.5, "lever_arm_m"),
        ("wheel_load_n", 4675.0, "wheel_load_n"),  # at the top of plant: the cell's key, not vehicle.*
    ],
)
def test_cell_keys_in_the_plant_model_refused_as_cell_keys(dotted: str, value: object, cell_key: str) -> None:
    with pytest.raises(ConfigError, match=rf"plant\.{re.escape(dotted)}: a cell key.*cell\.{cell_key} "
                                          r"in the cell file"):
        _load(_set(_tree(), dotted, value))


def test_cell_section_in_a_plant_file_refused(tmp_path: Path) -> None:
    cell_doc = yaml.safe_load(shipped_cell_file().read_text(encoding="utf-8"))["/**"]["ros__parameters"]
    f = tmp_path / "combined.yaml"
    f.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**cell_doc, "plant": _tree()}}}), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"combined\.yaml: cell: a plant-model file must not hold the cell"):
        load_plant(PAPER.cell, f)
    with pytest.raises(ConfigError, match=r"plant\.tester\.cell: the cell configuration is not part of the plant"):
        _load(_set(_tree(), "tester.cell", cell_doc["cell"]))


def test_old_combined_layout_refused() -> None:
    old = {"tester": {"roller_radius_m": 0.12}, "vehicle": {"wheel_load_n": 4675.0}}
    with pytest.raises(ConfigError, match=r"old combined layout; the plant model is now under 'plant:'"):
        plant_from_tree(PAPER.cell, {"/**": {"ros__parameters": old}})
    with pytest.raises(ConfigError, match=r"plant: section missing"):
        plant_from_tree(PAPER.cell, {"/**": {"ros__parameters": {}}})


@pytest.mark.parametrize(
    ("dotted", "value", "pattern"),
    [
        ("vehicle.wheel_load_n", "heavy", r"plant\.vehicle\.wheel_load_n = 'heavy': must be a number"),
        ("tester.roller_inertia_kg_m2", True, r"plant\.tester\.roller_inertia_kg_m2 = True: must be a number"),
        ("integrator.substeps", 1.5, r"plant\.integrator\.substeps = 1\.5: must be an integer"),
        ("integrator.substeps", 2.0, r"plant\.integrator\.substeps = 2\.0: must be an integer"),
        ("integrator.method", 2, r"plant\.integrator\.method = 2: must be a string"),
        ("motor.model", None, r"plant\.motor\.model = None: must be a string"),
        ("tire.julien.mu_peak", "0.7", r"plant\.tire\.julien\.mu_peak = '0\.7': must be a number"),
        ("sensors.load_cell", 5.0, r"plant\.sensors\.load_cell = 5\.0: must be a mapping"),
    ],
)
def test_wrong_type_refused_by_name(dotted: str, value: object, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        _load(_set(_tree(), dotted, value))


@pytest.mark.parametrize(
    ("dotted", "value", "pattern"),
    [
        ("tester.roller_inertia_kg_m2", 0.0, r"plant\.tester\.roller_inertia_kg_m2 = 0\.0: must be a finite number "
                                             r"in \[0\.001, 1000\] kg m\^2"),
        ("vehicle.rolling_resistance_coeff", 0.9, r"plant\.vehicle\.rolling_resistance_coeff = 0\.9"),
        ("motor.model", "dc", r"plant\.motor\.model = 'dc': must be one of \['kloss', 'paper'\]"),
        ("tire.model", "pacejka", r"plant\.tire\.model = 'pacejka'"),
        ("tire.julien.mu_sliding", 0.8, r"tire\.julien\.mu_sliding = 0\.8"),
        ("sensors.load_cell.noise_sigma_n", -1.0, r"plant\.sensors\.load_cell\.noise_sigma_n = -1\.0"),
        ("integrator.method", "rk4", r"plant\.integrator\.method = 'rk4': must be one of \['bdf2', 'euler'\]"),
    ],
)
def test_out_of_range_refused_naming_key_value_and_range(dotted: str, value: object, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        _load(_set(_tree(), dotted, value))


def test_selected_model_needs_its_section_and_unused_sections_are_validated() -> None:
    with pytest.raises(ConfigError, match=r"plant\.motor\.kloss: missing \(the parameters of the selected"):
        _load(_set(_tree(), "motor.model", "kloss"))
    with pytest.raises(ConfigError, match=r"plant\.tire\.brush: missing"):
        _load(_set(_tree(), "tire.model", "brush"))
    # an unused law is validated, then dropped (the resolved plant holds the selected one only)
    kloss = {"rated_power_w": 11000.0, "rated_speed_rad_s": 400.0, "synchronous_speed_rad_s": 314.16,
             "breakdown_torque_ratio": 2.5, "breakdown_slip": 0.0}
    with pytest.raises(ParameterError, match=r"plant\.motor\.kloss\.rated_speed_rad_s = 400\.0: must be below"):
        _load(_set(_tree(), "motor.kloss", kloss))
    ok = _load(_set(_tree(), "motor.kloss", {**kloss, "rated_speed_rad_s": 308.4}))
    assert ok == PAPER and "kloss" not in plant_tree(ok)["motor"]


def test_magic_formula_requires_its_five_shape_coefficients_only() -> None:
    t = _set(_tree(), "tire.model", "magic_formula")
    with pytest.raises(ConfigError, match=r"plant\.tire\.magic_formula: missing plant\.tire\.magic_formula\.FNOMIN, "
                                          r".*PCX1, .*PDX1, .*PEX1, .*PKX1 \(the other Magic Formula"):
        _load(_set(t, "tire.magic_formula", {"PDX2": -0.1}))
    five = {"FNOMIN": 5350.0, "PCX1": 1.6, "PDX1": 0.8, "PEX1": 0.5, "PKX1": 30.0}
    p = _load(_set(t, "tire.magic_formula", five))
    # the others take their neutral .tir values: 0 for the dependence and shift terms, 1 for L*
    assert isinstance(p.tire.curve, MagicFormulaParams)
    assert (p.tire.curve.PDX2, p.tire.curve.PHX1, p.tire.curve.LMUX, p.tire.curve.LFZO) == (0.0, 0.0, 1.0, 1.0)


def test_with_plant_overrides_are_validated_like_a_file() -> None:
    p = with_plant(PAPER, {"sensors": {"load_cell": {"bias_n": 20.0}}})
    assert p.sensors.load_cell.bias_n == 20.0 and p.cell == PAPER.cell
    assert dataclasses.replace(p, sensors=PAPER.sensors) == PAPER
    b = with_plant(PAPER, {"tire": {"model": "brush", "brush": {"slip_stiffness_n": 2.0e5, "mu": 0.9}}})
    assert b.tire.curve == BrushParams(slip_stiffness_n=2.0e5, mu=0.9)
    with pytest.raises(ConfigError, match=r"plant\.tester\.gear_ratio: a cell key"):
        with_plant(PAPER, {"tester": {"gear_ratio": 30.0}})


def test_load_params_names_the_file_and_the_cell_file_is_strict_too(tmp_path: Path) -> None:
    bad = tmp_path / "plant.yaml"
    bad.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"plant": _set(_tree(), "tester.gear_ratio", 3.0)}}}),
                   encoding="utf-8")
    with pytest.raises(ConfigError, match=r"plant\.yaml: plant\.tester\.gear_ratio: a cell key"):
        load_params(shipped_cell_file(), bad)
    cell_doc = yaml.safe_load(shipped_cell_file().read_text(encoding="utf-8"))
    del cell_doc["/**"]["ros__parameters"]["cell"]["lever_arm_m"]
    cell_file = tmp_path / "cell.yaml"
    cell_file.write_text(yaml.safe_dump(cell_doc), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"missing cell\.lever_arm_m"):
        load_params(cell_file, shipped_plant_file())
    with pytest.raises(ConfigError, match="cannot read parameter file"):
        load_params(shipped_cell_file(), tmp_path / "missing.yaml")
    assert load_cell(shipped_cell_file()) == PAPER.cell


def test_params_from_dict_takes_exactly_the_cell_and_plant_sections() -> None:
    tree = params_to_tree(PAPER)
    with pytest.raises(ConfigError, match=r"estimator: unknown section"):
        params_from_dict({**tree, "estimator": {}})
    with pytest.raises(ConfigError, match=r"plant: section missing"):
        params_from_dict({"cell": tree["cell"]})
    with pytest.raises(ConfigError, match=r"cell: section missing"):
        params_from_dict({"plant": tree["plant"]})
