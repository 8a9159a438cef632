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
