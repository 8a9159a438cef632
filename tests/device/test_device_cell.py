"""The whole cell on the device path (scripts/launch_cell.sh --device emulator): a disconnect of the
PLC emulator in the middle of a brake test puts the cell in FAULT with the motor off (the device
node's motor/status or the controller's sensor timeout, and the PLC's own heartbeat watchdog),
and the cell recovers after a reset once the data flow again."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
from pathlib import Path
from typing import Any

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
NS = "/rbt"


def _stop(proc: subprocess.Popen[str]) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
    return out


def _settle(c: Any) -> None:
    """Until the cell has been IDLE or WAITING_FOR_WHEEL for 1 s (a FAULT at start-up on a loaded
    machine is the interlock doing its job: reset it, as the session runner does)."""
    import time

    from rbt_msgs.msg import CellState

    calm_since = [time.monotonic()]

    def calm() -> bool:
        if c.state == CellState.FAULT:
            c.reset()
            calm_since[0] = time.monotonic()
        elif c.state not in (CellState.IDLE, CellState.WAITING_FOR_WHEEL):
            calm_since[0] = time.monotonic()
        return time.monotonic() - calm_since[0] >= 1.0

    c.wait(calm, 30.0, "a calm cell (IDLE or WAITING_FOR_WHEEL for 1 s)")


def test_emulator_disconnect_mid_test_faults_the_cell_with_the_motor_off(tmp_path: Path, workspace_built: Path,
                                                                         shm_guard: None) -> None:
    from rbt_driver.ros.cell_client import CellClient
    from rbt_sim_plant.emulator.bench import BenchClient
    from rbt_tools.testing import GraphProbe

    from rbt_msgs.msg import CellState
    from rbt_msgs.srv import StartTest

    out = tmp_path / "cell"
    ready = tmp_path / "ready"
    proc = subprocess.Popen(["bash", str(REPO / "scripts/launch_cell.sh"), "--device", "emulator", "--no-recorder",
                             "--scenario", "paper_spinup_no_wheel", "--out", str(out), "--ready-file", str(ready)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    probe = GraphProbe(name=f"device_cell_{os.getpid()}")
    text = ""
    try:
        c = CellClient(probe.node, probe.spin_once, NS)
        c.wait(lambda: ready.is_file() or proc.poll() is not None, 90.0, "the cell ready")
        assert ready.is_file(), _stop(proc)
        ports = json.loads((out / "logs" / "emulator_ports.json").read_text())
        bench = BenchClient("127.0.0.1", ports["bench_port"])
        c.wait(lambda: c.state is not None, 20.0, "cell/state")
        _settle(c)
        c.set_wheel(True)
        c.wait(lambda: c.states[-1].msg.wheel_present, 10.0, "the driver seeing the wheel")
        n = len(c.states)
        res = c.start_test("device_disconnect", StartTest.Request.MODE_INSPECTION)
        assert res.accepted, res.message
        c.wait_state(CellState.TESTING, CellState.FAULT, timeout_s=30.0, since=n)
        assert c.state == CellState.TESTING, c.describe()
        assert bench.request("status")["motor_output"]
        n = len(c.states)
        bench.request("network_down", duration_s=1.5, mode="close")  # the PLC's link goes
        fault = c.wait_state(CellState.FAULT, timeout_s=5.0, since=n)
        # the device node's motor/status says at once that the PLC is gone (the controller's sensor
        # timeout, 250 ms, would come next)
        assert fault.reason.startswith(("sensor timeout", "the motor did not switch on (motor/status: PLC not "
                                                          "connected)")), fault.reason
        assert not fault.motor_on
        c.wait(lambda: not c.motor[-1].msg.enable, 2.0, "motor/command off")
        # the PLC drops the motor on its own: no heartbeat through the broken link (its watchdog: the
        # controller's motor-off command cannot reach it either)
        c.wait(lambda: not bench.request("status")["motor_output"], 2.0, "the PLC dropping the motor")
        emu: dict[str, Any] = bench.request("status")
        assert any(t[1] == "HEARTBEAT" and t[2] <= 0.1 for t in emu["trips"]), emu["trips"]
        c.wait(lambda: bench.request("status")["connections"] == 1, 20.0, "the device node reconnected")
        c.wait(lambda: c.reset().success, 20.0, "reset accepted once the data flow again")
        _settle(c)
        n = len(c.states)
        res = c.start_test("after_reset", StartTest.Request.MODE_INSPECTION)
        assert res.accepted, res.message
        c.wait_state(CellState.TESTING, CellState.FAULT, timeout_s=30.0, since=n)
        assert c.state == CellState.TESTING, c.describe()  # recovered: the motor runs again
        assert bench.request("status")["motor_output"]
        c.stop()
        c.wait_state(CellState.STOPPED, timeout_s=10.0, since=n)
        bench.close()
    finally:
        probe.close()
        text = _stop(proc)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, text
    for name in ("driver", "daq", "bench", "emulator", "estimator"):
        assert f"{name} exited 0" in text, text
    assert "command block released" in (out / "logs" / "daq.log").read_text()
