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
    assert abs(cal[0].inertia_jc - 3.825) <= 0.003 * 3.825  # Jc acceptance target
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


def test_motor_commands_of_the_bag_are_used(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """paper_25 with the motor switched off at 3.6 s under the brake (the end of a session test):
    with the bag's motor/command the zero-phase mu_corrected in the 200 ms before the switch meets
    the offline target; the same bag without the topic says that no motor events were used."""
    import dataclasses

    from rbt_sim_plant.core.params import params_from_dict
    from rbt_sim_plant.core.scenario import MotorEvent as PlantMotorEvent
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    scn = dataclasses.replace(load_scenario("paper_25"), motor_events=(PlantMotorEvent(3.6, False),))
    r = simulate(params_from_dict(sim_util.param_tree()), scn, 0)
    k = int(np.flatnonzero(~r.motor_enabled)[0])
    mu_true = r.friction_force_n / r.wheel_load_n
    from rbt_estimator.core.store import save_calibration
    from rbt_estimator.core.types import CalibrationRecord

    cal = tmp_path / "true_jc.json"  # the true Jc: this bag has no no-wheel data to identify it on
    save_calibration(CalibrationRecord(float(r.inertia_jc_kg_m2), 0.0, 1, 0.0, "truth", True, "sim truth", 0,
                                       "test", sim_util.estimator_config().digest()), cal)
    errs = {}
    for with_cmd in (True, False):
        bag, out = tmp_path / f"in{with_cmd}", tmp_path / f"out{with_cmd}"
        write_sensor_bag(r, bag, motor_commands=with_cmd)
        assert main([str(bag), "--out", str(out), "--calibration", str(cal)]) == 0
        printed = capsys.readouterr()
        assert ("no motor events" in printed.err + printed.out) is not with_cmd
        if with_cmd:
            assert "2 motor commands" in printed.out  # the initial state (on) and the switch off
        mu_c = np.concatenate([e.mu_corrected for e in _read(out, "/estimate")])
        errs[with_cmd] = np.abs(mu_c - mu_true)[k - 200:k]
    # offline max target 0.03 (measured 0.006 with the commands, 0.17 without: the smeared step)
    assert errs[True].max() <= 0.03, errs[True].max()
    assert errs[False].max() > 0.1, errs[False].max()
