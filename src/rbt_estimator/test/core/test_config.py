"""EstimatorConfig: the cell configuration (required) + the tuning + the calibration record, and nothing
of the plant model."""

from __future__ import annotations

import dataclasses
import math
import re
import sys
from pathlib import Path

import pytest
import yaml
from rbt_common.cell import CellConfig, load_cell
from rbt_common.errors import ConfigError, ParameterError
from rbt_estimator.core import types
from rbt_estimator.core.calibration import with_calibration
from rbt_estimator.core.config import (
    EstimatorConfig,
    EstimatorTuning,
    config_from_cell,
    config_from_mapping,
    load_config,
    tuning_from_tree,
)
from rbt_estimator.core.types import CalibrationRecord

ROOT = Path(__file__).resolve().parents[4]
CELLS = ROOT / "src/rbt_common/config/cells"
PAPER_CELL = CELLS / "paper_tester.yaml"
GEOMETRY = ("roller_radius_m", "idler_radius_m", "lever_arm_m", "wheel_load_n", "beta_rad", "load_cell_range_n",
            "load_cell_sigma_n")


def _cell_section(path: Path = PAPER_CELL) -> dict:
    return dict(yaml.safe_load(path.read_text(encoding="utf-8"))["/**"]["ros__parameters"]["cell"])


def test_no_geometry_defaults() -> None:
    """Nothing falls back to the paper's tester: every geometry field is required, and a tree
    without a cell section is refused naming the section."""
    with pytest.raises(TypeError) as exc:
        EstimatorConfig()
    for name in GEOMETRY:
        assert name in str(exc.value)
    with pytest.raises(ConfigError, match=r"^cell: section missing"):
        config_from_mapping({"estimator": {"q_load_nm2_s": 10.0}})


@pytest.mark.parametrize("missing", ["roller_radius_m", "lever_arm_m", "wheel_load_n", "beta_rad",
                                     "load_cell_range_max_n"])
def test_every_cell_key_is_required(missing: str) -> None:
    cell = _cell_section()
    del cell[missing]
    with pytest.raises(ConfigError, match=re.escape(f"cell.{missing}")):
        config_from_mapping({"cell": cell})


def test_the_paper_cell_file() -> None:
    c = load_config(PAPER_CELL)
    assert (c.roller_radius_m, c.idler_radius_m, c.lever_arm_m, c.wheel_load_n) == (0.12, 0.09125, 0.5, 4675.0)
    # docs/model.md: N = W / cos(beta/2) = 5350.4 N (rounded to 0.1 N there), beta = 58.2 deg
    assert c.normal_force_n == pytest.approx(5350.4, abs=0.05)
    assert c.beta_rad == pytest.approx(math.radians(58.2), rel=1e-12)
    assert c.load_cell_range_n == 2500.0  # min(|range_min|, |range_max|) of the cell
    # before any calibration: the kinematic filter and the prior load-cell noise (tuning default)
    assert c.drive_inertia_kg_m2 == 0.0 and c.drive_damping_nm_s_rad == 0.0 and not c.use_drive_model
    assert c.load_cell_sigma_n == EstimatorTuning().load_cell_sigma_prior_n == 5.0
    assert c.digest() == load_cell(PAPER_CELL).digest()  # calibration provenance names the cell
    assert c == config_from_cell(load_cell(PAPER_CELL))


def test_another_cell() -> None:
    c = load_config(CELLS / "lane_b_tester.yaml")
    cell = load_cell(CELLS / "lane_b_tester.yaml")
    assert (c.roller_radius_m, c.idler_radius_m, c.lever_arm_m, c.wheel_load_n, c.beta_rad) == (
        cell.roller_radius_m, cell.idler_radius_m, cell.lever_arm_m, cell.wheel_load_n, cell.beta_rad)
    assert c.load_cell_range_n == cell.load_cell_range_n
    assert c != load_config(PAPER_CELL)


@pytest.mark.parametrize(("name", "value"), [("roller_radius_m", -0.1), ("lever_arm_m", math.nan),
                                               ("wheel_load_n", 0.0), ("sensor_timeout_s", 1e9),
                                               ("drive_inertia_kg_m2", -1.0)])
def test_invalid_values_name_field_value_and_range(name: str, value: float) -> None:
    base = load_config(PAPER_CELL)
    with pytest.raises(ParameterError) as exc:
        base.replace(**{name: value})
    msg = str(exc.value)
    assert name in msg and repr(value) in msg and re.search(r"\[[-\d.e+]+, [-\d.e+]+\]", msg), msg


