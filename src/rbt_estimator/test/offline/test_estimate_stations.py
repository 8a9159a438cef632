"""estimate on a bag with two stations (an axle: /rbt/left, /rbt/right): each station estimated on
its own topics, with its own recorded cell configuration and its own Jc, both written into the copy."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rbt_estimator.offline.estimate_cli import main

rbt_bag = pytest.importorskip("rbt_bag.reader")

W_RIGHT = 4200.0  # the right wheel's load (its cell record), the left's is the paper's 4675 N
AXLE = {"scenario": {
    "name": "axle_estimate", "duration_s": 6.0,
    "motor": {"enabled_at_start": True, "events": [{"t_s": 3.0, "enabled": False}, {"t_s": 3.2, "enabled": True}]},
    "wheel": {"present_at_start": False, "events": [{"t_s": 3.2, "present": True}]},
    "brake": {"start_s": 4.5, "profile": {"type": "ramp", "from_nm": 0.0, "to_nm": 900.0, "duration_s": 1.0}},
    "axle": {"left": {}, "right": {"brake_gain": 0.6, "plant": {"vehicle": {"wheel_load_n": W_RIGHT}},
                                   "cell": {"wheel_load_n": W_RIGHT}}}}}


@pytest.fixture(scope="module")
def axle_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rbt_sim_plant.core.axle import axle_from_dict, side_params
    from rbt_sim_plant.core.params import load_params, shipped_cell_file, shipped_plant_file
    from rbt_sim_plant.offline.simulate_cli import write_axle_bag

    ax = axle_from_dict(AXLE)
    assert ax is not None
    base = load_params(shipped_cell_file(), shipped_plant_file())
    out = tmp_path_factory.mktemp("est") / "axle"
    write_axle_bag({s: side_params(base, ax.side(s)) for s in ("left", "right")}, ax, out, seed=4)
    return out


def _read(bag: Path) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    with rbt_bag.open_bag(bag) as b:
        for m in b.messages():
            ns, _, rel = m.topic.rpartition("/rbt/")[2].partition("/")
            d = out.setdefault(ns, {"bf": [], "bfc": [], "mu": [], "truth": [], "cal": None})
            msg = b.deserialize(m.data, m.msgtype)
            if rel == "estimate":
                d["bf"].extend(msg.brake_force)
                d["bfc"].extend(msg.brake_force_corrected)
                d["mu"].extend(msg.mu)
            elif rel == "sim/truth":
                d["truth"].extend(msg.friction_force)
            elif rel == "calibration":
                d["cal"] = msg
    return out


def test_each_station_is_estimated_on_its_own(axle_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                              ) -> None:
    out = tmp_path / "est"
    assert main([str(axle_bag), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "/rbt/left:" in cap.out and "/rbt/right:" in cap.out and "2 stations" in cap.out
    assert "rbt.cell_yaml[/rbt/right]" in cap.err  # the right station's own record
    got = _read(out)
    assert set(got) == {"left", "right"}
    for side, w in (("left", 4675.0), ("right", W_RIGHT)):
        d = got[side]
        cal = d["cal"]
        # each station's Jc from its own spin-up: within 3 sigma of J_ring + 2 J_r = 3.825 (docs/model.md)
        assert cal.valid and abs(cal.inertia_jc - 3.825) < 3.0 * cal.inertia_jc_stddev
        bfc, truth = np.asarray(d["bfc"]), np.asarray(d["truth"])
        n = min(len(bfc), len(truth))
        k = np.arange(n) >= 3500  # from 0.3 s after the wheel arrived: rolling and braking
        err = bfc[:n][k] - truth[:n][k]
        # the corrected force follows its own wheel's: RMS within 20 N (the load cell's 5 N noise is
        # 20.8 N at the tire; the zero-phase estimate leaves ~12 N RMS of it with the acceleration
        # term's); the other wheel brakes 40 % less (up to 1 kN apart): mixed streams fail by far
        assert np.sqrt(np.nanmean(err**2)) < 20.0
        # mu = F / W with this station's own recorded wheel load
        mu, bf = np.asarray(d["mu"]), np.asarray(d["bf"])
        ok = np.isfinite(mu) & (np.abs(bf) > 100.0)
        np.testing.assert_allclose(mu[ok] * w, bf[ok], rtol=1e-12)


def test_one_calibration_record_is_refused_for_two_stations(axle_bag: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    cal = tmp_path / "cal.json"
    cal.write_text("{}")
    assert main([str(axle_bag), "--out", str(tmp_path / "x"), "--calibration", str(cal)]) == 1
    err = capsys.readouterr().err
    assert "/rbt/left" in err and "one station's" in err
    assert not (tmp_path / "x").exists()
