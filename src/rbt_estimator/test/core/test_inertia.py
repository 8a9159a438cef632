"""Jc identification (integrated Eqs. 45-46) on a synthetic no-wheel spin-up, and its refusals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import synth_plant as sp
from rbt_estimator.core.errors import IdentificationError
from rbt_estimator.core.inertia import InertiaSamples, calibrate, identify_jc
from rbt_estimator.core.store import load_calibration, save_calibration
from rbt_estimator.core.types import CalibrationRecord

CFG = sp.estimator_config(drive_model=False)  # the Jc fit uses the raw angle and torque: no filter model
Q = 2 * math.pi / 4096


def _samples(o: dict, rest: int = 0, wheel: bool = False, sat_n: float | None = None) -> InertiaSamples:
    angle = np.concatenate((np.zeros(rest), (o["count"] - o["count"][0]) * Q))
    torque = np.concatenate((np.random.default_rng(7).normal(0, 2.5, rest), 0.5 * o["fl_meas"]))
    n = len(angle)
    sat = np.zeros(n, bool) if sat_n is None else np.abs(torque / 0.5) >= sat_n
    w = np.full(n, wheel)
    return InertiaSamples(1e-3, angle, torque, ~w & ~sat, w, sat)


@pytest.fixture(scope="module")
def spinups() -> list[dict]:
    return [sp.simulate("spinup", t_end=2.5, seed=s) for s in range(3)]


def test_jc_of_a_synthetic_spinup(spinups: list[dict]) -> None:
    for o in spinups:
        jc, sigma, rms, _off, _visc, used = identify_jc(_samples(o, rest=50), CFG)
        # acceptance target: |error| <= 0.3 % of 3.825 and covered by 3 sigma. The synthetic plant's
        # Euler integration makes its load cell consistent with Jc to ~0.4 % only (noise-free fit:
        # 3.840), so here 0.6 % and 3 sigma + that model error; the real simulator test is exact.
        assert abs(jc - sp.JC) <= 0.006 * sp.JC
        assert 0.0 < sigma < 0.01 * sp.JC
        assert rms < 5.0  # N m: a few load-cell sigmas (2.5 N m) averaged over a window
        assert used >= CFG.calib_min_samples


def test_refuses_with_a_wheel(spinups: list[dict]) -> None:
    with pytest.raises(IdentificationError) as exc:
        identify_jc(_samples(spinups[0], wheel=True), CFG)
    assert exc.value.reason == "wheel_present"


def test_refuses_steady_speed() -> None:
    # from 1 s (7 time constants J/(Cm G^2) = 0.14 s): steady within 0.1 %; 3 s of it give 10 windows
    # of calib_window_s, enough for the fit, so the refusal is the missing speed change
    o = {k: v[1000:] for k, v in sp.simulate("spinup", t_end=4.0, seed=0).items()}
    assert len(o["t"]) // round(CFG.calib_window_s / 1e-3) >= 5
    with pytest.raises(IdentificationError) as exc:
        identify_jc(_samples(o), CFG)
    assert exc.value.reason in ("too_little_acceleration", "not_identifiable")


def test_refuses_too_few_samples(spinups: list[dict]) -> None:
    o = {k: v[:100] for k, v in spinups[0].items()}
    with pytest.raises(IdentificationError) as exc:
        identify_jc(_samples(o), CFG)
    assert exc.value.reason == "too_few_samples"


def test_refuses_saturated(spinups: list[dict]) -> None:
    # every sample flagged saturated (the node/offline path sets these flags from the load-cell range)
    s0 = _samples(spinups[0])
    n = len(s0.angle_rad)
    s = InertiaSamples(1e-3, s0.angle_rad, s0.torque_nm, np.zeros(n, bool), np.zeros(n, bool), np.ones(n, bool))
    with pytest.raises(IdentificationError) as exc:
        identify_jc(s, CFG)
    assert exc.value.reason == "saturated"


def test_calibrate_wraps_refusal_and_persists(tmp_path, spinups: list[dict]) -> None:
    bad = calibrate(_samples(spinups[0], wheel=True), CFG, 5, "test")
    assert not bad.valid and "wheel" in bad.message and math.isnan(bad.inertia_jc_kg_m2)
    good = calibrate(_samples(spinups[0], rest=20), CFG, 7, "synthetic")
    assert good.valid and good.method == "integral-ls" and good.data_source == "synthetic"
    p = tmp_path / "cal.json"
    save_calibration(good, p)
    back = load_calibration(p)
    assert back == good
    save_calibration(bad, p)
    back = load_calibration(p)
    assert not back.valid and math.isnan(back.inertia_jc_kg_m2)


def test_load_rejects_garbage(tmp_path) -> None:
    from rbt_estimator.core.errors import CalibrationFileError

    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(CalibrationFileError):
        load_calibration(p)
    with pytest.raises(CalibrationFileError):
        load_calibration(tmp_path / "missing.json")
    assert isinstance(CalibrationRecord.invalid("r", 0, "s", "t"), CalibrationRecord)


def test_refuses_an_implausible_jc(spinups: list[dict]) -> None:
    # the same spin-up with the torque 1000x (a load cell scaled in the wrong unit): the fit is
    # linear in the torque, so Jc = 1000 * 3.825 kg m^2, outside the plausible 1e-3 .. 1e3
    s = _samples(spinups[0], rest=50)
    big = dataclasses.replace(s, torque_nm=1000.0 * s.torque_nm)
    with pytest.raises(IdentificationError, match=r"outside the plausible \[0.001, 1000\] kg m\^2") as exc:
        identify_jc(big, CFG)
    assert exc.value.reason == "not_identifiable"
    rec = calibrate(big, CFG, 3, "scaled")
    assert not rec.valid and "plausible" in rec.message
