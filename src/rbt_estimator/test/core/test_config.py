"""EstimatorConfig: validation and reading the shared parameter YAML."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import pytest
import yaml
from rbt_estimator.core import types
from rbt_estimator.core.config import EstimatorConfig, config_from_mapping, load_config
from rbt_estimator.core.errors import ConfigError

ROOT = Path(__file__).resolve().parents[4]


def test_defaults_are_the_paper_tester() -> None:
    c = EstimatorConfig()
    # docs/model.md: N = W / cos(beta/2) = 5350.4 N (rounded to 0.1 N there)
    assert c.normal_force_n == pytest.approx(5350.4, abs=0.05)
    # Jm G^2 = 0.01 * 24.67^2 = 6.0861 kg m^2 (docs/model.md: frame 9.911 - Jc 3.825)
    assert c.drive_inertia_kg_m2 == pytest.approx(9.911 - 3.825, abs=1e-3)


@pytest.mark.parametrize(("name", "value"), [("roller_radius_m", -0.1), ("lever_arm_m", math.nan),
                                               ("wheel_load_n", 0.0), ("sensor_timeout_s", 1e9)])
def test_invalid_values_name_field_value_and_range(name: str, value: float) -> None:
    with pytest.raises(ConfigError, match=re.escape(name)) as exc:
        EstimatorConfig(**{name: value})
    assert "allowed" in str(exc.value)


def test_reads_shared_yaml_keys() -> None:
    path = ROOT / "src/rbt_sim_plant/config/paper_table1.yaml"
    if not path.exists():
        pytest.skip("simulator parameter file not present")
    c = load_config(path)
    assert c.roller_radius_m == 0.12
    assert c.idler_radius_m == 0.09125
    assert c.lever_arm_m == 0.5
    assert c.wheel_load_n == 4675.0
    assert c.drive_inertia_kg_m2 == pytest.approx(0.01 * 24.67**2, rel=1e-12)
    # the paper's motor (Eq. 1, Table 1 Cm = 0.1137 N m s/rad) seen at the roller: Cm G^2 = 69.2
    assert c.drive_damping_nm_s_rad == pytest.approx(0.1137 * 24.67**2, rel=1e-12)


def test_drive_slope_only_for_the_paper_motor() -> None:
    tree = {"tester": {"gear_ratio": 10.0}, "motor": {"model": "paper", "paper": {"viscous_nm_s_rad": 0.2}}}
    assert config_from_mapping(tree).drive_damping_nm_s_rad == pytest.approx(0.2 * 10.0**2)
    # a Kloss motor's slope depends on the operating point: not derived, the old model (b = 0)
    tree["motor"]["model"] = "kloss"
    assert config_from_mapping(tree).drive_damping_nm_s_rad == 0.0
    # an explicit estimator value wins
    tree["estimator"] = {"drive_damping_nm_s_rad": 5.0}
    assert config_from_mapping(tree).drive_damping_nm_s_rad == 5.0


def test_mapping_overrides_and_estimator_section() -> None:
    c = config_from_mapping({"/**": {"ros__parameters": {"estimator": {"q_load_nm2_s": 10.0}}}},
                            sensor_timeout_s=0.5)
    assert c.q_load_nm2_s == 10.0
    assert c.sensor_timeout_s == 0.5


def test_status_flags_match_the_message_definition() -> None:
    text = (ROOT / "src/rbt_msgs/msg/BrakeEstimate.msg").read_text()
    defined = dict(re.findall(r"uint32 (STATUS_\w+) = (\d+)", text))
    assert defined, "no STATUS_* constants found"
    for name, value in defined.items():
        assert getattr(types, name) == int(value), name


def test_core_does_not_import_rclpy() -> None:
    import subprocess

    code = ("import sys, rbt_estimator.core.estimator, rbt_estimator.core.inertia, "
            "rbt_estimator.core.store; assert 'rclpy' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT,
                   env={"PYTHONPATH": str(ROOT / "src/rbt_estimator"), "PATH": "/usr/bin:/bin"})


def _shared_file_with_estimator_section(tmp_path: Path, est: dict) -> Path:
    src = Path(__file__).resolve().parents[3] / "rbt_common/config/cells/paper_tester.yaml"
    doc = yaml.safe_load(src.read_text(encoding="utf-8"))
    doc["/**"]["ros__parameters"]["estimator"] = est
    p = tmp_path / "shared.yaml"
    p.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return p


def test_estimator_section_in_the_shared_file(tmp_path: Path) -> None:
    """One file for the cell configuration and the estimator (the `estimate` CLI reads it with load_config)."""
    p = _shared_file_with_estimator_section(tmp_path, {"q_load_nm2_s": 2000.0, "sensor_timeout_s": 0.2})
    c = load_config(p)
    assert c.q_load_nm2_s == 2000.0 and c.sensor_timeout_s == 0.2
    assert c.roller_radius_m == 0.12  # the shared cell keys still apply


def test_unknown_estimator_key_is_rejected(tmp_path: Path) -> None:
    p = _shared_file_with_estimator_section(tmp_path, {"q_lod_nm2_s": 2000.0})
    with pytest.raises(ConfigError, match=r"estimator\.q_lod_nm2_s = 2000.0 is not an estimator parameter"):
        load_config(p)
