"""Honest reports on simulated bags of tires the fitter was never tuned to (a Magic Formula, a
flat-topped brush, a grippy Burckhardt tire) and of a second tester (lane B): a verdict, a peak,
a fit and a file mean exactly what they say.

One batch (Jc given as the plant's true 3.825 kg m^2, docs/model.md, so that every test is
corrected): paper cell with the MF tire (locked-wheel ramp and a 2.5 % slip hold), the brush tire,
the Burckhardt tire (mu_p 0.896 >= sin(beta) 0.8499 of the paper's tester: a retainer is needed,
paper Eq. 23-24), a paper_100 bag cut off 0.27 s into its brake ramp (a recovered bag), and the MF
tire on the lane B tester (its own cell: never combined with the paper cell's tests).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from fit_sim import BRUSH_TIRE, BURCKHARDT_TIRE, LANE_B_CELL, MF_TIRE, simulate_bag, tire_override
from rbt_common.tir import read_tir_file
from rbt_common.tire import mu, tire_params_from_dict
from rbt_estimator.fit import models as M  # noqa: N812
from rbt_estimator.offline.fit_cli import main as fit_main

JC_TRUE = 3.825  # docs/model.md: J_ring + 2 J_r of the paper's plant (also the lane B run's plant)
COMMON = ["--workers", "1", "--no-plots", "--no-progress", "--jc", str(JC_TRUE)]


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("honest")
    lane_b_plant = {**tire_override(MF_TIRE), "vehicle": {"wheel_load_n": 6000.0}}  # the load lane B's cell states
    return {
        "mf_100": simulate_bag(d / "mf_100", "paper_100", plant_overrides=tire_override(MF_TIRE)),
        "mf_2p5": simulate_bag(d / "mf_2p5", "paper_2p5", plant_overrides=tire_override(MF_TIRE)),
        "brush_100": simulate_bag(d / "brush_100", "paper_100", plant_overrides=tire_override(BRUSH_TIRE)),
        "burck_100": simulate_bag(d / "burck_100", "paper_100", plant_overrides=tire_override(BURCKHARDT_TIRE)),
        # the brake ramp starts at 2.0 s: 0.27 s of it kept, the wheel far from the peak
        "cut_100": simulate_bag(d / "cut_100", "paper_100", duration_s=2.27),
        # lane B: N = 6000 / cos(32 deg) = 7075 N needs ~2.1 kN m of brake to pass the MF peak: 1.6 x the ramp
        "laneb_mf_100": simulate_bag(d / "laneb_mf_100", "paper_100", cell=LANE_B_CELL, plant_overrides=lane_b_plant,
                                     brake_scale=1.6),
    }


@pytest.fixture(scope="module")
def report(bags: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path, int]:
    out = tmp_path_factory.mktemp("honest_report")
    rc = fit_main([*(str(p) for p in bags.values()), "--out", str(out), *COMMON, "--tire-radius", "0.365"])
    return json.loads((out / "report.json").read_text()), out, rc


def _test(report: dict[str, Any], bag: str) -> dict[str, Any]:
    return next(t for t in report["tests"] if t["bag"] == bag)


def _true_peak(tire: dict[str, Any], n: float) -> tuple[float, float]:
    return M.curve_peak(tire_params_from_dict(tire["model"], tire[tire["model"]]), n)


@pytest.mark.parametrize(("bag", "tire"), [("mf_100", MF_TIRE), ("brush_100", BRUSH_TIRE),
                                           ("burck_100", BURCKHARDT_TIRE), ("laneb_mf_100", MF_TIRE)])
def test_headline_peak_is_the_identified_fits(report: tuple[dict[str, Any], Path, int], bag: str,
                                              tire: dict[str, Any]) -> None:
    """Peak mu_tire within 1 % and slip at the peak within 10 % of the bag's own tire (the fit's
    acceptance targets); the headline is the best identified fit's value, the raw maximum only a
    labelled secondary value."""
    r, _, _ = report
    t = _test(r, bag)
    assert t["status"] == "complete"
    tpk, tspk = _true_peak(tire, t["normal_force_n"])
    assert t["truth"]["true_curve_source"].startswith("bag metadata rbt.plant_yaml")
    assert t["truth"]["true_curve_peak_mu_tire"] == pytest.approx(tpk, rel=1e-9)  # the bag's tire, not the paper's
    best = t["best_fit"]
    assert best is not None and t["fits"][best]["identified"] and t["fits"][best]["peak_reached"]
    assert t["peak"]["model"] == best
    assert t["mu_tire_peak"] == pytest.approx(tpk, rel=0.01)
    assert t["slip_at_peak"] == pytest.approx(tspk, rel=0.10)
    assert t["peak_mu_corrected"] == pytest.approx(t["mu_tire_peak"] * t["normal_force_n"] / t["wheel_load_n"],
                                                   rel=1e-12)
    lo, hi = t["peak"]["slip_ci95"]
    assert lo < t["slip_at_peak"] < hi
    assert t["raw_maximum"]["slip_at_max"] != t["slip_at_peak"]


def test_flat_topped_tire_raw_slip_is_not_the_headline(report: tuple[dict[str, Any], Path, int]) -> None:
    """The brush tire is flat past its peak: the largest single sample lies anywhere on the plateau
    (here far from the true 8.3 %), the fitted slip at the peak within 10 % of it."""
    r, _, _ = report
    t = _test(r, "brush_100")
    _, tspk = _true_peak(BRUSH_TIRE, t["normal_force_n"])
    assert abs(t["raw_maximum"]["slip_at_max"] / tspk - 1.0) > 0.5
    assert abs(t["truth"]["headline"]["slip_at_peak_rel_error"]) < 0.10


def test_slip_hold_below_the_peak_reports_no_peak_and_no_tir(report: tuple[dict[str, Any], Path, int]) -> None:
    """A 2.5 % hold (the MF tire peaks at ~8.5 %): no headline peak, no .tir, the reasons given;
    every fit that is pinned at a bound or has an interval wider than its bounds says so."""
    r, out, _ = report
    t = _test(r, "mf_2p5")
    assert t["slip_range"][1] < 0.05
    assert t["best_fit"] is None and t["mu_tire_peak"] is None and t["slip_at_peak"] is None
    assert t["peak_mu_corrected"] is None and "no identified fit" in t["peak"]["reason"]
    assert t["tir"]["file"] is None and t["tir"]["reason"]
    assert not list(out.glob("mf_2p5*.tir"))
    for f in t["fits"].values():
        assert not (f["identified"] and f["peak_reached"])
        if not f["identified"]:
            assert f["identification_issues"]
        for name, (lo, hi) in f["ci95"].items():
            blo, bhi = f["bounds"][name]
            if hi - lo > bhi - blo:  # an interval wider than the bounds is never an identified fit
                assert not f["identified"]


def test_climb_out_is_flagged_and_not_judged(report: tuple[dict[str, Any], Path, int]) -> None:
    r, _, _ = report
    t = _test(r, "burck_100")
    co = t["climb_out"]
    assert co["retainer_required"] is True and co["sin_beta"] == pytest.approx(0.8499, abs=1e-4)  # docs/model.md
    assert co["mu_p"] >= co["sin_beta"]
    assert t["verdict"]["severity"] == "no verdict" and "retainer" in t["verdict"]["reason"]
    assert any(c["test"] == t["key"] for c in r["verdicts"]["climb_out"])
    # the other tires stay below sin(beta) and are judged
    for bag in ("mf_100", "brush_100"):
        tt = _test(r, bag)
        assert tt["climb_out"]["retainer_required"] is False and tt["verdict"]["judged"]


def test_retainer_lets_the_climb_out_test_be_judged(bags: dict[str, Path], tmp_path: Path) -> None:
    rc = fit_main([str(bags["burck_100"]), "--out", str(tmp_path / "r"), *COMMON, "--retainer", "--models",
                   "burckhardt"])
    doc = json.loads((tmp_path / "r/report.json").read_text())
    (t,) = doc["tests"]
    assert rc == 0 and t["verdict"]["severity"] == "pass" and "retainer" in t["verdict"]["note"]


def test_incomplete_test_is_not_judged(report: tuple[dict[str, Any], Path, int]) -> None:
    r, _, _ = report
    t = _test(r, "cut_100")
    assert t["window"]["end_reason"] == "end of data"
    assert t["status"] == "incomplete" and "data end inside the test" in t["status_reason"]
    assert t["verdict"]["severity"] == "incomplete" and not t["verdict"]["judged"]
    assert any(x["test"] == t["key"] and "incomplete" in x["reason"] for x in r["grouping"]["not_combined"])


def test_only_tests_of_one_tire_and_cell_are_combined(report: tuple[dict[str, Any], Path, int]) -> None:
    """The two MF bags of the paper cell form one group; the brush, the Burckhardt and the lane B
    MF tests (same tire, other cell) stay alone, each with its reason; the overall verdict is not a
    pass while tests are unjudged."""
    r, _, rc = report
    keys = {t["bag"]: t["key"] for t in r["tests"]}
    assert [sorted(c["tests"]) for c in r["combined"]] == [sorted([keys["mf_100"], keys["mf_2p5"]])]
    alone = {x["test"] for x in r["grouping"]["not_combined"]}
    assert {keys["brush_100"], keys["burck_100"], keys["laneb_mf_100"], keys["cut_100"]} <= alone
    assert r["verdicts"]["overall"] == "no verdict" and rc == 0
    c = r["combined"][0]
    assert c["tire_identity"] == _test(r, "mf_100")["tire_identity"] != _test(r, "brush_100")["tire_identity"]
    assert c["truth"]["headline"]["peak_rel_error"] == pytest.approx(0.0, abs=0.01)


def test_tir_is_complete_and_reproduces_the_fit(report: tuple[dict[str, Any], Path, int]) -> None:
    """The MF test's .tir: use mode 1, the given radius, FNOMIN = N of the test; read back, its
    curve is the reported fit's to the 10 significant digits written."""
    import numpy as np

    r, out, _ = report
    t = _test(r, "mf_100")
    assert t["tir"]["file"] and t["tir"]["assumed"] == ["VERTICAL_STIFFNESS", "VERTICAL_DAMPING"]
    f = read_tir_file(out / t["tir"]["file"])
    assert f.use_mode == 1 and f.unloaded_radius_m == pytest.approx(0.365)
    assert pytest.approx(t["normal_force_n"], rel=1e-9) == f.params.FNOMIN
    assert f.kpumin == pytest.approx(-min(t["slip_range"][1], 1.0), rel=1e-6)  # the data's slip range (<= 1)
    s = np.linspace(0.0, 1.0, 501)
    np.testing.assert_allclose(mu(s, f.params, t["normal_force_n"]),
                               np.interp(s, t["fits"]["magic_formula"]["curve"]["slip"],
                                         t["fits"]["magic_formula"]["curve"]["mu_tire"]), atol=2e-3)
