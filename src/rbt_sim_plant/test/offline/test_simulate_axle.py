"""simulate with an axle scenario: one bag, both stations (/rbt/left, /rbt/right), each station's
configuration under its own key (rbt_common.stations), the simulated brakes in rbt.axle_yaml."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from rbt_common.stations import station_key, station_metadata
from rbt_sim_plant.core.axle import load_axle_scenario, side_params, simulate_axle
from rbt_sim_plant.core.params import load_params, params_from_records, shipped_cell_file, shipped_plant_file
from rbt_sim_plant.offline.simulate_cli import AXLE_YAML_KEY, CELL_YAML_KEY, PLANT_YAML_KEY, main

rbt_bag = pytest.importorskip("rbt_bag.reader")

AXLE = """scenario:
  name: axle_cli
  duration_s: 1.5
  brake: {start_s: 0.8, profile: {type: ramp, from_nm: 0.0, to_nm: 600.0, duration_s: 0.5}}
  axle:
    left: {binding_torque_nm: 10.0}
    right:
      brake_gain: 0.8
      ovality: {amplitude: 0.1, phase_rad: 0.3}
      plant: {vehicle: {wheel_load_n: 4200.0}}
      cell: {wheel_load_n: 4200.0}
"""


def _write(tmp_path: Path, text: str = AXLE) -> Path:
    p = tmp_path / "axle.yaml"
    p.write_text(text, encoding="utf-8")
    return p


def test_axle_bag_holds_both_stations_with_their_records(tmp_path: Path) -> None:
    scn = _write(tmp_path)
    out = tmp_path / "bag"
    assert main(["--scenario", str(scn), "--out", str(out), "--seed", "2", "--time-offset-ns", "0"]) == 0
    with rbt_bag.open_bag(out) as bag:
        topics = set(bag.topics())
        meta = dict(bag.custom_data)
        truth: dict[str, list[float]] = {"/rbt/left": [], "/rbt/right": []}
        counts: dict[str, int] = {}
        for m in bag.messages():
            counts[m.topic] = counts.get(m.topic, 0) + 1
            if m.topic.endswith("/sim/truth"):
                truth[m.topic[: -len("/sim/truth")]].extend(bag.deserialize(m.data, m.msgtype).friction_force)
    for ns in ("/rbt/left", "/rbt/right"):
        assert {f"{ns}/sensors/roller_speed", f"{ns}/sensors/idler_speed", f"{ns}/sensors/load_cell",
                f"{ns}/sensors/wheel_present", f"{ns}/sim/truth"} <= topics
        assert counts[f"{ns}/sensors/roller_speed"] == 150  # 1.5 s at 1 kHz in blocks of 10
    # each station's records give its own parameters back (the right one with its overrides)
    base = load_params(shipped_cell_file(), shipped_plant_file())
    ax = load_axle_scenario(str(scn))
    assert ax is not None
    for side in ("left", "right"):
        ns = f"/rbt/{side}"
        got = params_from_records(meta[station_key(CELL_YAML_KEY, ns)], meta[station_key(PLANT_YAML_KEY, ns)])
        assert got == side_params(base, ax.side(side))
        view = station_metadata(meta, ns)
        assert view[CELL_YAML_KEY] == meta[station_key(CELL_YAML_KEY, ns)]
    # the stations differ (wheel load): no shared record that a one-station reader could take for both
    assert CELL_YAML_KEY not in meta and PLANT_YAML_KEY not in meta
    rec = yaml.safe_load(meta[AXLE_YAML_KEY])["axle"]
    assert rec["right"]["brake_gain"] == 0.8 and rec["left"]["binding_torque_nm"] == 10.0
    # the bag's truth is the axle simulation's (same seed): messages carry the samples unchanged
    params = {s: side_params(base, ax.side(s)) for s in ("left", "right")}
    res = simulate_axle(params, ax, seed=2)
    for side in ("left", "right"):
        np.testing.assert_array_equal(np.asarray(truth[f"/rbt/{side}"]), res[side].friction_force_n)


def test_identical_stations_also_write_the_shared_records(tmp_path: Path) -> None:
    text = AXLE.replace("      plant: {vehicle: {wheel_load_n: 4200.0}}\n      cell: {wheel_load_n: 4200.0}\n", "")
    out = tmp_path / "bag"
    assert main(["--scenario", str(_write(tmp_path, text)), "--out", str(out), "--namespace", "/lane2"]) == 0
    with rbt_bag.open_bag(out) as bag:
        meta = dict(bag.custom_data)
        assert "/lane2/left/sensors/load_cell" in bag.topics()
    assert meta[CELL_YAML_KEY] == meta[station_key(CELL_YAML_KEY, "/lane2/left")]
    assert meta[PLANT_YAML_KEY] == meta[station_key(PLANT_YAML_KEY, "/lane2/right")]


def test_side_files_only_for_an_axle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scenario", "paper_100", "--out", str(tmp_path / "b"), "--right-plant",
                 str(shipped_plant_file())]) == 2
    assert "--right-plant" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_side_plant_file_replaces_the_common_one(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    kloss = shipped_plant_file("paper_plant_kloss")
    assert main(["--scenario", str(_write(tmp_path)), "--out", str(out), "--left-plant", str(kloss)]) == 0
    with rbt_bag.open_bag(out) as bag:
        meta = dict(bag.custom_data)
    left = yaml.safe_load(meta[station_key(PLANT_YAML_KEY, "/rbt/left")])
    right = yaml.safe_load(meta[station_key(PLANT_YAML_KEY, "/rbt/right")])
    assert left["/**"]["ros__parameters"]["plant"]["motor"]["model"] == "kloss"
    assert right["/**"]["ros__parameters"]["plant"]["motor"]["model"] == "paper"
