"""The offline `estimate` tool end to end on simulator bags (rbt_bag in and out)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import sim_util
from bag_util import write_sensor_bag
from rbt_estimator.core.store import load_calibration
from rbt_estimator.offline.estimate_cli import main

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="simulator not available")


def _read(path: Path, suffix: str) -> list:
    from rbt_bag.reader import open_bag

    with open_bag(path) as bag:
        names = [n for n in bag.topics() if n.endswith(suffix)]
        return [bag.deserialize(m.data, m.msgtype) for m in bag.messages(topics=names)]


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, Path]:
    r = sim_util.run_sim("paper_session", 0)
    p = tmp_path_factory.mktemp("bags") / "session"
    write_sensor_bag(r, p)
    return r, p


def test_session_self_calibrates_and_meets_the_offline_target(session, tmp_path: Path) -> None:
    r, bag = session
    out = tmp_path / "out"
    assert main([str(bag), "--out", str(out), "--save-calibration", str(tmp_path / "cal.json")]) == 0
    cal = _read(out, "/calibration")
    assert len(cal) == 1 and cal[0].valid
    assert abs(cal[0].inertia_jc - 3.825) <= 0.003 * 3.825  # issue-4 Jc target
    est = _read(out, "/estimate")
    mu_c = np.concatenate([e.mu_corrected for e in est])
    assert len(mu_c) == len(r.t_s)
    assert all(e.inertia_jc == cal[0].inertia_jc for e in est)
    assert {len(e.mu) for e in est} == {10}  # shaped like the live node's blocks
    assert [e.first_index for e in est] == list(range(0, len(r.t_s), 10))
    mask = sim_util.braking_mask(r)
    err = (mu_c - r.friction_force_n / r.wheel_load_n)[mask]
    assert np.sqrt(np.mean(err**2)) <= 0.004 and np.max(np.abs(err)) <= 0.03
    # the input messages are all copied
    assert len(_read(out, "/sensors/load_cell")) == len(_read(bag, "/sensors/load_cell"))
    assert load_calibration(tmp_path / "cal.json").valid


def test_causal_and_calibration_file(session, tmp_path: Path) -> None:
    r, bag = session
    out1 = tmp_path / "o1"
    assert main([str(bag), "--out", str(out1), "--save-calibration", str(tmp_path / "c.json")]) == 0
    out2 = tmp_path / "o2"
    assert main([str(bag), "--out", str(out2), "--causal", "--calibration", str(tmp_path / "c.json")]) == 0
    est = _read(out2, "/estimate")
    mu_c = np.concatenate([e.mu_corrected for e in est])
    err = (mu_c - r.friction_force_n / r.wheel_load_n)[sim_util.braking_mask(r)]
    assert np.sqrt(np.mean(err**2)) <= 0.006 and np.max(np.abs(err)) <= 0.04  # causal target


def test_refuses_to_calibrate_on_a_wheel_test(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    r = sim_util.run_sim("paper_25", 0)  # the wheel is on the rollers from the start
    bag = tmp_path / "p25"
    write_sensor_bag(r, bag)
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 0
    assert "not identified" in capsys.readouterr().err
    cal = _read(tmp_path / "o", "/calibration")[0]
    assert not cal.valid and "wheel" in cal.message
    est = _read(tmp_path / "o", "/estimate")
    assert all(math.isnan(e.inertia_jc) and e.status & 1 for e in est)


def test_calibration_bag_option_and_errors(session, tmp_path: Path) -> None:
    r0 = sim_util.run_sim("paper_spinup_no_wheel", 2)
    cbag = tmp_path / "spin"
    write_sensor_bag(r0, cbag)
    _r, bag = session
    assert main([str(bag), "--out", str(tmp_path / "o"), "--calibration-bag", str(cbag)]) == 0
    assert _read(tmp_path / "o", "/calibration")[0].valid
    assert main([str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 1
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 1  # output exists: never overwritten
