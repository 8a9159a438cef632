"""simulate's time base: the wall clock at start unless --time-offset-ns or the scenario fixes it."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml
from rbt_sim_plant.offline.simulate_cli import main

rbt_bag = pytest.importorskip("rbt_bag.reader")


def _first_stamps(path: Path) -> tuple[int, int, str]:
    """(log time of the first message, its header stamp [ns], rbt.time_offset_ns) of a bag."""
    with rbt_bag.open_bag(path) as bag:
        m = next(iter(bag.messages(["/rbt/sensors/load_cell"])))
        msg = bag.deserialize(m.data, m.msgtype)
        return m.log_time_ns, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, \
            bag.custom_data["rbt.time_offset_ns"]


def _short_scenario(tmp_path: Path, **extra: object) -> Path:
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump({"scenario": {"name": "short", "duration_s": 0.05, **extra}}), encoding="utf-8")
    return path


def test_default_time_base_is_the_wall_clock_at_start(tmp_path: Path) -> None:
    before = time.time_ns()
    assert main(["--scenario", str(_short_scenario(tmp_path)), "--out", str(tmp_path / "bag")]) == 0
    after = time.time_ns()
    log_ns, stamp_ns, offset = _first_stamps(tmp_path / "bag")
    # the first block is the scenario start (t = 0): its stamp is the offset, taken during the run
    assert before <= int(offset) <= after
    assert log_ns == stamp_ns == int(offset)


def test_explicit_and_scenario_time_offsets_win(tmp_path: Path) -> None:
    assert main(["--scenario", str(_short_scenario(tmp_path)), "--out", str(tmp_path / "zero"),
                 "--time-offset-ns", "0"]) == 0
    assert _first_stamps(tmp_path / "zero") == (0, 0, "0")  # the old 1970 time base, on request
    fixed = 1_750_000_000_000_000_007
    sc = _short_scenario(tmp_path, time_offset_ns=fixed)
    assert main(["--scenario", str(sc), "--out", str(tmp_path / "sc")]) == 0
    assert _first_stamps(tmp_path / "sc") == (fixed, fixed, str(fixed))
