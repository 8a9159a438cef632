"""What the estimator learns of the cell from data (core/calibration.py, core/drive.py), against the
simulator's plant model, which the estimator never sees: the load-cell noise and the drive's
free-acceleration line from a no-wheel spin-up, the drive inertia from braking data; and the
calibration record (format version 2) through the store.

The paper's drive (docs/model.md, Table 1): motor T = Tm - Cm w_m (Eq. 1), Tm = 35.7 N m,
Cm = 0.1137 N m s/rad, Jm = 0.01 kg m^2, G = 24.67, Jc = 3.825 kg m^2. Seen at the roller, with no
wheel: alpha_free(omega) = (G Tm - Cm G^2 omega) / (Jm G^2 + Jc), i.e. a0 = 88.86 rad/s^2,
a1 = 6.982 1/s, no-load speed Tm / (Cm G) = 12.727 rad/s, drive slope b = Cm G^2 = 69.20 N m s/rad.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import sim_util
from rbt_estimator.core.calibration import calibrate_run, identify_drive, with_calibration
from rbt_estimator.core.errors import CalibrationFileError, IdentificationError
from rbt_estimator.core.estimator import run_batch
from rbt_estimator.core.store import FORMAT_VERSION, load_calibration, save_calibration
from rbt_estimator.core.types import CalibrationRecord

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="rbt_sim_plant simulator not available")

G, TM, CM, JM, JC = 24.67, 35.7, 0.1137, 0.01, 3.825
JD_TRUE = JM * G**2  # 6.086 kg m^2
A1_TRUE = CM * G**2 / (JD_TRUE + JC)
A0_TRUE = G * TM / (JD_TRUE + JC)
OMEGA_INF = TM / (CM * G)
B_TRUE = CM * G**2


def _calibrate(seed: int, coarse: bool = False) -> CalibrationRecord:
    cfg = sim_util.cell_config(coarse)
    r = sim_util.run_sim("paper_spinup_no_wheel", seed, coarse)
    return calibrate_run(run_batch(cfg, sim_util.blocks_of(r)), cfg, 0, f"spin-up seed {seed}")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_spinup_identifies_the_load_cell_noise_and_the_drive_line(seed: int) -> None:
    rec = _calibrate(seed)
    assert rec.valid, rec.message
    # load-cell noise (plant: 5 N): sigma = 1.4826 MAD(diff F)/sqrt(2) over ~3000 samples has a
    # relative standard error of ~1.4 %; the median of the 0.1 N ADC steps moves it in steps of
    # 1.4826 * 0.1 / sqrt(2) = 0.105 N. Bound: 3 * 0.07 + 0.105 = 0.32 N -> 0.35 N (measured
    # 4.93 .. 5.24 N over seeds 0..5)
    assert abs(rec.load_cell_sigma_n - 5.0) <= 0.35, rec.load_cell_sigma_n
    # the free-acceleration line: a1 within 3 of its own sigmas and 2 % (measured within 0.5 %,
    # sigma 0.55 %), a0 = a1 * omega_inf likewise; the no-load speed is the median of the encoder
    # speed at the steady speed: 0.01 rad/s (measured 1e-4)
    assert abs(rec.drive_free_accel_slope_1_s - A1_TRUE) <= min(3 * rec.drive_free_accel_slope_stddev_1_s,
                                                               0.02 * A1_TRUE), rec.message
    assert rec.drive_free_accel_rad_s2 == pytest.approx(A0_TRUE, rel=0.02)
    assert rec.drive_no_load_speed_rad_s == pytest.approx(OMEGA_INF, abs=0.01)
    assert 0.0 < rec.drive_line_min_speed_rad_s < rec.drive_no_load_speed_rad_s
    # J_d is not identifiable without a wheel (core/drive.py): not identified, the kinematic filter
    assert math.isnan(rec.drive_inertia_kg_m2) and math.isnan(rec.drive_torque_slope_nm_s_rad)
    cfg = with_calibration(sim_util.cell_config(), rec)
    assert not cfg.use_drive_model and cfg.load_cell_sigma_n == rec.load_cell_sigma_n


@pytest.mark.parametrize(("seed", "coarse"), [(0, False), (1, False), (2, False), (0, True), (1, True)])
def test_drive_inertia_from_braking_data(seed: int, coarse: bool) -> None:
    """J_d from the braking data of a paper_25 test (another seed than the spin-up) within 5 % of
    Jm G^2. 5 %: the hold-out grid (test/holdout.py, benchmarks/bench_holdout.py: paper motor, both
    testers, fine and coarse sensors, +-20 N drift, 20 us jitter, seeds 0..5 = 48 runs) measures
    -2.6 .. +0.8 % fine and -4.2 .. +1.3 % coarse; here (no jitter) -0.8 .. +0.5 % fine, -3.8 .. +1.9 %
    coarse. The error is also covered by 3 of its reported sigmas (measured <= 1.9)."""
    rec = identify_drive(_calibrate(seed, coarse), sim_util.cell_config(coarse),
                         sim_util.blocks_of(sim_util.run_sim("paper_25", seed + 10, coarse)), "paper_25")
    err = rec.drive_inertia_kg_m2 - JD_TRUE
    assert abs(err) <= 0.05 * JD_TRUE, rec.drive_inertia_kg_m2
    assert abs(err) <= 3 * rec.drive_inertia_stddev_kg_m2, (rec.drive_inertia_kg_m2, rec.drive_inertia_stddev_kg_m2)
    assert rec.drive_inertia_source.startswith("paper_25 (")
    # b = (J_d + Jc) a1 is what the data fix best (the errors of J_d and a1 compensate): Cm G^2
    # within 0.5 % (measured 0.12 %)
    assert rec.drive_torque_slope_nm_s_rad == pytest.approx(B_TRUE, rel=0.005)
    cfg = with_calibration(sim_util.cell_config(coarse), rec)
    assert cfg.use_drive_model and cfg.drive_inertia_kg_m2 == rec.drive_inertia_kg_m2
    assert cfg.drive_damping_nm_s_rad == rec.drive_torque_slope_nm_s_rad


def test_drive_inertia_leaves_out_the_braking_with_the_motor_off() -> None:
    """A test whose motor switches off under the brake (0.6 s into the braking of paper_25): the
    samples after the switch-off, with no drive torque, do not obey T_drive = (J_d + Jc) alpha_free
    and are left out by the motor commands among the blocks. Measured -0.1 % (with the motor-off
    samples in the fit: -13 %, outside its 2 % sigma)."""
    import dataclasses as dc

    from rbt_estimator.core.types import MotorEvent
    from rbt_sim_plant.core.scenario import MotorEvent as PlantMotorEvent
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    scn = dc.replace(load_scenario("paper_25"), motor_events=(PlantMotorEvent(2.6, False),))
    r = simulate(sim_util.plant_params(), scn, 10)
    on = np.asarray(r.motor_enabled, dtype=bool)
    commands = [MotorEvent(round(float(r.t_s[k]) * 1e9), bool(on[k]))
                for k in [0, *(np.flatnonzero(on[1:] != on[:-1]) + 1).tolist()]]
    assert [c.enabled for c in commands] == [True, False]
    rec = identify_drive(_calibrate(0), sim_util.cell_config(), [*commands, *sim_util.blocks_of(r)], "paper_25 off")
    assert abs(rec.drive_inertia_kg_m2 - JD_TRUE) <= 0.05 * JD_TRUE, rec.drive_inertia_kg_m2
    assert abs(rec.drive_inertia_kg_m2 - JD_TRUE) <= 3 * rec.drive_inertia_stddev_kg_m2


def test_drive_inertia_needs_braking_data() -> None:
    cfg = sim_util.cell_config()
    rec = _calibrate(0)
    spin = sim_util.blocks_of(sim_util.run_sim("paper_spinup_no_wheel", 0))
    with pytest.raises(IdentificationError) as exc:  # no wheel: nothing loads the rollers but the drive
        identify_drive(rec, cfg, spin, "no-wheel run")
    assert exc.value.reason == "too_few_samples" and "braking samples" in str(exc.value)
    no_line = dataclasses.replace(rec, drive_free_accel_slope_1_s=math.nan)
    with pytest.raises(IdentificationError) as exc:
        identify_drive(no_line, cfg, spin, "x")
    assert exc.value.reason == "not_identifiable"
    with pytest.raises(IdentificationError):
        identify_drive(CalibrationRecord.invalid("wheel_present", 0, "x", cfg.digest()), cfg, spin, "x")


def test_calibration_on_a_wheel_test_is_refused() -> None:
    cfg = sim_util.cell_config()
    r = sim_util.run_sim("paper_25", 0)  # the wheel is on the rollers from the start
    rec = calibrate_run(run_batch(cfg, sim_util.blocks_of(r)), cfg, 0, "paper_25")
    assert not rec.valid and "wheel" in rec.message and math.isnan(rec.inertia_jc_kg_m2)


def test_record_round_trips_through_the_store(tmp_path: Path) -> None:
    """Format version 2: every field, NaN (not identified) as null, back to the same record."""
    full = identify_drive(_calibrate(0), sim_util.cell_config(),
                          sim_util.blocks_of(sim_util.run_sim("paper_25", 10)), "paper_25")
    assert all(math.isfinite(getattr(full, f.name)) for f in dataclasses.fields(full)
               if isinstance(getattr(full, f.name), float))
    p = tmp_path / "cal.json"
    save_calibration(full, p)
    assert load_calibration(p) == full
    data = json.loads(p.read_text())
    assert data["format_version"] == FORMAT_VERSION == 2
    assert data["drive_inertia_kg_m2"] == full.drive_inertia_kg_m2  # floats exact (JSON repr)
    partial = _calibrate(1)  # drive inertia not identified: NaN fields
    save_calibration(partial, p)
    assert json.loads(p.read_text())["drive_inertia_kg_m2"] is None
    back = load_calibration(p)
    assert math.isnan(back.drive_inertia_kg_m2) and math.isnan(back.drive_inertia_stddev_kg_m2)
    assert dataclasses.replace(back, drive_inertia_kg_m2=0.0, drive_inertia_stddev_kg_m2=0.0) == \
        dataclasses.replace(partial, drive_inertia_kg_m2=0.0, drive_inertia_stddev_kg_m2=0.0)


def test_store_refuses_other_versions_and_incomplete_records(tmp_path: Path) -> None:
    p = tmp_path / "cal.json"
    save_calibration(_calibrate(0), p)
    data = json.loads(p.read_text())
    old = {k: v for k, v in data.items() if not k.startswith(("drive_", "load_cell_sigma"))}
    p.write_text(json.dumps({**old, "format_version": 1}))  # a record written before the drive fields
    with pytest.raises(CalibrationFileError, match="format version 2"):
        load_calibration(p)
    del data["drive_free_accel_slope_1_s"]
    p.write_text(json.dumps(data))
    with pytest.raises(CalibrationFileError, match="'drive_free_accel_slope_1_s' missing"):
        load_calibration(p)
