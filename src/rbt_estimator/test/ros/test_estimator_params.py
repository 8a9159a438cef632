"""The live node reads `estimator.<field>` (and the shared tester keys) from the shared parameter file."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

PARAMS = Path(__file__).resolve().parents[3] / "rbt_sim_plant/config/paper_table1.yaml"


def test_node_reads_the_estimator_section_of_the_shared_file(tmp_path: Path) -> None:
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("rbt_msgs.msg")
    from rbt_estimator.ros.estimator_node import EstimatorNode

    doc = yaml.safe_load(PARAMS.read_text(encoding="utf-8"))
    doc["/**"]["ros__parameters"]["estimator"] = {"q_load_nm2_s": 2000.0, "sensor_timeout_s": 0.2}
    doc["/**"]["ros__parameters"]["vehicle"]["wheel_load_n"] = 5000.0
    f = tmp_path / "shared.yaml"
    f.write_text(yaml.safe_dump(doc), encoding="utf-8")
    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(f)], context=ctx)
    try:
        node = EstimatorNode(context=ctx)
        try:
            assert node.config.q_load_nm2_s == 2000.0 and node.config.sensor_timeout_s == 0.2
            assert node.config.wheel_load_n == 5000.0
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def _node_config(tmp_path: Path, edit: dict, estimator: dict | None = None) -> tuple[object, dict]:
    """The config of a node started on the shared file with `edit` ({dotted key: value}) applied."""
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("rbt_msgs.msg")
    from rbt_estimator.ros.estimator_node import DERIVED_SOURCES, EstimatorNode

    doc = yaml.safe_load(PARAMS.read_text(encoding="utf-8"))
    tree = doc["/**"]["ros__parameters"]
    for key, value in edit.items():
        node = tree
        *path, leaf = key.split(".")
        for part in path:
            node = node[part]
        node[leaf] = value
    if estimator is not None:
        tree["estimator"] = estimator
    f = tmp_path / "tester.yaml"
    f.write_text(yaml.safe_dump(doc), encoding="utf-8")
    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(f)], context=ctx)
    try:
        node = EstimatorNode(context=ctx)
        try:
            descriptors = {k: node.describe_parameter(k) for k in DERIVED_SOURCES}
            return node.config, descriptors
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


OTHER_TESTER = {"motor.inertia_kg_m2": 0.02, "tester.gear_ratio": 20.0,
                "sensors.load_cell.noise_sigma_n": 8.0, "sensors.load_cell.range_min_n": -3000.0,
                "sensors.load_cell.range_max_n": 4000.0}


def test_node_derives_drive_inertia_and_load_cell_from_the_shared_keys(tmp_path: Path) -> None:
    """Another tester's file alone sets the drive inertia (Jm G^2) and the load-cell noise and range,
    exactly as the offline tool's config_from_mapping does (same file, same config)."""
    from rbt_estimator.core.config import load_config

    cfg, desc = _node_config(tmp_path, OTHER_TESTER)
    assert cfg.drive_inertia_kg_m2 == pytest.approx(0.02 * 20.0**2, rel=1e-15)  # 8 kg m^2
    assert cfg.load_cell_sigma_n == 8.0
    assert cfg.load_cell_range_n == 3000.0  # the smaller |end| (config_from_mapping's rule)
    assert cfg == load_config(tmp_path / "tester.yaml")
    for key, d in desc.items():
        assert d.read_only, key
        assert d.description.startswith("["), key  # unit first, e.g. "[kg m^2] ..."


def test_estimator_keys_still_override_the_shared_keys(tmp_path: Path) -> None:
    cfg, _ = _node_config(tmp_path, OTHER_TESTER, {"drive_inertia_kg_m2": 5.0, "load_cell_sigma_n": 6.0})
    assert cfg.drive_inertia_kg_m2 == 5.0 and cfg.load_cell_sigma_n == 6.0
    assert cfg.load_cell_range_n == 3000.0  # not overridden: still from the shared keys


def test_paper_file_gives_the_paper_defaults(tmp_path: Path) -> None:
    from rbt_estimator.core.config import EstimatorConfig

    cfg, _ = _node_config(tmp_path, {})
    # Table 1: Jm G^2 = 0.01 * 24.67^2 (the same expression as the default), sigma 5 N, range 2500 N
    assert cfg == EstimatorConfig()
