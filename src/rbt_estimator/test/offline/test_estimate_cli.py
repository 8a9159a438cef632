"""The offline `estimate` tool end to end on simulator bags (rbt_bag in and out).

The bags record the cell configuration as `simulate --out` does (custom metadata rbt.cell_yaml,
plus the plant model rbt.plant_yaml, which the estimator must not read) unless a test says
otherwise; the estimator identifies everything else from the data.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sim_util
import yaml
from bag_util import write_sensor_bag
from rbt_estimator.core.store import load_calibration, save_calibration
from rbt_estimator.core.types import STATUS_TRANSIENT
from rbt_estimator.offline.estimate_cli import main

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="simulator not available")

JD_TRUE = 0.01 * 24.67**2  # Jm G^2 of the paper's plant (docs/model.md), for scale only


def _read(path: Path, suffix: str) -> list:
    from rbt_bag.reader import open_bag

    with open_bag(path) as bag:
        names = [n for n in bag.topics() if n.endswith(suffix)]
        return [bag.deserialize(m.data, m.msgtype) for m in bag.messages(topics=names)]


def _cat(msgs: list, name: str) -> np.ndarray:
    return np.concatenate([np.asarray(getattr(m, name)) for m in msgs])


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    r = sim_util.run_sim("paper_session", 0)
    p = tmp_path_factory.mktemp("bags") / "session"
    write_sensor_bag(r, p, custom_metadata=sim_util.records())
    return r, p


def test_session_self_calibrates_and_meets_the_offline_target(session, tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    r, bag = session
    out = tmp_path / "out"
    assert main([str(bag), "--out", str(out), "--save-calibration", str(tmp_path / "cal.json")]) == 0
    err = capsys.readouterr().err
    assert f"cell configuration from {bag} (rbt.cell_yaml)" in err
    cal = _read(out, "/calibration")
    assert len(cal) == 1 and cal[0].valid
    assert abs(cal[0].inertia_jc - 3.825) <= 0.003 * 3.825  # Jc acceptance target
    # the drive from the session's own data: the free-acceleration line of the no-wheel spin-up, the
    # inertia of its braking (within 5 % of Jm G^2: the hold-out grid's bound, core/test_calibration.py)
    assert math.isfinite(cal[0].drive_acceleration_slope) and cal[0].drive_inertia_source
    assert abs(cal[0].drive_inertia - JD_TRUE) <= 0.05 * JD_TRUE, cal[0].drive_inertia
    assert "drive J_d = " in err
    est = _read(out, "/estimate")
    mu_c = _cat(est, "mu_corrected")
    assert len(mu_c) == len(r.t_s)
    assert all(e.inertia_jc == cal[0].inertia_jc for e in est)
    assert {len(e.mu) for e in est} == {10}  # shaped like the live node's blocks
    assert [e.first_index for e in est] == list(range(0, len(r.t_s), 10))
    mask = sim_util.braking_mask(r)
    e = (mu_c - r.friction_force_n / r.wheel_load_n)[mask]
    assert np.sqrt(np.mean(e**2)) <= 0.004 and np.max(np.abs(e)) <= 0.03
    # the input messages are all copied, and so is the bag's custom metadata
    assert len(_read(out, "/sensors/load_cell")) == len(_read(bag, "/sensors/load_cell"))
    from rbt_bag.reader import open_bag

    with open_bag(out) as b_out, open_bag(bag) as b_in:
        assert b_out.custom_data["rbt.cell_yaml"] == b_in.custom_data["rbt.cell_yaml"]
    saved = load_calibration(tmp_path / "cal.json")
    assert saved.valid and saved.drive_inertia_kg_m2 == cal[0].drive_inertia


def test_causal_and_calibration_file(session, tmp_path: Path) -> None:
    r, bag = session
    out1 = tmp_path / "o1"
    assert main([str(bag), "--out", str(out1), "--save-calibration", str(tmp_path / "c.json")]) == 0
    out2 = tmp_path / "o2"
    assert main([str(bag), "--out", str(out2), "--causal", "--calibration", str(tmp_path / "c.json")]) == 0
    est = _read(out2, "/estimate")
    mu_c = _cat(est, "mu_corrected")
    err = (mu_c - r.friction_force_n / r.wheel_load_n)[sim_util.braking_mask(r)]
    assert np.sqrt(np.mean(err**2)) <= 0.006 and np.max(np.abs(err)) <= 0.04  # causal target


def test_refuses_to_calibrate_on_a_wheel_test(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    r = sim_util.run_sim("paper_25", 0)  # the wheel is on the rollers from the start
    bag = tmp_path / "p25"
    write_sensor_bag(r, bag, custom_metadata=sim_util.records())
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 0
    assert "not identified" in capsys.readouterr().err
    cal = _read(tmp_path / "o", "/calibration")[0]
    assert not cal.valid and "wheel" in cal.message
    est = _read(tmp_path / "o", "/estimate")
    assert all(math.isnan(e.inertia_jc) and e.status & 1 for e in est)


def test_calibration_bag_option_and_errors(session, tmp_path: Path) -> None:
    r0 = sim_util.run_sim("paper_spinup_no_wheel", 2)
    cbag = tmp_path / "spin"
    write_sensor_bag(r0, cbag, custom_metadata=sim_util.records())
    _r, bag = session
    assert main([str(bag), "--out", str(tmp_path / "o"), "--calibration-bag", str(cbag)]) == 0
    assert _read(tmp_path / "o", "/calibration")[0].valid
    assert main([str(tmp_path / "missing"), "--out", str(tmp_path / "x"), "--cell", str(sim_util.CELL_FILE)]) == 1
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 1  # output exists: never overwritten


def test_without_a_cell_configuration_the_tool_refuses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A bag that records no cell configuration and no --cell: exit 1 naming rbt.cell_yaml (the
    paper's tester is never assumed); with --cell the same bag is estimated."""
    r = sim_util.run_sim("paper_spinup_no_wheel", 0)
    bag = tmp_path / "bare"
    write_sensor_bag(r, bag)  # no custom metadata
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "records no cell configuration (rbt.cell_yaml)" in err and "--cell" in err
    assert not (tmp_path / "o").exists()
    assert main([str(bag), "--out", str(tmp_path / "o"), "--cell", str(sim_util.CELL_FILE)]) == 0
    # an incomplete cell file is refused naming the missing key
    doc = yaml.safe_load(sim_util.CELL_FILE.read_text(encoding="utf-8"))
    del doc["/**"]["ros__parameters"]["cell"]["lever_arm_m"]
    bad = tmp_path / "bad_cell.yaml"
    bad.write_text(yaml.safe_dump(doc), encoding="utf-8")
    assert main([str(bag), "--out", str(tmp_path / "o2"), "--cell", str(bad)]) == 1
    assert "cell.lever_arm_m" in capsys.readouterr().err