def test_plant_keys_are_never_read() -> None:
    """A parameter file may also hold the simulator's plant section (and the old combined layout's
    motor/tester/sensors keys): none of it reaches the estimator. The drive slope once derived from
    motor.paper.viscous_nm_s_rad * gear_ratio^2 now only comes from a calibration record."""
    cell = _cell_section()
    ref = config_from_mapping({"cell": cell})
    wild = {"cell": cell,
            "plant": {"motor": {"model": "paper", "inertia_kg_m2": 0.5, "paper": {"torque_nm": 1.0,
                                                                                   "viscous_nm_s_rad": 9.0}},
                      "sensors": {"load_cell": {"noise_sigma_n": 77.0, "bias_n": 300.0}},
                      "vehicle": {"wheel_load_n": 1234.0}},
            "motor": {"model": "paper", "inertia_kg_m2": 0.02, "paper": {"viscous_nm_s_rad": 0.2}},
            "tester": {"gear_ratio": 10.0, "roller_radius_m": 0.3},
            "sensors": {"load_cell": {"noise_sigma_n": 8.0}}}
    assert config_from_mapping(wild) == ref
    # the drive model is not a tuning key either: it is identified
    with pytest.raises(ConfigError, match=r"estimator\.drive_damping_nm_s_rad: unknown key"):
        config_from_mapping({"cell": cell, "estimator": {"drive_damping_nm_s_rad": 5.0}})


def test_mapping_overrides_and_estimator_section() -> None:
    c = config_from_mapping({"/**": {"ros__parameters": {"cell": _cell_section(),
                                                         "estimator": {"q_load_nm2_s": 10.0}}}},
                            sensor_timeout_s=0.5)
    assert c.q_load_nm2_s == 10.0
    assert c.sensor_timeout_s == 0.5
    assert tuning_from_tree({}) == EstimatorTuning()  # no estimator section: every default


def test_with_calibration_puts_the_record_into_the_filter() -> None:
    """The identified load-cell noise, and the drive J_d with b = (J_d + Jc) * a1 (core/drive.py:
    T_drive = (J_d + Jc) * alpha_free(omega), alpha_free = a0 - a1 omega); the kinematic filter until
    J_d is known; an invalid record changes nothing."""
    base = load_config(PAPER_CELL)
    jc, jd, a1 = 3.8, 6.1, 7.0
    rec = CalibrationRecord(jc, 0.01, 900, 0.5, "integral-ls", True, "ok", 0, "test", base.digest(),
                            load_cell_sigma_n=4.2, drive_free_accel_rad_s2=a1 * 12.7, drive_free_accel_slope_1_s=a1,
                            drive_free_accel_slope_stddev_1_s=0.04, drive_no_load_speed_rad_s=12.7,
                            drive_line_min_speed_rad_s=6.0)
    no_drive = with_calibration(base, rec)
    assert no_drive.load_cell_sigma_n == 4.2 and not no_drive.use_drive_model
    assert no_drive.replace(load_cell_sigma_n=base.load_cell_sigma_n) == base
    full = with_calibration(base, dataclasses.replace(rec, drive_inertia_kg_m2=jd, drive_inertia_stddev_kg_m2=0.05))
    assert full.use_drive_model and full.drive_inertia_kg_m2 == jd
    assert full.drive_damping_nm_s_rad == pytest.approx((jd + jc) * a1, rel=1e-15)
    assert with_calibration(base, None) is base
    assert with_calibration(base, CalibrationRecord.invalid("wheel_present", 0, "t", base.digest())) is base


def test_status_flags_match_the_message_definition() -> None:
    text = (ROOT / "src/rbt_msgs/msg/BrakeEstimate.msg").read_text()
    defined = dict(re.findall(r"uint32 (STATUS_\w+) = (\d+)", text))
    assert defined, "no STATUS_* constants found"
    assert defined["STATUS_TRANSIENT"] == "2048"
    for name, value in defined.items():
        assert getattr(types, name) == int(value), name


def test_core_does_not_import_rclpy() -> None:
    import subprocess

    code = ("import sys, rbt_estimator.core.estimator, rbt_estimator.core.inertia, rbt_estimator.core.calibration, "
            "rbt_estimator.core.store; assert 'rclpy' not in sys.modules")
    path = ":".join(str(ROOT / "src" / p) for p in ("rbt_estimator", "rbt_common"))
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT,
                   env={"PYTHONPATH": path, "PATH": "/usr/bin:/bin"})


def _cell_file_with_estimator_section(tmp_path: Path, est: dict) -> Path:
    doc = yaml.safe_load(PAPER_CELL.read_text(encoding="utf-8"))
    doc["/**"]["ros__parameters"]["estimator"] = est
    p = tmp_path / "cell.yaml"
    p.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return p


def test_estimator_section_in_the_cell_file(tmp_path: Path) -> None:
    """One file for the cell and the estimator's tuning (the node and `estimate --cell` read it);
    the other readers of the cell file (driver, fitter, simulator) ignore the estimator section."""
    p = _cell_file_with_estimator_section(tmp_path, {"q_load_nm2_s": 2000.0, "sensor_timeout_s": 0.2})
    c = load_config(p)
    assert c.q_load_nm2_s == 2000.0 and c.sensor_timeout_s == 0.2
    assert c.replace(q_load_nm2_s=EstimatorTuning().q_load_nm2_s,
                     sensor_timeout_s=EstimatorTuning().sensor_timeout_s) == load_config(PAPER_CELL)
    cell: CellConfig = load_cell(p)
    assert cell == load_cell(PAPER_CELL)


def test_unknown_estimator_key_is_rejected(tmp_path: Path) -> None:
    p = _cell_file_with_estimator_section(tmp_path, {"q_lod_nm2_s": 2000.0})
    with pytest.raises(ConfigError, match=r"estimator\.q_lod_nm2_s: unknown key \(known: .*q_load_nm2_s"):
        load_config(p)
