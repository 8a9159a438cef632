"""The live ``sim_plant`` node on the graph (started like ``ros2 run``, observed from a probe).

Checked: every sensor topic and sim/truth at 1 kHz in blocks of 10 with continuous first_index
and stamps 10 ms apart (on the node's own stamps), ``motor/command`` (off: motor torque 0 and
the rollers slow down; on: torque back and they speed up), ``sim/set_wheel_present`` toggles
``sensors/wheel_present``, ``sim/inject_fault`` (dead, saturated and frozen streams, truth
untouched, invalid requests refused), exit code 0 on SIGINT alone.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.graph

NS = "/rbt_plant_test"
SENSORS = ("roller_speed", "idler_speed", "load_cell")
BLOCK = 10
PERIOD_S = 1e-3  # rbt_common config/cells/paper_tester.yaml: sample_rate_hz 1000, block_size 10
LC_MAX_N = 2500.0  # paper_tester.yaml: load_cell_range_max_n
REPO = Path(__file__).resolve().parents[4]
CELL = REPO / "src/rbt_common/config/cells/paper_tester.yaml"
PLANT = REPO / "src/rbt_sim_plant/config/plant/paper_plant.yaml"


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _assert_continuous(msgs: list[Any], what: str) -> None:
    idx = np.array([int(m.first_index) for m in msgs])
    assert np.all(np.diff(idx) == BLOCK), f"{what}: first_index gaps at {idx[1:][np.diff(idx) != BLOCK][:5]}"
    st = np.array([_stamp_ns(m) for m in msgs])
    # stamps = epoch + round(k T 1e9): consecutive blocks exactly 10 ms apart (integer ns)
    assert np.all(np.diff(st) == BLOCK * round(PERIOD_S * 1e9)), what
    assert all(m.sample_period == PERIOD_S for m in msgs), what


def test_live_plant_topics_commands_faults_and_sigint(workspace_built: Path, shm_guard: None, node_logs: Path,
                                                      probe: Any) -> None:
    from rbt_sim_plant.core.faults import FaultMode
    from rbt_tools.testing import running, start_node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_srvs.srv import SetBool

    from rbt_msgs.msg import ForceSamples, MotorCommand, PlantTruth, PresenceSwitch, SpeedSamples
    from rbt_msgs.srv import InjectFault

    # the srv constants are the core's mode numbers
    r = InjectFault.Request
    assert [int(m) for m in FaultMode] == [r.NONE, r.DEAD, r.FREEZE, r.SATURATE_HIGH, r.SATURATE_LOW]

    plant = start_node("rbt_sim_plant", "sim_plant", log_dir=node_logs, namespace=NS, params_file=CELL,
                       parameters={"plant_file": str(PLANT), "seed": 3, "duration_s": 0.0,
                                   "use_scenario_brake": False,
                                   # the commands below come without heartbeats: a long heartbeat limit
                                   "motor_heartbeat_timeout_s": 30.0})
    with running(plant):
        got: dict[str, list[Any]] = {
            s: probe.collect(f"{NS}/sensors/{s}", SpeedSamples if "speed" in s else ForceSamples) for s in SENSORS}
        truth = probe.collect(f"{NS}/sim/truth", PlantTruth)
        switch = probe.collect(f"{NS}/sensors/wheel_present", PresenceSwitch)
        probe.wait_for_messages(truth, 300, 25.0, "sim/truth (3 s of blocks)")
        probe.wait_for(lambda: all(len(got[s]) >= 300 for s in SENSORS), 5.0, "3 s of every sensor")

        # --- rate and continuity on the node's own stamps (a reliable subscriber loses nothing)
        for s in SENSORS:
            _assert_continuous(got[s], s)
            assert all(len(m.force if s == "load_cell" else m.angular_velocity) == BLOCK for m in got[s])
        _assert_continuous(truth, "sim/truth")
        span_s = (_stamp_ns(truth[299]) - _stamp_ns(truth[0])) * 1e-9
        assert span_s == pytest.approx(299 * BLOCK * PERIOD_S, abs=1e-9)  # 300 blocks = 2.99 s of samples
        # real time: the newest stamp is the ROS clock now (epoch = clock at start) within 0.5 s
        # (allows a loaded shared machine; a factor-2 rate error would be ~1.5 s off after 3 s)
        now_ns = probe.node.get_clock().now().nanoseconds
        assert abs(now_ns - _stamp_ns(truth[-1])) < 0.5e9
        assert len(switch) >= 25 and all(m.present for m in switch)  # every 100 ms, wheel on

        # --- motor/command: off -> torque 0 and the rollers slow down; on -> they speed up
        cmd_pub = probe.node.create_publisher(MotorCommand, f"{NS}/motor/command", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))

        from rbt_common.motor_auth import Kind, MotorSigner

        signer = MotorSigner(None)  # the plant runs unauthenticated (no motor_key_file): a session is enough

        def command(enable: bool) -> None:
            c = signer.next(Kind.COMMAND, enable)
            m = MotorCommand()
            m.enable, m.reason = enable, "graph test"
            m.session, m.sequence, m.auth = c.session, c.sequence, c.auth
            cmd_pub.publish(m)

        def after(pred: Any, n_blocks: int, what: str) -> list[Any]:
            """The first message satisfying pred, then n_blocks more truth messages."""
            start = len(truth)
            probe.wait_for(lambda: any(pred(m) for m in truth[start:]), 10.0, what)
            k = next(i for i in range(start, len(truth)) if pred(truth[i]))
            probe.wait_for_messages(truth, k + n_blocks + 1, 10.0, what)
            return truth[k:k + n_blocks + 1]

        w_on = float(np.mean(truth[-1].roller_angular_velocity))
        assert w_on > 3.0  # free rolling near the 12.7 rad/s no-load speed after 3 s
        command(False)
        off = after(lambda m: np.all(np.asarray(m.motor_torque) == 0.0), 30, "motor torque 0 in truth")
        w = np.array([np.mean(m.roller_angular_velocity) for m in off])
        assert np.all(np.diff(w) < 0.0) and w[-1] < w[0]  # coasting down, every block slower
        command(True)
        on = after(lambda m: np.all(np.asarray(m.motor_torque) > 0.0), 30, "motor torque back")
        w = np.array([np.mean(m.roller_angular_velocity) for m in on])
        assert np.all(np.diff(w) > 0.0)  # spinning up again

        # --- sim/set_wheel_present toggles the switch (delay 0 in the paper's plant)
        for present in (False, True):
            req = SetBool.Request()
            req.data = present
            assert probe.call(SetBool, f"{NS}/sim/set_wheel_present", req).success
            n0 = len(switch)
            probe.wait_for(lambda p=present, n0=n0: any(m.present == p for m in switch[n0:]), 5.0,
                           f"wheel_present = {present}")

        # --- sim/inject_fault
        def inject(sensor: str, mode: int) -> tuple[bool, int]:
            req = InjectFault.Request()
            req.sensor, req.mode = sensor, mode
            res = probe.call(InjectFault, f"{NS}/sim/inject_fault", req)
            m = re.search(r"from sample (\d+)", res.message)
            return bool(res.success), int(m.group(1)) if m else -1

        def from_index(msgs: list[Any], k: int, n: int, what: str) -> list[Any]:
            probe.wait_for(lambda: sum(int(m.first_index) >= k for m in msgs) >= n, 5.0, what)
            return [m for m in msgs if int(m.first_index) >= k][:n]

        ok, k_dead = inject("load_cell", InjectFault.Request.DEAD)
        assert ok and k_dead > 0
        from_index(truth, k_dead + 30 * BLOCK, 1, "0.3 s of truth with a dead load cell")
        assert not [m for m in got["load_cell"] if int(m.first_index) >= k_dead]  # nothing published
        assert from_index(got["roller_speed"], k_dead, 30, "roller speed while the load cell is dead")
        ok, k_sat = inject("load_cell", InjectFault.Request.SATURATE_HIGH)
        assert ok
        sat = from_index(got["load_cell"], k_sat, 10, "saturated load cell")
        assert int(sat[0].first_index) == k_sat  # resumes with a gap: the dead samples are lost
        assert all(np.all(np.asarray(m.force) == LC_MAX_N) for m in sat)
        ok, k_frz = inject("roller_speed", InjectFault.Request.FREEZE)
        assert ok
        frz = from_index(got["roller_speed"], k_frz, 10, "frozen roller encoder")
        held = [m for m in got["roller_speed"] if int(m.first_index) < k_frz][-1].count[-1]
        assert all(np.all(np.asarray(m.count) == held) and np.all(np.asarray(m.angular_velocity) == 0.0)
                   for m in frz)
        bad, _ = inject("roller_speed", InjectFault.Request.SATURATE_HIGH)
        assert not bad  # refused: saturation applies to the load cell only
        ok, k_clr = inject("all", InjectFault.Request.NONE)
        assert ok
        clr = from_index(got["roller_speed"], k_clr, 5, "roller encoder after clearing")
        assert np.all(np.diff(np.asarray(clr[-1].count)) >= 0) and clr[-1].count[-1] > held
        lc = from_index(got["load_cell"], k_clr, 5, "load cell after clearing")
        assert all(np.all(np.abs(np.asarray(m.force)) < LC_MAX_N) for m in lc)
        _assert_continuous(truth, "sim/truth through commands and faults")  # the truth never stops

        rc = plant.stop()
    assert rc == 0 and plant.stop_signals == ["SIGINT"], plant.log()[-2000:]
    assert re.search(r"\[sim_plant\] block timing: \d+ blocks", plant.log())
