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


def _cell_with(tmp_path: Path, old: str, new: str) -> Path:
    text = shipped_cell_file().read_text(encoding="utf-8")
    assert old in text
    p = tmp_path / "cell.yaml"
    p.write_text(text.replace(old, new), encoding="utf-8")
    return p


@pytest.mark.parametrize(("old", "new", "message"), [
    # each a way a bad cell file used to be read as something else (the paper's value, 1 N, ignored)
    ("      wheel_load_n: 4675.0", "", "missing cell.wheel_load_n"),
    ("wheel_load_n: 4675.0", "wheel_load_n: true", "cell.wheel_load_n = True: must be a finite number"),
    ("wheel_load_n: 4675.0", "wheel_load_n: '4675'", "cell.wheel_load_n = '4675'"),
    ("      wheel_load_n: 4675.0", "      wheel_load_n: 4675.0\n      wheel_lod_n: 1.0",
     "cell.wheel_lod_n: unknown key"),
    ("      wheel_load_n: 4675.0", "      wheel_load_n: [4675.0", "is not valid YAML: line"),
])
def test_bad_cell_files_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str,
                                               new: str, message: str) -> None:
    cell = _cell_with(tmp_path, old, new)
    assert main(["--cell", str(cell), "--scenario", "paper_100", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_scenario_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import random

    junk = tmp_path / "junk.yaml"
    junk.write_bytes(random.Random(2).randbytes(2000))  # was UnicodeDecodeError, exit 1
    assert main(["--scenario", str(junk), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "is not UTF-8 text" in err and err.count("\n") == 1
    long = tmp_path / "long.yaml"
    long.write_text("scenario: {duration_s: 1000000000}\n", encoding="utf-8")  # ran until the disk was full
    assert main(["--scenario", str(long), "--out", str(tmp_path / "o")]) == 2
    assert "allowed [0, 3600] s" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_existing_out_is_refused_unless_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bag"
    fixed = ["--time-offset-ns", "0"]
    assert main(["--scenario", "paper_spinup_no_wheel", "--out", str(out), *fixed]) == 0
    capsys.readouterr()
    before = (out / "bag_0.mcap").read_bytes()
    assert main(["--scenario", "paper_100", "--out", str(out), *fixed]) == 1
    err = capsys.readouterr().err
    assert "already exists" in err and "--force" in err and err.count("\n") == 1
    assert (out / "bag_0.mcap").read_bytes() == before  # untouched
    (out / "bag_1.mcap").write_bytes(b"a split of a previous, longer run")
    assert main(["--scenario", "paper_100", "--out", str(out), "--force", *fixed]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["bag_0.mcap", "metadata.yaml"]  # nothing stale
    assert set(_decoded(out)) >= {"/rbt/sensors/load_cell"}
    assert len(_decoded(out)["/rbt/sensors/load_cell"]) == 400  # paper_100: 4 s, no longer the 3 s spin-up
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]  # no staging directory left
    other = tmp_path / "notes"
    other.mkdir()
    (other / "important.txt").write_text("keep", encoding="utf-8")
    assert main(["--scenario", "paper_100", "--out", str(other), "--force", *fixed]) == 1
    assert "is not a bag directory" in capsys.readouterr().err
    assert (other / "important.txt").read_text(encoding="utf-8") == "keep"
