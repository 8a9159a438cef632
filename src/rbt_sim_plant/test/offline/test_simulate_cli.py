"""simulate CLI: bag layout, topics, content equal to the batch result, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rbt_sim_plant.core.params import load_params, shipped_cell_file, shipped_plant_file, with_plant
from rbt_sim_plant.core.scenario import load_scenario
from rbt_sim_plant.core.simulator import simulate
from rbt_sim_plant.offline.simulate_cli import main

rbt_bag = pytest.importorskip("rbt_bag.reader")


def _decoded(path: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with rbt_bag.open_bag(path) as bag:
        for m in bag.messages():
            out.setdefault(m.topic, []).append((m.log_time_ns, bag.deserialize(m.data, m.msgtype)))
    return out


def test_bag_topics_content_and_determinism(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    # a fixed time base (without it the stamps start at the wall clock: test_simulate_time_base)
    fixed = ["--time-offset-ns", "0"]
    assert main(["--scenario", "paper_spinup_no_wheel", "--out", str(a), "--seed", "5", *fixed]) == 0
    assert main(["--scenario", "paper_spinup_no_wheel", "--out", str(b), "--seed", "5", *fixed]) == 0
    assert (a / "metadata.yaml").is_file()
    da, db = _decoded(a), _decoded(b)
    assert set(da) == {"/rbt/sensors/roller_speed", "/rbt/sensors/idler_speed", "/rbt/sensors/load_cell",
                       "/rbt/sensors/wheel_present", "/rbt/sim/truth"}
    assert len(da["/rbt/sensors/load_cell"]) == 300  # 3 s / (10 samples / 1 kHz)
    # decoded messages equal (never compare raw CDR: padding is not deterministic)
    for topic, msgs in da.items():
        for (ta, ma), (tb, mb) in zip(msgs, db[topic], strict=True):
            assert ta == tb
            assert repr(ma) == repr(mb)
    # content equals the batch simulate() for the same seed
    r = simulate(load_params(shipped_cell_file(), shipped_plant_file()), load_scenario("paper_spinup_no_wheel"), seed=5)
    force = np.concatenate([m.force for _, m in da["/rbt/sensors/load_cell"]])
    assert np.array_equal(force, r.load_cell_force_meas_n)
    counts = np.concatenate([m.count for _, m in da["/rbt/sensors/roller_speed"]])
    assert np.array_equal(counts, r.roller_count)
    first = da["/rbt/sim/truth"][1][1]
    assert first.first_index == 10 and first.sample_period == 1e-3
    assert first.header.stamp.sec == 0 and first.header.stamp.nanosec == 10_000_000  # t = 10 ms
    assert first.inertia_jc == 3.825
    # switch published on start and every 100 ms: 30 messages in 3 s, all "no wheel"
    sw = da["/rbt/sensors/wheel_present"]
    assert len(sw) == 30 and not any(m.present for _, m in sw)


def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scenario", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "p.yaml"
    text = shipped_plant_file().read_text(encoding="utf-8")
    text = text.replace("      tester:\n", "      tester:\n        lever_arm_m: 0.5\n")
    bad.write_text(text, encoding="utf-8")
    assert main(["--plant", str(bad), "--scenario", "paper_100", "--out", str(tmp_path / "y")]) == 2
    assert "plant.tester.lever_arm_m: a cell key" in capsys.readouterr().err
    # a plant file given as the cell file: its cell section is missing
    assert main(["--cell", str(shipped_plant_file()), "--scenario", "paper_100", "--out", str(tmp_path / "z")]) == 2
    assert "cell: section missing" in capsys.readouterr().err
    # the old single file is refused with the way out
    assert main(["--params", str(bad), "--scenario", "paper_100", "--out", str(tmp_path / "w")]) == 2
    assert "--cell FILE" in capsys.readouterr().err and not (tmp_path / "w").exists()


def test_bag_equals_the_live_node_mapping_block_by_block(tmp_path: Path) -> None:
    # The bag path builds messages from numpy slices of large chunks; the live node maps each
    # block through topics.block_messages. Both must give the same messages, stamps and order
    # (wheel events inside blocks exercise the switch schedule; time offset exercises stamps).
    from rbt_sim_plant.core.scenario import scenario_from_dict
    from rbt_sim_plant.core.simulator import PlantSimulator
    from rbt_sim_plant.offline.simulate_cli import write_bag
    from rbt_sim_plant.topics import SwitchState, block_messages

    sc = scenario_from_dict({"scenario": {
        "name": "events", "duration_s": 1.2345, "time_offset_ns": 1_700_000_000_123_456_789,
        "wheel": {"present_at_start": False, "events": [{"t_s": 0.2033, "present": True},
                                                        {"t_s": 0.9071, "present": False}]},
        "brake": {"start_s": 0.5, "profile": {"type": "ramp", "from_nm": 0.0, "to_nm": 900.0,
                                              "duration_s": 0.3}}}})
    p = with_plant(load_params(shipped_cell_file(), shipped_plant_file()),
                   {"sensors": {"wheel_switch": {"delay_s": 0.0125}}})
    write_bag(p, sc, tmp_path / "bag", seed=11)
    got: list[tuple[str, int, object]] = []
    with rbt_bag.open_bag(tmp_path / "bag") as bag:
        for m in bag.messages():
            got.append((m.topic.removeprefix("/rbt/"), m.log_time_ns, bag.deserialize(m.data, m.msgtype)))
    sim = PlantSimulator(p, sc, 11)
    switch = SwitchState(period_ns=round(p.sensors.wheel_switch.publish_period_s * 1e9))
    want: list[tuple[str, int, dict[str, object]]] = []
    while not sim.done:
        want.extend(block_messages(sim.advance_block(), p, sc.time_offset_ns, switch))
    assert len(got) == len(want)
    # messages with equal log times may come back from the bag in either order: compare sorted
    # by (log time, topic) (stamps are unique per topic)
    got.sort(key=lambda g: (g[1], g[0]))
    want.sort(key=lambda w: (w[1], w[0]))
    for (gt, gns, gm), (wt, wns, wf) in zip(got, want, strict=True):
        assert (gt, gns) == (wt, wns)
        for name, value in wf.items():
            if name == "header":
                hdr = gm.header  # type: ignore[attr-defined]
                assert (hdr.stamp.sec, hdr.stamp.nanosec, hdr.frame_id) == (
                    value["stamp"]["sec"], value["stamp"]["nanosec"], value["frame_id"])  # type: ignore[index]
            else:
                assert np.array_equal(np.asarray(getattr(gm, name)), np.asarray(value)), (gt, name)
    assert sum(1 for t, _, _ in got if t == "sensors/wheel_present") > 12  # events + 100 ms period
