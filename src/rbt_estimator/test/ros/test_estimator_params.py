"""The live node's parameters: `cell.<key>` (read-only, required: the cell configuration file) and
`estimator.<field>` (tuning); nothing of the plant model. A node without the cell parameters does
not start (exit 2 through rbt_tools.node_runner, the message names the missing keys)."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[4]
CELL_FILE = ROOT / "src/rbt_common/config/cells/paper_tester.yaml"
OLD_SECTIONS = ("tester.", "vehicle.", "motor.", "sensors.", "plant.")


def _write(tmp_path: Path, cell_edit: dict[str, Any] | None = None, extra: dict[str, Any] | None = None,
           drop: tuple[str, ...] = ()) -> Path:
    doc = yaml.safe_load(CELL_FILE.read_text(encoding="utf-8"))
    tree = doc["/**"]["ros__parameters"]
    tree["cell"].update(cell_edit or {})
    for key in drop:
        del tree["cell"][key]
    tree.update(extra or {})
    f = tmp_path / "params.yaml"
    f.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return f


def _start(args: list[str]) -> Any:
    """(config, cell descriptors, estimator descriptors, parameter names) of a node started with args."""
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("rbt_msgs.msg")
    from rbt_estimator.ros.estimator_node import EstimatorNode

    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", *args], context=ctx)
    try:
        node = EstimatorNode(context=ctx)
        try:
            names = list(node._parameters)
            cell = {n: node.describe_parameter(n) for n in names if n.startswith("cell.")}
            est = {n: node.describe_parameter(n) for n in names if n.startswith("estimator.")}
            return node.config, cell, est, names
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_node_reads_the_cell_and_the_estimator_section(tmp_path: Path) -> None:
    """The node's configuration is exactly the offline tool's for the same file (load_config)."""
    from rbt_common.cell import CellConfig
    from rbt_estimator.core.config import EstimatorTuning, load_config

    f = _write(tmp_path, {"wheel_load_n": 5000.0, "lever_arm_m": 0.45},
               {"estimator": {"q_load_nm2_s": 2000.0, "sensor_timeout_s": 0.2}})
    cfg, cell, est, names = _start(["--params-file", str(f)])
    assert cfg.q_load_nm2_s == 2000.0 and cfg.sensor_timeout_s == 0.2
    assert cfg.wheel_load_n == 5000.0 and cfg.lever_arm_m == 0.45
    assert cfg == load_config(f)
    assert not cfg.use_drive_model  # no calibration record yet: the kinematic filter
    assert set(cell) == {f"cell.{x.name}" for x in fields(CellConfig)}
    assert set(est) == {f"estimator.{x.name}" for x in fields(EstimatorTuning)}
    for key, d in cell.items():
        assert d.read_only, key
        assert d.description.startswith("["), key  # unit first, e.g. "[m] roller radius r_r"
    for key, d in est.items():
        if key not in ("estimator.calib_fit_offset", "estimator.calib_fit_viscous"):
            assert d.description.startswith("[") and not d.read_only, key
    # nothing of the plant model or of the old combined layout is a parameter
    assert not [n for n in names if n.startswith(OLD_SECTIONS)]


def test_a_plant_section_in_the_file_changes_nothing(tmp_path: Path) -> None:
    """A parameter file that also holds the simulator's plant section (wrong values on purpose) gives
    the node the same configuration: undeclared parameters are not read."""
    ref, *_ = _start(["--params-file", str(_write(tmp_path))])
    plant = {"plant": {"motor": {"model": "paper", "inertia_kg_m2": 0.5},
                       "sensors": {"load_cell": {"noise_sigma_n": 50.0}}},
             "motor": {"inertia_kg_m2": 0.02}, "tester": {"gear_ratio": 20.0}}
    cfg, _cell, _est, names = _start(["--params-file", str(_write(tmp_path, extra=plant))])
    assert cfg == ref
    assert not [n for n in names if n.startswith(OLD_SECTIONS)]


def _main(args: list[str], capfd: pytest.CaptureFixture[str]) -> tuple[int, str]:
    pytest.importorskip("rclpy")
    pytest.importorskip("rbt_msgs.msg")
    from rbt_estimator.ros.estimator_node import main

    code = main(["estimator", "--ros-args", *args])
    return code, capfd.readouterr().err


def test_node_refuses_to_start_without_the_cell_parameters(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """main() = rbt_tools.node_runner.run_node: exit 2 and the missing keys named, nothing spun."""
    code, err = _main(["-p", "estimator.q_load_nm2_s:=2000.0"], capfd)
    assert code == 2, err
    assert "estimator: invalid parameters" in err and "cell.roller_radius_m" in err and "cell.beta_rad" in err
    code, err = _main(["--params-file", str(_write(tmp_path, drop=("lever_arm_m",)))], capfd)
    assert code == 2, err
    assert "cell.lever_arm_m" in err and "cell.roller_radius_m" not in err


def test_node_refuses_an_out_of_range_cell_value(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    code, err = _main(["--params-file", str(_write(tmp_path, {"lever_arm_m": -0.5}))], capfd)
    assert code == 2, err
    assert "cell.lever_arm_m" in err
