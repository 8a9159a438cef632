"""The live ``sim_plant`` node's configuration and brake API on the graph (started like ``ros2 run``).

Checked through the real node: the cell file (``cell.*`` parameters) and ``plant_file`` shape what
it publishes (the lane-B cell's encoder resolution and load-cell range, its plant's Jc and wheel
load in sim/truth); a missing cell key or a cell key in the plant file ends it with exit code 2
and a message naming the key; ``sim/start_brake`` applies the selected profile from the sample it
names (the paper_100 ramp, exactly, in sim/truth), ``sim/release_brake`` makes the brake torque 0
from the sample it names, the run-time parameter ``brake_scenario`` selects another profile
(paper_2p5's slip hold, then held at 2.5 %) and releases the brake, and an unknown scenario is
refused without changing anything.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[4]
CELLS = REPO / "src/rbt_common/config/cells"
PLANTS = REPO / "src/rbt_sim_plant/config/plant"
NS = "/rbt_brake_test"
PERIOD_S = 1e-3  # both cells: 1 kHz


def _truth_by_sample(truth: list[Any]) -> dict[str, np.ndarray]:
    """Sample index, brake torque and slip of every truth sample received so far."""
    k = np.concatenate([int(m.first_index) + np.arange(len(m.brake_torque)) for m in truth])
    tb = np.concatenate([np.asarray(m.brake_torque) for m in truth])
    s = np.concatenate([np.asarray(m.slip) for m in truth])
    return {"k": k, "tb": tb, "slip": s}


def _from_sample(msg: str) -> int:
    m = re.search(r"from sample (\d+)", msg)
    assert m, msg
    return int(m.group(1))


def test_brake_api_start_release_select(workspace_built: Path, shm_guard: None, node_logs: Path,
                                        probe: Any) -> None:
    from rbt_tools.testing import running, start_node
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from std_srvs.srv import Trigger

    from rbt_msgs.msg import PlantTruth

    plant = start_node("rbt_sim_plant", "sim_plant", log_dir=node_logs, namespace=NS,
                       params_file=CELLS / "paper_tester.yaml",
                       parameters={"plant_file": str(PLANTS / "paper_plant.yaml"), "scenario": "paper_100",
                                   "seed": 4, "duration_s": 0.0, "use_scenario_brake": False})
    with running(plant):
        truth = probe.collect(f"{NS}/sim/truth", PlantTruth)

        def wait_sample(k: int, what: str) -> None:
            probe.wait_for(lambda: bool(truth) and int(truth[-1].first_index) >= k, 15.0, what)

        def trigger(name: str) -> str:
            res = probe.call(Trigger, f"{NS}/sim/{name}", Trigger.Request())
            assert res.success, res.message
            return str(res.message)

        def set_brake_scenario(value: str) -> Any:
            req = SetParameters.Request()
            req.parameters = [Parameter(name="brake_scenario", value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value=value))]
            return probe.call(SetParameters, f"{NS}/sim_plant/set_parameters", req).results[0]

        probe.wait_for_messages(truth, 100, 25.0, "1 s of sim/truth (the rollers spin up)")
        # --- released at start (use_scenario_brake false): no torque
        assert np.all(_truth_by_sample(truth)["tb"] == 0.0)

        # --- start: the node's own scenario's profile (paper_100: 0 -> 1800 N m in 0.5 s) from sample k0
        msg = trigger("start_brake")
        assert "'paper_100'" in msg
        k0 = _from_sample(msg)
        wait_sample(k0 + 300, "0.3 s of brake")
        msg = trigger("release_brake")
        k1 = _from_sample(msg)
        assert k1 > k0 + 300
        wait_sample(k1 + 300, "0.3 s released")
        d = _truth_by_sample(truth)
        before, ramp, rel = d["k"] < k0, (d["k"] >= k0) & (d["k"] < k1), d["k"] >= k1
        assert np.all(d["tb"][before] == 0.0)
        # the ramp in profile time (k - k0) T, exactly (the open-loop profile: only float rounding)
        want = np.minimum(1800.0 * (d["k"][ramp] - k0) * PERIOD_S / 0.5, 1800.0)
        assert np.allclose(d["tb"][ramp], want, rtol=0.0, atol=1e-9)
        assert np.all(d["tb"][rel] == 0.0)

        # --- another profile at run time: paper_2p5's slip hold; selecting it keeps the brake released
        r = set_brake_scenario("paper_2p5")
        assert r.successful, r.reason
        msg = trigger("start_brake")
        assert "'paper_2p5' (slip_hold)" in msg
        k2 = _from_sample(msg)
        wait_sample(k2 + 1500, "1.5 s of slip hold")
        d = _truth_by_sample(truth)
        assert np.all(d["tb"][(d["k"] >= k1) & (d["k"] < k2)] == 0.0)
        held = (d["k"] >= k2 + 800) & (d["k"] < k2 + 1500)
        # test_simulator's hold tolerance (2 % of the target) after the approach (~0.45 s in paper_2p5)
        assert held.sum() == 700
        assert np.max(np.abs(d["slip"][held] - 0.025)) < 0.02 * 0.025

        # --- an unknown scenario is refused and changes nothing: the profile and the brake stay
        r = set_brake_scenario("no_such_scenario")
        assert not r.successful and "not found" in r.reason
        got = probe.call(GetParameters, f"{NS}/sim_plant/get_parameters",
                         GetParameters.Request(names=["brake_scenario"]))
        assert got.values[0].string_value == "paper_2p5"
        n = len(truth)
        probe.wait_for_messages(truth, n + 20, 5.0, "0.2 s more")
        assert all(np.all(np.asarray(m.brake_torque) > 0.0) for m in truth[n:])

        # --- '' selects the node's own scenario's profile again, releasing the applied brake
        r = set_brake_scenario("")
        assert r.successful, r.reason
        n = len(truth)
        probe.wait_for_messages(truth, n + 20, 5.0, "0.2 s after the selection")
        assert np.all(np.asarray(truth[-1].brake_torque) == 0.0)
        assert np.all(np.asarray(truth[-10].brake_torque) == 0.0)  # released (not a ramp's start)
        msg = trigger("start_brake")
        assert "'paper_100' (points)" in msg

        rc = plant.stop()
    assert rc == 0 and plant.stop_signals == ["SIGINT"], plant.log()[-2000:]


def test_cell_and_plant_files_shape_the_node_and_bad_ones_exit_2(workspace_built: Path, shm_guard: None,
                                                                 node_logs: Path, probe: Any, tmp_path: Path) -> None:
    from rbt_tools.testing import running, start_node

    from rbt_msgs.msg import ForceSamples, PlantTruth, SpeedSamples

    # the lane-B cell and plant: their values, not the paper's, in every message
    plant = start_node("rbt_sim_plant", "sim_plant", log_dir=node_logs, namespace=NS, name="lane_b",
                       params_file=CELLS / "lane_b_tester.yaml",
                       parameters={"plant_file": str(PLANTS / "lane_b_plant.yaml"), "duration_s": 0.0,
                                   "use_scenario_brake": False})
    with running(plant):
        idler = probe.collect(f"{NS}/sensors/idler_speed", SpeedSamples)
        lc = probe.collect(f"{NS}/sensors/load_cell", ForceSamples)
        truth = probe.collect(f"{NS}/sim/truth", PlantTruth)
        probe.wait_for(lambda: bool(idler) and bool(lc) and bool(truth), 25.0, "lane-B messages")
        assert idler[0].counts_per_revolution == 2048  # lane_b_tester.yaml (paper: 4096)
        assert (lc[0].range_min, lc[0].range_max) == (-4000.0, 4000.0)
        assert truth[0].inertia_jc == pytest.approx(2.55, rel=1e-15)  # lane_b_plant: 0.15 + 2 * 1.2
        assert truth[0].wheel_load == 6000.0
        assert plant.stop() == 0

    # no cell file: every cell key is missing, refused by name; exit 2 before anything is published
    bad = start_node("rbt_sim_plant", "sim_plant", log_dir=node_logs, namespace=NS, name="no_cell",
                     parameters={"plant_file": str(PLANTS / "paper_plant.yaml")})
    assert bad.wait(30.0) == 2, bad.log()[-2000:]
    assert re.search(r"missing cell\.roller_radius_m, cell\.idler_radius_m", bad.log())

    # a cell key in the plant file
    text = (PLANTS / "paper_plant.yaml").read_text(encoding="utf-8")
    wrong = tmp_path / "plant_with_gear_ratio.yaml"
    wrong.write_text(text.replace("      tester:\n", "      tester:\n        gear_ratio: 24.67\n"), encoding="utf-8")
    bad = start_node("rbt_sim_plant", "sim_plant", log_dir=node_logs, namespace=NS, name="cell_key",
                     params_file=CELLS / "paper_tester.yaml", parameters={"plant_file": str(wrong)})
    assert bad.wait(30.0) == 2, bad.log()[-2000:]
    assert "plant.tester.gear_ratio: a cell key" in bad.log() and "cell.gear_ratio in the cell file" in bad.log()
