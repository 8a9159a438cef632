"""scripts/launch_cell.sh, as a user runs it: the launched cell's motor obeys its own driver only (a
foreign ``motor/command`` with enable true leaves the rollers at rest, judged on sim/truth), the
ROS log files stay in the run's folder, the session key is the owner's only, and a SIGKILLed
launch_cell.sh leaves no node running (parent-death signal)."""

from __future__ import annotations

import contextlib
import os
import signal
import stat
import subprocess
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[2]
NODES = ("plant", "estimator", "driver", "recorder")


def _processes_marked(marker: str) -> list[str]:
    """Live processes whose environment holds ``RBT_LAUNCH_TEST=marker`` (inherited by every node)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            environ = (d / "environ").read_bytes().split(b"\0")
            state = next((ln for ln in (d / "status").read_text().splitlines() if ln.startswith("State:")), "")
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if f"RBT_LAUNCH_TEST={marker}".encode() in environ and "Z (zombie)" not in state:
            found.append(f"{d.name}: {cmd}")
    return found


def test_the_launched_cell_obeys_its_own_driver_and_dies_with_the_launcher(tmp_path: Path, workspace_built: Path,
                                                                           shm_guard: None) -> None:
    from rbt_driver.ros.cell_client import CellClient
    from rbt_tools.testing import GraphProbe
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from rbt_msgs.msg import CellState, MotorCommand, PlantTruth

    out = tmp_path / "cell"
    ready = tmp_path / "ready"
    marker = uuid.uuid4().hex
    # the probe below joins the cell's domain (this test process's own one, ROS_DOMAIN_ID of the run)
    env = dict(os.environ, RBT_LAUNCH_TEST=marker)
    home_logs = Path.home() / ".ros" / "log"
    before_home = set(home_logs.iterdir()) if home_logs.is_dir() else set()
    proc = subprocess.Popen(["bash", str(REPO / "scripts/launch_cell.sh"), "--out", str(out), "--ready-file",
                             str(ready), "--scenario", "paper_spinup_no_wheel"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    probe = None
    try:
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "cell ready" in line or "did not become ready" in line:
                break
        assert ready.is_file(), "".join(lines)
        # the session key: fresh, 32 bytes, the owner's only
        key = out / "motor.key"
        assert stat.S_IMODE(key.stat().st_mode) == 0o600 and len(bytes.fromhex(key.read_text().strip())) == 32

        probe = GraphProbe(name="hygiene_probe")
        cl = CellClient(probe.node, probe.spin_once, "/rbt")
        truth: list = []
        probe.node.create_subscription(PlantTruth, "/rbt/sim/truth", truth.append, 5000)
        cl.wait(lambda: cl.state == CellState.WAITING_FOR_WHEEL and len(truth) > 10, 30.0, "the cell without wheel")
        pub = probe.node.create_publisher(MotorCommand, "/rbt/motor/command", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        probe.wait_for(lambda: {"sim_plant", "driver", "estimator"} <= {
            i.node_name for i in probe.node.get_subscriptions_info_by_topic("/rbt/motor/command")}, 20.0,
            "the cell's subscribers of motor/command")
        m = MotorCommand()
        m.enable, m.reason = True, "foreign tool"
        n = len(truth)
        pub.publish(m)
        probe.wait_for(lambda: len(truth) > n + 100, 20.0, "1 s of truth")  # 100 blocks of 10 ms
        w = np.concatenate([np.asarray(x.roller_angular_velocity) for x in truth[n:]])
        assert np.max(np.abs(w)) == 0.0  # the rollers never moved
        cl.wait(lambda: any(any("foreign motor command" in a for a in s.msg.alarms) for s in cl.states), 10.0,
                "the driver's alarm")
        probe.node.destroy_publisher(pub)

        # the ROS log files of this run are in its folder, not in ~/.ros/log
        ros_logs = list((out / "logs" / "ros").iterdir())
        assert len(ros_logs) >= len(NODES)
        after_home = set(home_logs.iterdir()) if home_logs.is_dir() else set()
        assert not {p for p in after_home - before_home if str(proc.pid) in p.name}

        # SIGKILL of the launcher: every node gets SIGTERM from the kernel (parent-death signal)
        nodes = _processes_marked(marker)
        assert len(nodes) >= 1 + len(NODES)
        t_kill = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        deadline = t_kill + 15.0  # the recorder finishes its bag on SIGTERM
        while _processes_marked(marker) and time.monotonic() < deadline:
            time.sleep(0.1)  # polling the process table, not synchronisation
        left = _processes_marked(marker)
        gone_s = time.monotonic() - t_kill
        print(f"\nSIGKILL of launch_cell.sh: every node gone after {gone_s:.2f} s")
        assert left == [], left
        # the driver stopped on the signal as on Ctrl-C: its exit path (latch "motor off", report) ran
        assert "[driver] longest receive gaps" in (out / "logs" / "driver.log").read_text()
    finally:
        if probe is not None:
            probe.close()
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        for entry in _processes_marked(marker):  # last resort: no node may outlive the test
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(entry.split(":")[0]), signal.SIGKILL)
