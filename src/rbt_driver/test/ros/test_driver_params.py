"""The driver node's parameters: the shipped files are accepted, a bad limit stops it with the
dataclass's message (field, value, allowed range) and exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[4]


def test_invalid_limit_is_refused_with_its_range(tmp_path: Path, workspace_built: Path, shm_guard: None) -> None:
    from rbt_tools.testing import start_node

    proc = start_node("rbt_driver", "driver", log_dir=tmp_path, namespace="/rbt_params",
                      params_file=REPO / "src/rbt_common/config/cells/paper_tester.yaml",
                      parameters={"driver.slip_cutoff": 0.5})
    try:
        rc = proc.wait(60.0)
    finally:
        proc.stop()
    assert rc == 2, proc.log()
    assert "slip_cutoff = 0.5 is outside the rule set's range [0.24, 0.3]" in proc.log()


def test_shipped_parameters_are_logged(tmp_path: Path, probe: object) -> None:
    from rbt_tools.testing import start_node

    from rbt_msgs.msg import CellState, MotorCommand

    proc = start_node("rbt_driver", "driver", ["--ros-args", "--params-file",
                                               str(REPO / "src/rbt_common/config/cells/paper_tester.yaml"),
                                               "--params-file", str(REPO / "src/rbt_driver/config/driver.yaml")],
                      log_dir=tmp_path, namespace="/rbt_params")
    try:
        from rbt_driver.ros.cell_client import LATCHED

        states = probe.collect("/rbt_params/cell/state", CellState, LATCHED)  # type: ignore[attr-defined]
        motor = probe.collect("/rbt_params/motor/command", MotorCommand, LATCHED)  # type: ignore[attr-defined]
        probe.wait_for_messages(states, 1, 30.0, "cell/state")  # type: ignore[attr-defined]
        probe.wait_for_messages(motor, 1, 30.0, "motor/command")  # type: ignore[attr-defined]
        # no sensors: waiting for the wheel switch, motor latched off
        assert states[0].state == CellState.WAITING_FOR_WHEEL and not states[0].motor_on
        assert not motor[0].enable and motor[0].reason == "driver started: motor off"
    finally:
        assert proc.stop() == 0
        assert proc.stop_signals == ["SIGINT"]
    log = proc.log()
    assert "slip cut-off 27 %" in log and "min speed under load 2.00 km/h" in log and "sensor timeout 250 ms" in log


def test_limit_outside_the_descriptor_range_is_refused(tmp_path: Path, workspace_built: Path,
                                                       shm_guard: None) -> None:
    from rbt_tools.testing import start_node

    proc = start_node("rbt_driver", "driver", log_dir=tmp_path, namespace="/rbt_params",
                      params_file=REPO / "src/rbt_common/config/cells/paper_tester.yaml",
                      parameters={"driver.sensor_timeout_s": 100.0})
    try:
        rc = proc.wait(60.0)
    finally:
        proc.stop()
    assert rc == 2, proc.log()
    assert "driver: invalid parameters" in proc.log() and "driver.sensor_timeout_s" in proc.log()


def test_without_the_cell_configuration_the_driver_refuses_to_start(tmp_path: Path, workspace_built: Path,
                                                                   shm_guard: None) -> None:
    """No silent paper default: the roller radius and beta come from the cell configuration only."""
    from rbt_tools.testing import start_node

    proc = start_node("rbt_driver", "driver", log_dir=tmp_path, namespace="/rbt_params")
    try:
        rc = proc.wait(60.0)
    finally:
        proc.stop()
    assert rc == 2, proc.log()
    assert "cell.roller_radius_m: missing" in proc.log()