WRONG_PLANT = {"tester": {"roller_inertia_kg_m2": 9.0, "ring_gear_inertia_kg_m2": 2.0},
               "motor": {"model": "kloss", "inertia_kg_m2": 0.3},
               "sensors": {"load_cell": {"noise_sigma_n": 50.0, "bias_n": 100.0}},
               "vehicle": {"wheel_load_n": 9000.0}}


def test_plant_model_values_do_not_change_the_output(session, tmp_path: Path) -> None:
    """`estimate --cell` with a parameter file that also holds a plant section of wrong values
    (inertias, motor, load-cell noise and bias, the true wheel load) gives the same bag as with the
    cell section alone and as with the bag's own rbt.cell_yaml: the estimator reads the cell only."""
    _r, bag = session
    cell_doc = yaml.safe_load(sim_util.CELL_FILE.read_text(encoding="utf-8"))
    plain = tmp_path / "cell.yaml"
    plain.write_text(yaml.safe_dump(cell_doc), encoding="utf-8")
    wrong = tmp_path / "cell_and_wrong_plant.yaml"
    cell_doc["/**"]["ros__parameters"]["plant"] = WRONG_PLANT
    wrong.write_text(yaml.safe_dump(cell_doc), encoding="utf-8")
    outs = {}
    for name, args in (("plain", ["--cell", str(plain)]), ("wrong", ["--cell", str(wrong)]), ("bag", [])):
        out = tmp_path / name
        assert main([str(bag), "--out", str(out), *args]) == 0
        outs[name] = (_read(out, "/estimate"), _read(out, "/calibration")[0])
    ref_est, ref_cal = outs["plain"]
    assert ref_cal.valid and math.isfinite(ref_cal.drive_inertia)
    for name in ("wrong", "bag"):
        est, cal = outs[name]
        assert len(est) == len(ref_est)
        for field in ("mu", "mu_corrected", "slip", "roller_angular_acceleration", "sample_status"):
            np.testing.assert_array_equal(_cat(est, field), _cat(ref_est, field), err_msg=f"{name}: {field}")
        for field in ("inertia_jc", "inertia_jc_stddev", "load_cell_noise", "drive_acceleration_slope",
                      "drive_inertia", "tester_configuration"):
            assert getattr(cal, field) == getattr(ref_cal, field), (name, field)


