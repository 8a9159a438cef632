"""Parameters: the shipped Table 1 file, derived values of docs/model.md, validation errors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from rbt_common.tire import JulienParams, MagicFormulaParams
from rbt_sim_plant.core.errors import ParameterError
from rbt_sim_plant.core.params import PlantParams, load_params, params_from_dict

CONFIG = Path(__file__).resolve().parents[2] / "config" / "paper_table1.yaml"


def _write(tmp_path: Path, section: dict[str, object]) -> Path:
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump({"/**": {"ros__parameters": section}}), encoding="utf-8")
    return p


def test_shipped_table1_reproduces_model_notes() -> None:
    p = load_params(CONFIG)
    # docs/model.md reference values (values quoted to 4-5 significant figures -> rel 1e-4)
    assert p.inertia_jc_kg_m2 == pytest.approx(3.8250, rel=1e-12)  # exact sum 0.225 + 2 * 1.8
    assert p.roller_frame_inertia_kg_m2 == pytest.approx(9.911, rel=1e-4)
    assert p.normal_force_n == pytest.approx(5350.4, rel=1e-4)
    assert p.rolling_resistance_torque_nm == pytest.approx(34.13, rel=1e-3)
    assert math.sin(p.beta_rad) == pytest.approx(0.8499, rel=1e-4)
    assert not p.retainer_required  # mu_p 0.7 < sin(beta) 0.85 (paper, after Eq. 24)
    assert p.motor.inertia_kg_m2 == 0.01
    assert p.tester.idler_radius_m == pytest.approx(0.25 * p.vehicle.tire_radius_m, rel=1e-12)
    assert isinstance(p.tire.curve, JulienParams)
    assert p.sensors.roller_encoder.counts_per_rev == 4096
    assert p.sensors.idler_encoder.counts_per_rev == 4096
    assert p.sensors.load_cell.noise_sigma_n == 5.0
    assert p.sensors.sample_rate_hz == 1000.0 and p.sensors.block_size == 10
    # no-load roller speed Tm / (Cm G) = 12.727 rad/s = 5.498 km/h (rel 1e-4: quoted digits)
    w = p.motor.paper.torque_nm / (p.motor.paper.viscous_nm_s_rad * p.tester.gear_ratio)
    assert w == pytest.approx(12.727, rel=1e-4)
    assert w * p.tester.roller_radius_m * 3.6 == pytest.approx(5.498, rel=1e-4)


def test_shipped_file_equals_dataclass_defaults() -> None:
    # the defaults are the paper's tester, so a minimal file and the shipped file agree
    assert load_params(CONFIG) == PlantParams()


def test_beta_from_geometry() -> None:
    # d = 2 (r_r + r_w) sin(beta/2) for beta = 58.2 deg: 0.471745 m
    d = 2.0 * (0.12 + 0.365) * math.sin(math.radians(29.1))
    p = params_from_dict({"tester": {"roller_centre_distance_m": d}})
    assert p.beta_rad == pytest.approx(math.radians(58.2), rel=1e-12)
    # both given and consistent: accepted; inconsistent: error naming the field
    params_from_dict({"tester": {"roller_centre_distance_m": d, "beta_rad": math.radians(58.2)}})
    with pytest.raises(ParameterError, match=r"tester\.beta_rad.*agree with the geometry"):
        params_from_dict({"tester": {"roller_centre_distance_m": d, "beta_rad": 0.9}})
    with pytest.raises(ParameterError, match=r"tester\.roller_centre_distance_m"):
        params_from_dict({"tester": {"roller_centre_distance_m": 1.5}})


def test_retainer_condition() -> None:
    # Eq. 23: retainer when mu_p >= sin(beta); beta = 40 deg -> sin = 0.643 < 0.7
    p = params_from_dict({"tester": {"beta_rad": math.radians(40.0)}})
    assert p.retainer_required


@pytest.mark.parametrize(
    ("section", "pattern"),
    [
        ({"tester": {"roller_radius_m": -0.1}}, r"tester\.roller_radius_m = -0\.1: allowed range \[0\.01, 1\]"),
        ({"tester": {"roller_radious_m": 0.1}}, r"tester\.roller_radious_m .*unknown key"),
        ({"vehicle": {"wheel_load_n": "heavy"}}, r"vehicle\.wheel_load_n = 'heavy': must be a number"),
        ({"motor": {"model": "dc"}}, r"motor\.model = 'dc'"),
        ({"motor": {"kloss": {"rated_speed_rad_s": 400.0}}}, r"motor\.kloss\.rated_speed_rad_s = 400"),
        ({"tire": {"model": "julien", "julien": {"mu_sliding": 0.8}}}, r"tire\.julien\.mu_sliding = 0\.8"),
        ({"sensors": {"block_size": 0}}, r"sensors\.block_size = 0"),
        ({"sensors": {"load_cell": {"range_max_n": -3000.0}}}, r"sensors\.load_cell\.range_max_n"),
        ({"integrator": {"substeps": 1.5}}, r"integrator\.substeps = 1\.5: must be an integer"),
    ],
)
def test_bad_parameters_fail_at_load_naming_field_value_range(
    tmp_path: Path, section: dict[str, object], pattern: str
) -> None:
    with pytest.raises(ParameterError, match=pattern):
        load_params(_write(tmp_path, section))


def test_unknown_section_rejected_by_params_from_dict() -> None:
    # load_params passes only this package's sections on (the file is shared with the estimator)
    with pytest.raises(ParameterError, match=r"wheels .*unknown section"):
        params_from_dict({"wheels": {}})


def test_other_nodes_sections_ignored_by_params_from_dict_but_typos_rejected() -> None:
    # the shared file carries estimator/driver/recorder sections; the whole tree may be passed
    tree = yaml.safe_load(CONFIG.read_text(encoding="utf-8"))["/**"]["ros__parameters"]
    tree = {**tree, "estimator": {"q_load_nm2_s": 2000.0}, "driver": {"x": 1}, "recorder": {}}
    assert params_from_dict(tree) == load_params(CONFIG)
    with pytest.raises(ParameterError, match=r"estimater .*unknown section"):
        params_from_dict({**tree, "estimater": {}})
    with pytest.raises(ParameterError, match=r"tester\.roller_radious_m .*unknown key"):
        params_from_dict({**tree, "tester": {**tree["tester"], "roller_radious_m": 0.1}})
    with pytest.raises(ParameterError, match=r"sensors\.load_cell\.noise_sigma .*unknown key"):
        params_from_dict({"estimator": {}, "sensors": {"load_cell": {"noise_sigma": 5.0}}})


def test_other_packages_sections_are_ignored_and_models_selectable(tmp_path: Path) -> None:
    p = load_params(_write(tmp_path, {
        "estimator": {"anything": 1},
        "motor": {"model": "kloss"},
        "tire": {"model": "magic_formula", "magic_formula": {"PDX1": 0.8}},
    }))
    assert p.motor.model == "kloss"
    assert isinstance(p.tire.curve, MagicFormulaParams) and p.tire.curve.PDX1 == 0.8


def test_kloss_breakdown_slip_from_rated_point() -> None:
    # Kloss through the rated point: T_r = 2 T_b / (s_r/s_b + s_b/s_r) must hold for the derived s_b
    k = PlantParams().motor.kloss
    s_r = 1.0 - k.rated_speed_rad_s / k.synchronous_speed_rad_s
    s_b = k.breakdown_slip_effective
    t = 2.0 * k.breakdown_torque_nm / (s_r / s_b + s_b / s_r)
    assert t == pytest.approx(k.rated_torque_nm, rel=1e-12)
    assert k.rated_torque_nm == pytest.approx(11000.0 / 308.4, rel=1e-3)


def test_not_a_ros_parameter_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("tester: {roller_radius_m: 0.1}\n", encoding="utf-8")
    with pytest.raises(ParameterError, match="ros__parameters"):
        load_params(p)
    with pytest.raises(ParameterError, match="cannot be read"):
        load_params(tmp_path / "missing.yaml")
