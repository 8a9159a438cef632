"""DriverConfig: guideline defaults, validation messages, the shared parameter files."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from rbt_driver.core.config import DriverConfig, config_from_mapping, load_config
from rbt_driver.core.errors import ConfigError

PKG = Path(__file__).resolve().parents[2]
REPO = PKG.parents[1]
CELL_YAML = REPO / "src/rbt_common/config/cells/paper_tester.yaml"
DRIVER_YAML = PKG / "config/driver.yaml"


def test_defaults_are_the_guideline_values() -> None:
    cfg = DriverConfig()
    # German brake-tester guideline (domain notes): slip switch-off 27 +/- 3 %
    assert cfg.slip_cutoff == 0.27
    assert (cfg.slip_cutoff_min, cfg.slip_cutoff_max) == (0.24, 0.30)
    # 4 km/h for M1/N1 under load = 1.1111 m/s
    assert math.isclose(cfg.min_roller_surface_speed_under_load_m_s, 4.0 / 3.6, rel_tol=1e-12)


def test_sin_beta_of_the_paper() -> None:
    # docs/model.md: sin(beta) = 0.8499 for beta = 58.2 deg (4 digits printed there)
    assert abs(DriverConfig().sin_beta - 0.8499) < 5e-5


@pytest.mark.parametrize("cutoff", [0.2, 0.31])
def test_cutoff_outside_the_rule_set_names_field_value_and_range(cutoff: float) -> None:
    with pytest.raises(ConfigError, match=rf"slip_cutoff = {cutoff}.*\[0.24, 0.3\]"):
        DriverConfig(slip_cutoff=cutoff)


def test_a_wider_rule_set_allows_other_cutoffs() -> None:
    cfg = DriverConfig(slip_cutoff=0.20, slip_cutoff_min=0.15, slip_cutoff_max=0.35)
    assert cfg.slip_cutoff == 0.20


@pytest.mark.parametrize(("field", "value", "match"), [
    # the shared message of rbt_common.fields: key = value: what is allowed
    ("sensor_timeout_s", 0.0, r"sensor_timeout_s = 0.0: must be a finite number in \[0.005, 60\] s"),
    ("lockup_time_limit_s", math.nan, r"lockup_time_limit_s = nan: must be a finite number"),
    ("slip_confirm_samples", 2.5, r"slip_confirm_samples = 2.5: must be an integer in \[1, 1000\]"),
    ("max_test_duration_s", True, r"max_test_duration_s = True: must be a finite number"),
    ("require_calibration_for_tire_modelling", 1, r"must be true or false"),
    ("lockup_slip", 0.2, r"lockup_slip = 0.2: must be a finite number in \[0.5, 1\]"),
])
def test_invalid_values(field: str, value: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        DriverConfig(**{field: value})  # type: ignore[arg-type]


def test_empty_rule_range_and_lockup_below_cutoff() -> None:
    with pytest.raises(ConfigError, match="range is empty"):
        DriverConfig(slip_cutoff_min=0.3, slip_cutoff_max=0.25, slip_cutoff=0.27)
    with pytest.raises(ConfigError, match=r"lockup_slip = 0\.6 must exceed slip_cutoff = 0\.7"):
        DriverConfig(slip_cutoff=0.7, slip_cutoff_min=0.5, slip_cutoff_max=0.9, lockup_slip=0.6)


def test_unknown_driver_key_is_an_error() -> None:
    with pytest.raises(ConfigError, match=r"driver\.slip_cutof: unknown driver parameter"):
        config_from_mapping({"driver": {"slip_cutof": 0.27}})


def test_shipped_files_build_the_config() -> None:
    cfg = load_config(CELL_YAML, DRIVER_YAML)
    # tester geometry from the cell configuration of the paper's tester (Table 1)
    assert cfg.roller_radius_m == 0.12
    assert abs(math.degrees(cfg.beta_rad) - 58.2) < 1e-9
    assert cfg.slip_cutoff == 0.27
    # the paper's soft motor drops to ~3.3 km/h under load (docs/model.md E5): the shipped file
    # uses the guideline's 2 km/h class limit (= the paper's 2-5.5 km/h specification)
    assert math.isclose(cfg.min_roller_surface_speed_under_load_m_s * 3.6, 2.0, rel_tol=1e-3)


def test_overrides_and_wrapped_trees() -> None:
    tree = {"/**": {"ros__parameters": {"cell": {"roller_radius_m": 0.1}, "driver": {"slip_cutoff": 0.25}}}}
    cfg = config_from_mapping(tree, max_test_duration_s=3.0)
    assert (cfg.roller_radius_m, cfg.slip_cutoff, cfg.max_test_duration_s) == (0.1, 0.25, 3.0)
    with pytest.raises(ConfigError, match="cannot read parameter file"):
        load_config(PKG / "no_such.yaml")