def _motor_off_run(seed: int = 0) -> Any:
    """paper_25 with the motor switched off at 3.6 s under the brake (the end of a session test)."""
    import dataclasses

    from rbt_sim_plant.core.scenario import MotorEvent as PlantMotorEvent
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    scn = dataclasses.replace(load_scenario("paper_25"), motor_events=(PlantMotorEvent(3.6, False),))
    return simulate(sim_util.plant_params(), scn, seed)


@pytest.fixture(scope="module")
def calibration_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A calibration record identified on other runs (the motor-off bags hold no no-wheel data)."""
    p = tmp_path_factory.mktemp("cal") / "cal.json"
    save_calibration(sim_util.calibration(), p)
    return p


def test_motor_commands_of_the_bag_are_used(tmp_path: Path, calibration_file: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """With the bag's motor/command the zero-phase mu_corrected in the 200 ms before the switch meets
    the offline target; the same bag without the topic says that no motor events were used."""
    r = _motor_off_run()
    k = int(np.flatnonzero(~r.motor_enabled)[0])
    mu_true = r.friction_force_n / r.wheel_load_n
    errs = {}
    for with_cmd in (True, False):
        bag, out = tmp_path / f"in{with_cmd}", tmp_path / f"out{with_cmd}"
        write_sensor_bag(r, bag, motor_commands=with_cmd, custom_metadata=sim_util.records())
        assert main([str(bag), "--out", str(out), "--calibration", str(calibration_file)]) == 0
        printed = capsys.readouterr()
        assert ("no motor events" in printed.err + printed.out) is not with_cmd
        if with_cmd:
            assert "2 motor commands" in printed.out  # the initial state (on) and the switch off
        mu_c = _cat(_read(out, "/estimate"), "mu_corrected")
        errs[with_cmd] = np.abs(mu_c - mu_true)[k - 200:k]
    # offline max target 0.03 (measured 0.005 with the commands; without them the estimator detects
    # the switch as an unannounced event: 0.008, before the detector 0.14, the smeared step)
    assert errs[True].max() <= 0.03, errs[True].max()
    assert errs[False].max() <= 0.03, errs[False].max()


@pytest.fixture(scope="module")
def unannounced_switch_off(tmp_path_factory: pytest.TempPathFactory, calibration_file: Path) -> dict[str, Any]:
    """The motor-off run of a bag without motor/command, estimated causal and zero-phase."""
    r = _motor_off_run()
    d = tmp_path_factory.mktemp("unannounced")
    write_sensor_bag(r, d / "in", custom_metadata=sim_util.records())
    out: dict[str, Any] = {"r": r, "k": int(np.flatnonzero(~r.motor_enabled)[0])}
    for mode, extra in (("causal", ["--causal"]), ("zero_phase", [])):
        assert main([str(d / "in"), "--out", str(d / mode), "--calibration", str(calibration_file), *extra]) == 0
        est = _read(d / mode, "/estimate")
        out[mode] = (_cat(est, "mu_corrected"), (_cat(est, "sample_status") & STATUS_TRANSIENT) != 0)
    return out


@pytest.mark.parametrize("mode", ["causal", "zero_phase"])
def test_transient_flags_a_motor_switch_off_nobody_announced(unannounced_switch_off: dict[str, Any],
                                                             mode: str) -> None:
    """No motor/command in the bag, the motor switches off under the brake at 3.6 s: the filter's
    drive model is wrong from there on. The samples right after the switch are flagged TRANSIENT
    (the load-cell torque steps by ~30 of its sigmas), the 200 ms before the switch are not (the
    causal filter cannot know of it; the zero-phase hold before a flagged sample is 10 ms)."""
    s = unannounced_switch_off
    k = s["k"]
    _mu, flagged = s[mode]
    assert np.all(flagged[k:k + 10]), np.flatnonzero(flagged[k - 20:k + 40]) - 20
    assert not np.any(flagged[k - 200:k - 10])


@pytest.mark.parametrize("mode", [
    pytest.param("causal", marks=pytest.mark.xfail(strict=True, reason=(
        "the unannounced switch is detected (an event of its own: the filter re-converges within ~15 ms, "
        "and the switch is no longer smeared offline), but the causal filter keeps the drive-on model "
        "after it (it cannot tell a switch-off from a load step): 0.065 unflagged at +29 ms; with the "
        "motor/command event the drive-off model takes over and the same run stays within 0.025"))),
    "zero_phase"])
def test_unflagged_samples_after_an_unannounced_switch_off_are_right(unannounced_switch_off: dict[str, Any],
                                                                      mode: str) -> None:
    """core/tare.py: 'the output there is either right or flagged'. Right = within 0.04 of the
    truth (the causal max target) on every unflagged sample while the roller turns."""
    s = unannounced_switch_off
    r = s["r"]
    mu, flagged = s[mode]
    ok = ~flagged & np.isfinite(mu) & (r.roller_omega_rad_s > 0.1)
    ok[:300] = False  # the run-up from rest (motor on at t = 0, the filter's warm-up)
    err = np.abs(mu - r.friction_force_n / r.wheel_load_n)[ok]
    assert err.max() <= 0.04, err.max()


@pytest.fixture(scope="module")
def spin_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("spin") / "spin"
    write_sensor_bag(sim_util.run_sim("paper_spinup_no_wheel", 1), p, custom_metadata=sim_util.records())
    return p


def test_outputs_are_refused_unless_force(spin_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, cal = tmp_path / "o", tmp_path / "cal.json"
    assert main([str(spin_bag), "--out", str(out), "--save-calibration", str(cal)]) == 0
    first = cal.read_text(encoding="utf-8")
    capsys.readouterr()
    # --save-calibration onto an existing record overwrote it before; now refused before any work,
    # and the new --out is not written either
    assert main([str(spin_bag), "--out", str(tmp_path / "o2"), "--save-calibration", str(cal)]) == 1
    err = capsys.readouterr().err
    assert "--save-calibration" in err and "already exists" in err and err.count("\n") == 1
    assert not (tmp_path / "o2").exists() and cal.read_text(encoding="utf-8") == first
    assert main([str(spin_bag), "--out", str(out)]) == 1
    assert "--out" in capsys.readouterr().err
    (out / "stale.mcap").write_bytes(b"")  # a leftover of an earlier run inside the old bag
    cal.write_text(first.replace('"valid": true', '"valid": true, "stale": 1'), encoding="utf-8")
    assert main([str(spin_bag), "--out", str(out), "--save-calibration", str(cal), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metadata.yaml", "o_0.mcap"]
    assert load_calibration(cal).valid  # the fresh record (the stale key would be refused)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.json", "o"]  # no staging left
    # never onto the input, even with --force
    assert main([str(spin_bag), "--out", str(spin_bag), "--force"]) == 1
    assert "would overwrite the input" in capsys.readouterr().err


@pytest.mark.parametrize(("value", "message"), [
    (1e9, "implausible Jc"), (-1.0, "implausible Jc"), (True, "must be a number"), ("3.8", "must be a number")])
def test_a_bad_calibration_record_is_refused(spin_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            value: object, message: str) -> None:
    import json

    p = tmp_path / "cal.json"
    save_calibration(sim_util.calibration(), p)
    data = json.loads(p.read_text(encoding="utf-8"))
    data["inertia_jc_kg_m2"] = value  # 1e9 used to reach the filter (an error about the drive damping)
    p.write_text(json.dumps(data), encoding="utf-8")
    assert main([str(spin_bag), "--out", str(tmp_path / "o"), "--calibration", str(p)]) == 1
    err = capsys.readouterr().err
    assert message in err and "inertia_jc_kg_m2" in err and not (tmp_path / "o").exists()
