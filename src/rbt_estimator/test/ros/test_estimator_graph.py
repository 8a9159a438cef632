"""The live `estimator` node on the graph: sensor blocks in, estimates out, calibration service,
persisted calibration reloaded at start."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sim_util

pytestmark = [pytest.mark.graph,
              pytest.mark.skipif(not sim_util.sim_available(), reason="simulator not available")]

NS = "/rbt"
FLOW_WINDOW = 50  # blocks in flight before waiting for the estimates to catch up (keep_last 100)


def _publish_run(probe: Any, r: Any, est: list, t_end_s: float) -> int:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from rbt_msgs.msg import ForceSamples, SpeedSamples

    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)
    pubs = {t: probe.node.create_publisher(c, f"{NS}/sensors/{t}", qos) for t, c in
            (("roller_speed", SpeedSamples), ("idler_speed", SpeedSamples), ("load_cell", ForceSamples))}
    for p in pubs.values():
        probe.wait_for(lambda p=p: p.get_subscription_count() >= 1, 20.0, "estimator subscriptions")
    dt = r.sample_period_s
    n = int(t_end_s / dt)
    blocks = 0
    for a in range(0, n, 10):
        b = slice(a, a + 10)
        ns = round(float(r.t_s[a]) * 1e9)
        for topic, om, cnt in (("roller_speed", r.roller_omega_meas_rad_s, r.roller_count),
                               ("idler_speed", r.idler_omega_meas_rad_s, r.idler_count)):
            m = SpeedSamples()
            m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
            m.first_index, m.sample_period = a, dt
            m.angular_velocity = [float(v) for v in om[b]]
            m.count = [int(v) for v in cnt[b]]
            m.counts_per_revolution = 4096
            pubs[topic].publish(m)
        f = ForceSamples()
        f.header.stamp.sec, f.header.stamp.nanosec = ns // 10**9, ns % 10**9
        f.first_index, f.sample_period = a, dt
        f.force = [float(v) for v in r.load_cell_force_meas_n[b]]
        f.range_min, f.range_max = -2500.0, 2500.0
        pubs["load_cell"].publish(f)
        blocks += 1
        if blocks % FLOW_WINDOW == 0:
            probe.wait_for(lambda k=blocks: len(est) >= k - 2, 20.0, "estimates catching up")
    return blocks


def test_estimates_calibration_service_and_reload(workspace_built: Path, shm_guard: None, node_logs: Path,
                                                  tmp_path: Path) -> None:
    from rbt_tools.testing import GraphProbe, running, start_node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from rbt_msgs.msg import BrakeEstimate, InertiaCalibration
    from rbt_msgs.srv import Calibrate

    cal_file = tmp_path / "cal.json"
    r = sim_util.run_sim("paper_spinup_no_wheel", 1)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node = start_node("rbt_estimator", "estimator", namespace=NS, log_dir=node_logs, params_file=sim_util.CELL_FILE,
                      parameters={"calibration_file": str(cal_file)})
    with running(node), GraphProbe() as probe:
        est = probe.collect(f"{NS}/estimate", BrakeEstimate)
        blocks = _publish_run(probe, r, est, 2.5)
        probe.wait_for(lambda: len(est) >= blocks - 2, 30.0, "all estimates")
        assert all(e.status & 1 for e in est)  # NOT_CALIBRATED before the calibration
        assert all(math.isnan(e.inertia_jc) for e in est)
        resp = probe.call(Calibrate, f"{NS}/estimator/calibrate", Calibrate.Request(duration=0.0), 30.0)
        assert resp.success, resp.message
        # within 3 sigma (the 0.3 % target per seed is test_accuracy_sim's; this spin-up, seed 1,
        # is its -0.38 % case)
        assert abs(resp.calibration.inertia_jc - 3.825) <= 3 * resp.calibration.inertia_jc_stddev
        assert math.isfinite(resp.calibration.drive_acceleration_slope)  # the drive line of the spin-up
        assert cal_file.exists()
    assert node.returncode == 0 or node.returncode is None or node.returncode in (0, -2), node.log()
    node2 = start_node("rbt_estimator", "estimator", namespace=NS, log_dir=node_logs, name="estimator2",
                       params_file=sim_util.CELL_FILE, parameters={"calibration_file": str(cal_file)})
    with running(node2), GraphProbe() as probe:
        cal = probe.collect(f"{NS}/calibration", InertiaCalibration, latched)
        probe.wait_for_messages(cal, 1, 30.0, "the reloaded calibration (transient local)")
        assert cal[0].valid and abs(cal[0].inertia_jc - resp.calibration.inertia_jc) < 1e-12
        assert np.isfinite(cal[0].inertia_jc_stddev)


def test_the_executable_exits_2_without_the_cell_configuration(workspace_built: Path, node_logs: Path) -> None:
    """`ros2 run rbt_estimator estimator` without --params-file: exit 2 (rbt_tools.node_runner), the
    log names the missing cell keys; nothing is spun."""
    from rbt_tools.testing import running, start_node

    node = start_node("rbt_estimator", "estimator", namespace=NS, log_dir=node_logs, name="estimator_no_cell")
    with running(node):
        assert node.wait(60) == 2, node.log()
    log = node.log()
    assert "estimator: invalid parameters" in log and "cell.roller_radius_m" in log and "cell.lever_arm_m" in log
