"""The axle measures (fit/axle.py) on simulated two-station bags, against simulator truth.

Bags: the shipped ``axle_imbalance`` (right brake 70 % of the left; both wheels lock), a lagging
weaker brake (70 %, 100 ms late: today's uncorrected method misjudges it) and the shipped
``axle_ovality_binding`` (left disc ovality 15 % and binding 25 N m, right ovality 5 %). The
references are computed here from the simulator's own arrays (``simulate_axle`` with the bag's
seed gives the same samples): the true tire force ``friction_force_n`` for the inspector's
measures, the true load-cell force (Eq. 38, ``load_cell_force_n`` L/r_r) for what today's testers
compute, the simulated brakes for binding and ovality.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rbt_common.stations import station_metadata
from rbt_estimator.fit import verdict as V  # noqa: N812
from rbt_estimator.fit.axle import (
    AxleConfig,
    axle_pairs,
    axle_truth_from_metadata,
    compute_axle,
    fit_ovality,
    imbalance_trace,
    moving_mean,
    pair_windows,
)
from rbt_estimator.fit.errors import RuleSetError
from rbt_estimator.fit.pipeline import FitOptions, process_bag_full

R_W = 0.365  # the simulated wheels' radius (plant vehicle.tire_radius_m): the test's input
L_OVER_RR = 0.5 / 0.12  # lever / roller radius of the paper's cell
HU = V.RuleSet(name="de_hu_service", imbalance=(V.ImbalanceRule(0.75, "major"),),
               axle=V.AxleRules(max_imbalance=(V.LimitRule(0.25, "major"),), min_efficiency=0.5))
LAG = {"scenario": {
    "name": "axle_lag", "duration_s": 9.5,
    "motor": {"enabled_at_start": True, "events": [{"t_s": 3.0, "enabled": False}, {"t_s": 3.2, "enabled": True}]},
    "wheel": {"present_at_start": False, "events": [{"t_s": 3.2, "present": True}]},
    "brake": {"start_s": 6.5, "profile": {"type": "ramp", "from_nm": 0.0, "to_nm": 2400.0, "duration_s": 2.0}},
    "axle": {"left": {"brake_gain": 1.0}, "right": {"brake_gain": 0.7, "brake_delay_s": 0.1}}}}


def _axle_and_params(name_or_doc: str | dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    from rbt_sim_plant.core.axle import axle_from_dict, load_axle_scenario, side_params
    from rbt_sim_plant.core.params import load_params, shipped_cell_file, shipped_plant_file

    ax = axle_from_dict(name_or_doc) if isinstance(name_or_doc, dict) else load_axle_scenario(name_or_doc)
    assert ax is not None
    base = load_params(shipped_cell_file(), shipped_plant_file())
    return ax, {s: side_params(base, ax.side(s)) for s in ("left", "right")}


@dataclasses.dataclass
class Case:
    bag: Path
    runs: Any
    sim: dict[str, Any]  # side -> SimResult (the bag's own samples)
    axle: dict[str, Any]  # the compute_axle summary


def _case(tmp: Path, name: str, scenario: str | dict[str, Any], seed: int, cfg: AxleConfig) -> Case:
    from rbt_sim_plant.core.axle import simulate_axle
    from rbt_sim_plant.offline.simulate_cli import write_axle_bag

    ax, params = _axle_and_params(scenario)
    bag = tmp / name
    write_axle_bag(params, ax, bag, seed=seed)
    runs = process_bag_full(bag, FitOptions(models=("julien",), axle=cfg))
    (left, right), = axle_pairs(runs.runs)
    (wl, wr), = pair_windows(left, right)
    truth = {s: axle_truth_from_metadata(station_metadata(runs.custom_data, r.namespace), s)
             for s, r in (("left", left), ("right", right))}
    summary = compute_axle(left, right, wl, wr, cfg, 1, truth).summary
    return Case(bag, runs, simulate_axle(params, ax, seed=seed), summary)


CFG = AxleConfig(wheel_radius_m=R_W)


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Case]:
    d = tmp_path_factory.mktemp("axle")
    return {"imbalance": _case(d, "imb", "axle_imbalance", 1, CFG), "lag": _case(d, "lag", LAG, 2, CFG),
            "ovality": _case(d, "ovb", "axle_ovality_binding", 1, CFG)}


def _reference_imbalance(sim: dict[str, Any], force: str, onset_s: float, smoothing_s: float = 0.1,
                         floor_n: float = 0.15 * 4675.0) -> float:
    """The imbalance definition on simulator arrays, written independently of fit/axle.py: centred
    box means, |F_L - F_R| / max where max >= floor, from the pedal to the first true slip >= 0.3."""
    left, right = sim["left"], sim["right"]
    t = left.t_s

    def f(r: Any) -> np.ndarray:
        return r.friction_force_n if force == "true" else r.load_cell_force_n * L_OVER_RR  # Eq. 38: F + Jc a / r_r

    n = round(smoothing_s / left.sample_period_s) | 1
    k = np.ones(n) / n
    fl, fr = np.convolve(f(left), k, mode="same"), np.convolve(f(right), k, mode="same")
    cut = min(float(t[np.argmax((r.slip >= 0.3) & (t > onset_s))]) for r in (left, right))
    hi = np.maximum(fl, fr)
    sel = (t >= onset_s) & (t < cut) & (hi >= floor_n)
    return float(np.max(np.abs(fl - fr)[sel] / hi[sel]))


# --------------------------------------------------------------------------------- imbalance
@pytest.mark.parametrize("name", ["imbalance", "lag"])
def test_imbalance_within_one_point_of_the_truth(cases: dict[str, Case], name: str) -> None:
    c = cases[name]
    a = c.axle
    ref = _reference_imbalance(c.sim, "true", 6.5)
    # the claim: within 1 percentage point with the correction (noise at the floor 0.4 pp, docs/axle.md)
    assert abs(a["imbalance"]["value"] - ref) < 0.01
    # the same definition on sim/truth inside the fitter agrees with this independent reference to
    # the smoothing's edge handling (the bag's samples are the simulator's; 0.2 pp)
    assert abs(a["truth"]["imbalance"]["value"] - ref) < 0.002
    # the reported 1-sigma is a noise figure (0.1-1 pp), not a bound of the maximum's bias
    assert 0.0 < a["imbalance"]["sigma"] < 0.01


def test_uncorrected_imbalance_is_todays_load_cell_reading(cases: dict[str, Case]) -> None:
    """Uncorrected = what the load cell reads (Eq. 38: the roller inertia's Jc alpha / r_r in it). For a
    brake 100 ms late its rollers start decelerating 100 ms later: the two forces carry different
    inertia errors and today's imbalance is 3 pp low; the corrected one is not."""
    c = cases["lag"]
    today = _reference_imbalance(c.sim, "load_cell", 6.5)
    true = _reference_imbalance(c.sim, "true", 6.5)
    assert abs(c.axle["uncorrected"]["imbalance"]["value"] - today) < 0.01  # the fitter computes today's value
    assert today - true < -0.02  # and it is off (independent of the fitter: simulator arrays only)
    assert abs(c.axle["imbalance"]["value"] - true) < abs(today - true) / 2.0


def test_peak_ratio_misses_an_imbalance_that_locks_both_wheels(cases: dict[str, Case]) -> None:
    """Both wheels reach the tire's limit: the peaks are equal (the EU/MOT ratio passes) although the
    right brake delivers 70 % of the left's torque: only the equal-time imbalance (HU) sees it."""
    a = cases["imbalance"].axle
    assert a["peak_ratio"]["value"] > 0.98  # both at mu_p N = 3745 N less the noise
    assert 0.27 < a["imbalance"]["value"] < 0.31  # 1 - 0.7 less the rolling resistance's share
    v = V.judge_axle(a, HU)
    sev = {r["measure"]: r["severity"] for r in v["rows"]}
    assert sev == {"peak_ratio": "pass", "imbalance": "major", "efficiency": "pass"}
    assert v["severity"] == "major"
    eu = V.judge_axle(a, V.RuleSet())  # EU 2014/45: only the peak ratio is a rule
    assert eu["severity"] == "pass" and [r["measure"] for r in eu["rows"]] == ["peak_ratio"]


@pytest.mark.parametrize("name", ["imbalance", "lag", "ovality"])
def test_efficiency_against_the_axle_weight(cases: dict[str, Case], name: str) -> None:
    c = cases[name]
    a = c.axle
    w = 2 * 4675.0

    def peak(r: Any, f: np.ndarray) -> float:  # largest 20 ms mean from the pedal to the wheel's slip cut-off
        start = int(np.searchsorted(r.t_s, 6.5))
        stop = int(np.argmax((r.slip >= 0.3) & (r.t_s > 6.5))) or len(f)
        return float(np.max(np.convolve(f[start:stop], np.ones(20) / 20, mode="valid")))

    true = sum(peak(c.sim[s], c.sim[s].friction_force_n) for s in ("left", "right")) / w
    today = sum(peak(c.sim[s], c.sim[s].load_cell_force_n * L_OVER_RR) for s in ("left", "right")) / w
    # corrected within 0.5 pp: a 20 ms mean's noise (4.7 N) and the maximum's upward pick (~3 sigma)
    # are 14 N of 9350 N = 0.15 pp per wheel
    assert abs(a["efficiency"]["value"] - true) < 0.005
    assert abs(a["uncorrected"]["efficiency"]["value"] - today) < 0.005
    if name != "ovality":  # a 1.2 kN m/s pedal: today's testers read 3 pp low (Jc alpha / r_r ~ 160 N a wheel)
        assert today - true < -0.02


# --------------------------------------------------------------------------------- ovality
def test_ovality_against_the_truth_and_the_disc(cases: dict[str, Case]) -> None:
    c = cases["ovality"]
    tr = c.axle["truth"]["wheels"]
    for side, disc_a, disc_phase in (("left", 0.15, 0.5), ("right", 0.05, 2.0)):
        ov = c.axle["wheels"][side]["ovality"]
        truth = ov["truth"]
        err = ov["amplitude_n"] / truth["amplitude_n"] - 1.0
        # the claim (5 %) with margin: the fit's sigma is 0.3 % (left) / 1.7 % (right); |err| within 4 sigma
        assert abs(err) < 0.03
        assert abs(ov["amplitude_n"] - truth["amplitude_n"]) < 4.0 * ov["amplitude_sigma_n"]
        assert tr[side]["ovality_amplitude_rel_error"] == pytest.approx(err, rel=1e-12)
        # the disc's ovality A / (mean - drag): the force's fluctuation is the torque's less 0.8 % that
        # the wheel's inertia takes (test_axle of rbt_sim_plant: the analytic transfer), plus the noise
        assert ov["disc_ovality"] == pytest.approx(disc_a, rel=0.01 + 4.0 * ov["disc_ovality_sigma"] / disc_a)
        # phase: the transfer's lag is 0.018 rad; the fit's phase sigma is ~sigma_A / A (< 0.02 rad)
        assert abs(ov["phase_rad"] - disc_phase) < 0.05
        # today's reading: the roller's inertia term fluctuates with the force and takes 4-6 % off the amplitude
        assert ov["uncorrected"]["amplitude_n"] / truth["amplitude_n"] - 1.0 < -0.03


def test_ovality_is_insensitive_to_the_wheel_radius(cases: dict[str, Case]) -> None:
    """A 3 % error of the given radius (an unloaded instead of the rolling radius) cuts the
    revolutions 3 % too long, at other samples (here a part of the pedal ramp more or less), and walks
    the fitted sinusoid by 2 pi * 3 % = 0.19 rad over one (an amplitude loss of (0.19)^2 / 24 = 0.15 %):
    the amplitude moves by ~1 % (measured 1.3 %), inside the 5 % target."""
    c = cases["ovality"]
    (left, right), = axle_pairs(c.runs.runs)
    (wl, wr), = pair_windows(left, right)
    off = compute_axle(left, right, wl, wr, AxleConfig(wheel_radius_m=R_W * 1.03)).summary
    a0 = c.axle["wheels"]["left"]["ovality"]["amplitude_n"]
    assert off["wheels"]["left"]["ovality"]["amplitude_n"] == pytest.approx(a0, rel=0.02)
    none = compute_axle(left, right, wl, wr, AxleConfig()).summary
    assert none["wheels"]["left"]["ovality"]["value"] is None
    assert "--wheel-radius" in none["wheels"]["left"]["ovality"]["reason"]


def test_ovality_fit_on_an_analytic_signal() -> None:
    t = np.arange(0.0, 6.0, 1e-3)
    theta = 3.0 * t + 0.2  # a wheel at 3 rad/s
    f = 1500.0 + 40.0 * t + 120.0 * np.sin(theta + 0.9)
    revs = fit_ovality(t, f, np.ones(len(t), dtype=bool), theta, drag_n=100.0, floor_n=10.0)
    assert len(revs) == 2  # 18 rad = 2.86 revolutions: two complete ones
    for r in revs:
        assert r["amplitude_n"] == pytest.approx(120.0, rel=1e-9)
        assert r["phase_rad"] == pytest.approx(0.9, abs=1e-9)
        t_mid = 0.5 * (r["start_s"] + r["stop_s"])
        assert r["mean_force_n"] == pytest.approx(1500.0 + 40.0 * t_mid, rel=1e-9)
        assert r["disc_ovality"] == pytest.approx(120.0 / (r["mean_force_n"] - 100.0), rel=1e-9)
        assert r["fluctuation"] == pytest.approx(240.0 / r["mean_force_n"], rel=1e-9)


def test_moving_mean_and_imbalance_trace() -> None:
    y = np.linspace(0.0, 99.0, 100)
    ok = np.ones(100, dtype=bool)
    m = moving_mean(y, ok, 11)
    np.testing.assert_allclose(m[5:-5], y[5:-5], rtol=0, atol=1e-12)  # a centred mean keeps a ramp
    ok[40:60] = False
    assert np.isnan(moving_mean(y, ok, 11)[50])  # too few valid samples in the window
    imb = imbalance_trace(np.array([100.0, 1000.0, 800.0]), np.array([50.0, 700.0, 1000.0]), floor_n=500.0)
    assert math.isnan(imb[0]) and imb[1] == pytest.approx(0.3) and imb[2] == pytest.approx(0.2)


# --------------------------------------------------------------------------------- drag and binding
def test_binding_within_its_uncertainty(cases: dict[str, Case]) -> None:
    """Released brake before the pedal: drag = f_r W + T_bind / r_w. The drag's sigma is the
    load-cell noise through a 2 s mean, (L/r_r) 5 N / sqrt(2000) = 0.47 N: about the load cell's
    resolution at the tire (0.1 N L/r_r = 0.42 N)."""
    c = cases["ovality"]
    wl, wr = c.axle["wheels"]["left"], c.axle["wheels"]["right"]
    true_bind = 25.0 / R_W  # 68.49 N
    rr = 0.02 * 4675.0  # 93.5 N
    assert wl["drag_sigma_n"] == pytest.approx(L_OVER_RR * 5.0 / math.sqrt(2000), rel=0.1)
    for w, true_drag in ((wl, rr + true_bind), (wr, rr)):
        assert abs(w["drag_n"] - true_drag) < 4.0 * w["drag_sigma_n"]
    # lower-wheel split: the right wheel's drag defines f_r, the left's binding is the rest
    assert wr["binding_n"] == 0.0 and wl["rolling_resistance_coeff"] == pytest.approx(0.02, abs=4 * 0.47 / 4675)
    assert abs(wl["binding_n"] - true_bind) < 4.0 * wl["binding_sigma_n"]
    assert c.axle["truth"]["wheels"]["left"]["binding_force_n"] == pytest.approx(true_bind, rel=1e-12)


def test_binding_with_a_given_coefficient_and_without_a_split(cases: dict[str, Case]) -> None:
    c = cases["ovality"]
    (left, right), = axle_pairs(c.runs.runs)
    (wl, wr), = pair_windows(left, right)
    coef = compute_axle(left, right, wl, wr, AxleConfig(rolling_resistance="coefficient",
                                                        rolling_resistance_coeff=0.02)).summary["wheels"]
    for side, true in (("left", 25.0 / R_W), ("right", 0.0)):
        assert abs(coef[side]["binding_n"] - true) < 4.0 * coef[side]["binding_sigma_n"]
    none = compute_axle(left, right, wl, wr, AxleConfig(rolling_resistance="none")).summary["wheels"]
    assert none["left"]["binding_n"] == none["left"]["drag_n"] and none["left"]["rolling_resistance_n"] is None


def test_no_binding_without_steady_rolling_before_the_pedal(cases: dict[str, Case]) -> None:
    c = cases["ovality"]
    (left, right), = axle_pairs(c.runs.runs)
    (wl, wr), = pair_windows(left, right)
    # a 4 s window reaches back to the wheel's arrival at 3.2 s: not rolling throughout
    a = compute_axle(left, right, wl, wr, AxleConfig(binding_window_s=4.0)).summary["wheels"]["left"]
    assert a["drag_n"] is None and "rolling" in a["drag"]["reason"]
    assert a["binding_n"] is None


# --------------------------------------------------------------------------------- pairing, rules, report
def test_pairing_by_time(cases: dict[str, Case]) -> None:
    (left, right), = axle_pairs(cases["imbalance"].runs.runs)
    assert (left.namespace, right.namespace) == ("/rbt/left", "/rbt/right")
    w = right.windows[0]
    far = dataclasses.replace(w, start=max(0, w.start - 5000), stop=max(1, w.start - 4000))
    assert pair_windows(left, dataclasses.replace(right, windows=[far])) == []  # 1 s apart: not one test
    assert len(pair_windows(left, dataclasses.replace(right, windows=[far, w]))) == 1


def test_axle_rules_from_yaml_and_their_errors(tmp_path: Path) -> None:
    p = tmp_path / "hu.yaml"
    p.write_text("rule_set:\n  name: de_hu_parking\n  imbalance: []\n  axle:\n    brake: parking\n"
                 "    max_imbalance: [{limit: 0.5, severity: major}]\n    min_efficiency: 0.16\n"
                 "    max_binding_fraction_of_w: [{limit: 0.01, severity: minor}]\n")
    r = V.load_rules(p)
    assert r.axle is not None and r.axle.brake == "parking" and r.axle.max_imbalance[0].limit == 0.5
    for text, key in (("axle: {brake: hand}", "axle.brake"), ("axle: {max_imbalance: [{limit: -1, severity: major}]}",
                                                                "limit"),
                      ("axle: {max_ovality: [{limit: 0.3, severity: bad}]}", "severity"),
                      ("axle: {min_eficiency: 0.5}", "min_eficiency"), ("axle: {min_efficiency: 5}", "min_efficiency")):
        p.write_text("rule_set:\n  " + text + "\n")
        with pytest.raises(RuleSetError, match=key):
            V.load_rules(p)


def test_judge_axle_limits_and_near_limit() -> None:
    a = {"id": "x", "tests": {"left": "l", "right": "r"},
         "imbalance": {"value": 0.26, "sigma": 0.01}, "peak_ratio": {"value": 0.9, "sigma": 0.01},
         "efficiency": {"value": 0.45, "sigma": 0.001},
         "wheels": {"left": {"wheel_load_n": 4000.0, "binding_n": 60.0, "binding_sigma_n": 1.0,
                             "ovality": {"value": 0.4, "sigma": 0.01}},
                    "right": {"wheel_load_n": 4000.0, "binding_n": 0.0, "binding_sigma_n": None,
                              "ovality": {"value": None, "reason": "no revolution"}}}}
    rules = V.RuleSet(axle=V.AxleRules(max_imbalance=(V.LimitRule(0.25, "major"),), min_efficiency=0.5,
                                       max_ovality=(V.LimitRule(0.3, "minor"),),
                                       max_binding_fraction_of_w=(V.LimitRule(0.01, "minor"),)))
    v = V.judge_axle(a, rules)
    rows = {(r["measure"], r.get("side")): r for r in v["rows"]}
    assert rows[("imbalance", None)]["severity"] == "major" and rows[("imbalance", None)]["near_limit"] == [0.25]
    assert rows[("efficiency", None)]["severity"] == "major"
    assert rows[("ovality", "left")]["severity"] == "minor" and rows[("ovality", "right")]["severity"] == "no verdict"
    assert rows[("binding", "left")]["value"] == pytest.approx(0.015)
    assert rows[("binding", "left")]["severity"] == "minor"
    assert v["severity"] == "major"  # the worst judged row, even with one row not judged


def test_report_has_the_axle_page(cases: dict[str, Case], tmp_path: Path) -> None:
    import json

    from rbt_estimator.fit.report import build_report, run_batch_bags

    opts = FitOptions(models=("julien",), axle=CFG)
    out = tmp_path / "rep"
    outcomes = run_batch_bags([str(cases["imbalance"].bag)], opts, out, workers=1)
    report = build_report(outcomes, opts, out, HU, tir=False)
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["axles"] and on_disk["axles"][0]["id"] == "imb/rbt/axle-1"
    ax = on_disk["axles"][0]
    for key in ("wheels", "imbalance", "peak_ratio", "efficiency", "uncorrected", "truth", "verdict", "settings"):
        assert key in ax
    assert ax["verdict"]["severity"] == "major" and report["verdicts"]["overall"] == "major"
    assert report["verdicts"]["imbalance"] == report["verdicts"]["axles"]  # axle verdicts replace the pairing
    page = (out / "axle.html").read_text()
    assert "imb/rbt/axle-1" in page and "Verdict" in page and page.count("data:image/png") == 2
    assert "axle.html" in (out / "report.html").read_text()


RULES_DIR = Path(__file__).resolve().parents[2] / "config"


@pytest.mark.parametrize(("name", "expected"), [("rules_eu_2014_45_m1", "pass"), ("rules_de_hu_service", "major"),
                                                ("rules_de_hu_parking", "pass"), ("rules_au_nz_heavy", "pass")])
def test_shipped_rule_sets_on_the_imbalanced_axle(cases: dict[str, Case], name: str, expected: str) -> None:
    """The 30 % brake imbalance whose wheels both lock: the EU ratio of the peaks cannot see it,
    HU's 25 % equal-time limit fails it, HU's parking limit (50 %) and AU/NZ's 30 % pass it (29 %)."""
    r = V.load_rules(RULES_DIR / f"{name}.yaml")
    assert V.judge_axle(cases["imbalance"].axle, r)["severity"] == expected


def test_the_application_ends_where_the_pedal_is_let_go(cases: dict[str, Case]) -> None:
    """axle_ovality_binding: pedal held from 0.5 s to 5.0 s after its start, released over 0.3 s;
    the oval discs swing the force sum by +-7 % meanwhile. The evaluation must cover the whole hold
    and stop within the release's first ~50 ms (its 80 % point is 60 ms in, minus the 0.1 s mean's
    half width), not at an ovality trough."""
    a = cases["ovality"].axle
    onset_delay = a["onset_s"] - 6.5  # the detected onset after the pedal (a few ms; series from t = 0)
    stop = a["imbalance"]["evaluated_s"][1] + onset_delay  # from the pedal's start
    assert 4.9 < stop < 5.06


def test_release_index_on_a_synthetic_sum() -> None:
    from rbt_estimator.fit.axle import _release_index  # the detector on its own

    dt = 1e-3
    t = np.arange(0.0, 6.0, dt)
    ramp = np.clip(t / 0.5, 0.0, 1.0) * np.clip((5.3 - t) / 0.3, 0.0, 1.0)  # up 0.5 s, held, down from 5.0 s
    total = 4000.0 * ramp * (1.0 + 0.08 * np.sin(3.0 * t))  # an 8 % swing (0.24 of the max per second)
    k = _release_index(total, 0, len(t), 0.8, 0.5 * dt)
    assert 4.98 < t[k] <= 5.01  # the fall starts at 5.0 s (within the 10-sample slope span)
    assert _release_index(4000.0 * np.clip(t / 0.5, 0.0, 1.0), 0, len(t), 0.8, 0.5 * dt) == len(t)  # never let go
