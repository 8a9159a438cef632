"""The .tir export parses back to the same curve; verdict rule sets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rbt_common.tir import ASSUMED_VERTICAL_DAMPING_N_S_M, TirExtras, parse_tir, read_tir, read_tir_file, write_tir
from rbt_common.tire import MagicFormulaParams, mu
from rbt_estimator.fit import verdict as V  # noqa: N812
from rbt_estimator.fit.errors import RuleSetError, TirFormatError

N = 5350.4


def test_tir_round_trip(tmp_path: Path) -> None:
    """Every value written is read back; the curve agrees to the 10 significant digits written."""
    p = MagicFormulaParams(FNOMIN=N, PCX1=1.7046724450276574, PDX1=0.7016749645031071, PEX1=0.9176132288771729,
                           PKX1=45.692847382327294)
    x = TirExtras(unloaded_radius_m=0.3125, vertical_stiffness_n_m=210000.0, slip_max=0.97, fz_min_n=N,
                  fz_max_n=N, wheel_load_n=4675.0, speed_m_s=1.53)
    path = write_tir(tmp_path / "t.tir", p, title="test", source="unit test", extras=x)
    doc = parse_tir(path.read_text())
    assert doc["MODEL"]["PROPERTY_FILE_FORMAT"] == "PAC2002"
    assert doc["VERTICAL"]["FNOMIN"] == pytest.approx(N, rel=1e-10)
    back = read_tir_file(path)
    # a PAC2002 loader needs these to compute Fx at all: use mode 1 (Fx, Fz), FITTYP 6, the radius, the
    # vertical stiffness (its Fz), the slip and load ranges
    assert back.use_mode == 1 and back.fittyp == 6
    assert back.unloaded_radius_m == pytest.approx(0.3125, rel=1e-12)
    assert back.vertical_stiffness_n_m == pytest.approx(210000.0, rel=1e-12)
    assert back.vertical_damping_n_s_m == pytest.approx(ASSUMED_VERTICAL_DAMPING_N_S_M, rel=1e-12)
    assert (back.kpumin, back.kpumax) == (pytest.approx(-0.97), pytest.approx(0.97))
    assert (back.fzmin_n, back.fzmax_n) == (pytest.approx(N), pytest.approx(N))
    assert back.longvl_m_s == pytest.approx(1.53)
    assert x.assumed == ("VERTICAL_DAMPING",)
    s = np.linspace(0.0, 1.0, 1001)
    # 10 significant digits written: the curves agree to ~1e-9 relative
    np.testing.assert_allclose(mu(s, back.params, N), mu(s, p, N), rtol=0, atol=1e-8)
    np.testing.assert_allclose(mu(s, read_tir(path), N), mu(s, p, N), rtol=0, atol=1e-8)
    text = path.read_text()
    # FNOMIN is labelled as what it holds: the tire normal load N of the test, with W beside it
    fnomin = next(line for line in text.splitlines() if line.startswith("FNOMIN"))
    assert "normal load" in fnomin and "W/cos(beta/2)" in fnomin and "4675" in fnomin
    assert "wheel load W" not in fnomin.split("$")[1].split(";")[0]
    # a value not given is marked in the file
    assert "ASSUMED" in next(line for line in text.splitlines() if line.startswith("VERTICAL_DAMPING"))
    assert "ASSUMED" not in next(line for line in text.splitlines() if line.startswith("UNLOADED_RADIUS"))


def test_tir_lines_fit_a_fixed_line_buffer(tmp_path: Path) -> None:
    """Chrono's PAC2002 loader reads lines into a 200-character buffer and integers with stoi."""
    path = write_tir(tmp_path / "t.tir", MagicFormulaParams(), title="t", source="s", extras=TirExtras())
    lines = path.read_text().splitlines()
    assert max(len(line) for line in lines) < 200
    use = next(line for line in lines if line.startswith("USE_MODE"))
    assert use.split("=")[1].split("$")[0].strip() == "1"
    assert set(TirExtras().assumed) == {"UNLOADED_RADIUS", "VERTICAL_STIFFNESS", "VERTICAL_DAMPING"}


def test_tir_errors(tmp_path: Path) -> None:
    with pytest.raises(TirFormatError):
        parse_tir("[VERTICAL]\nFNOMIN = abc\n")
    (tmp_path / "x.tir").write_text("[MODEL]\nPROPERTY_FILE_FORMAT = 'PAC2002'\n")
    with pytest.raises(TirFormatError, match="FNOMIN"):
        read_tir(tmp_path / "x.tir")


def _t(tid: str, side: str, eff: float, w: float = 4675.0) -> dict:
    return {"id": tid, "side": side, "peak_mu_corrected": eff, "peak_mu": eff * 0.9, "wheel_load_n": w}


def test_efficiency_rule() -> None:
    r = V.RuleSet(min_efficiency=0.58)  # service-brake rule for newer M1 cars: >= 58 %
    v = V.verdicts([_t("a", "/rbt", 0.80), _t("b", "/rbt", 0.55)], r)
    assert v["efficiency"]["a"]["severity"] == "pass"
    assert v["efficiency"]["b"]["severity"] == "major"
    assert v["overall"] == "major"
    vu = V.verdicts([_t("b", "/rbt", 0.63)], V.RuleSet(min_efficiency=0.58, efficiency_quantity="uncorrected"))
    assert vu["efficiency"]["b"]["value"] == pytest.approx(0.567)  # 0.9 * 0.63 judged
    assert vu["efficiency"]["b"]["severity"] == "major"


@pytest.mark.parametrize(("ratio", "steered", "expected"), [(0.75, True, "pass"), (0.65, True, "major"),
                                                            (0.45, True, "dangerous"), (0.45, False, "major")])
def test_imbalance_eu_mot(ratio: float, steered: bool, expected: str) -> None:
    """EU 2014/45 / MOT: a wheel below 70 % of the other: major; below 50 % on a steered axle: dangerous."""
    r = V.RuleSet(steered_axle=steered)
    v = V.verdicts([_t("l", "left", 0.8), _t("r", "right", 0.8 * ratio)], r)
    assert len(v["imbalance"]) == 1
    assert v["imbalance"][0]["severity"] == expected
    assert v["imbalance"][0]["value"] == pytest.approx(ratio, rel=1e-12)
    assert v["imbalance"][0]["weaker"] == "right"


def test_rules_from_yaml(tmp_path: Path) -> None:
    path = tmp_path / "de.yaml"
    path.write_text("rule_set:\n  name: de_hu\n  min_efficiency: 0.5\n  imbalance:\n"
                    "    - {min_ratio: 0.75, severity: major}\n  steered_axle: false\n")
    r = V.load_rules(path)
    assert r.name == "de_hu" and r.imbalance[0].min_ratio == 0.75
    v = V.verdicts([_t("l", "left", 0.8), _t("r", "right", 0.58)], r)  # 27.5 % lower than the higher
    assert v["imbalance"][0]["severity"] == "major"
    assert math.isclose(v["imbalance"][0]["imbalance_percent"], 27.5, rel_tol=1e-9)


@pytest.mark.parametrize(("text", "field"), [("rule_set: {min_efficiency: 7}", "min_efficiency"),
                                             ("rule_set: {efficency: 0.5}", "efficency"),
                                             ("rule_set: {imbalance: [{min_ratio: 1.5, severity: major}]}",
                                              "min_ratio"),
                                             ("rule_set: {imbalance: [{min_ratio: 0.7, severity: bad}]}",
                                              "severity"),
                                             # a bool is not a number (true was read as 1.0 = 100 %)
                                             ("rule_set: {min_efficiency: true}", "min_efficiency = True"),
                                             ("rule_set: {imbalance: [{min_ratio: true, severity: major}]}",
                                              "min_ratio = True"),
                                             ("rule_set: {steered_axle: 1}", "steered_axle = 1"),
                                             ("rule_set: {axle: {max_ovality: [{limit: true, severity: major}]}}",
                                              "limit = True")])
def test_bad_rules_name_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "r.yaml"
    path.write_text(text)
    with pytest.raises(RuleSetError, match=field):
        V.load_rules(path)


def test_a_rule_file_that_is_not_yaml_text_is_one_line(tmp_path: Path) -> None:
    import random

    path = tmp_path / "r.yaml"
    path.write_bytes(random.Random(6).randbytes(800))
    with pytest.raises(RuleSetError, match="is not UTF-8 text") as exc:  # was UnicodeDecodeError
        V.load_rules(path)
    path.write_text("rule_set: {min_efficiency: [0.5}\n", encoding="utf-8")
    with pytest.raises(RuleSetError, match="is not valid YAML: line 1") as exc:
        V.load_rules(path)
    assert "\n" not in str(exc.value)


def _test(key: str, eff: float | None, **kw: object) -> dict:
    t = {"key": key, "id": kw.pop("id", key), "side": kw.pop("side", "/rbt"), "status": kw.pop("status", "complete"),
         "status_reason": "r", "wheel_load_n": 4675.0, "peak": {"mu_tire": 0.7},
         "efficiency": {"corrected": {"value": eff, "source": "fitted peak (julien)",
                                     **({"reason": "no calibration: Jc unknown"} if eff is None else {})},
                        "uncorrected": {"value": eff, "source": "x"}}}
    t.update(kw)
    return t


def test_no_test_is_no_verdict() -> None:
    v = V.verdicts([], V.DEFAULT_RULES)
    assert v["overall"] == V.NO_VERDICT and "no brake test" in v["overall_reason"] and v["judged_tests"] == 0


def test_not_judged_is_never_a_pass() -> None:
    """No calibration (corrected efficiency unknown) -> no verdict, and the overall is no verdict
    even though the other test passes; a failing judged test still fails overall."""
    v = V.verdicts([_test("a", 0.8), _test("b", None)], V.DEFAULT_RULES)
    assert v["efficiency"]["a"]["severity"] == "pass"
    assert v["efficiency"]["b"]["severity"] == V.NO_VERDICT and "calibration" in v["efficiency"]["b"]["reason"]
    assert v["overall"] == V.NO_VERDICT and "1 of 2" in v["overall_reason"]
    v = V.verdicts([_test("a", 0.3), _test("b", None)], V.DEFAULT_RULES)
    assert v["overall"] == "major" and "not judged" in v["overall_reason"]


def test_incomplete_tests_are_not_judged() -> None:
    v = V.verdicts([_test("a", 0.2, status="incomplete")], V.DEFAULT_RULES)
    assert v["efficiency"]["a"]["severity"] == V.INCOMPLETE and not v["efficiency"]["a"]["judged"]
    assert v["overall"] == V.NO_VERDICT


def test_repeated_test_ids_get_one_verdict_each() -> None:
    tests = [_test(f"bag/rbt/T-1#{k}" if k else "bag/rbt/T-1", 0.8, id="T-1") for k in range(4)]
    tests[3]["efficiency"]["corrected"]["value"] = 0.3
    v = V.verdicts(tests, V.DEFAULT_RULES)
    assert len(v["efficiency"]) == 4 and v["overall"] == "major"
    # a hand-made list with equal keys too
    v = V.verdicts([_test("x", 0.8), _test("x", 0.8)], V.DEFAULT_RULES)
    assert sorted(v["efficiency"]) == ["x", "x#2"]


def test_climb_out_needs_a_retainer() -> None:
    """mu_p >= sin(beta) (Eq. 23-24): not judged without a retainer, judged with one (with a note)."""
    co = {"retainer_required": True, "mu_p": 0.9, "sin_beta": 0.8499, "note": "mu_p 0.900 >= sin(beta) 0.8499"}
    t = _test("a", 1.03, climb_out=co)
    v = V.verdicts([t], V.DEFAULT_RULES)
    assert v["efficiency"]["a"]["severity"] == V.NO_VERDICT and "retainer" in v["efficiency"]["a"]["reason"]
    assert v["overall"] == V.NO_VERDICT and [c["test"] for c in v["climb_out"]] == ["a"]
    v = V.verdicts([t], V.DEFAULT_RULES, retainer_fitted=True)
    assert v["efficiency"]["a"]["severity"] == "pass" and "retainer" in v["efficiency"]["a"]["note"]


def test_tire_modelling_slip_hold_is_not_a_brake_test() -> None:
    t = _test("a", 0.45, mode="tire-modelling", peak={"mu_tire": None})
    v = V.verdicts([t], V.DEFAULT_RULES)
    assert v["efficiency"]["a"]["severity"] == V.NO_VERDICT and "tire-modelling" in v["efficiency"]["a"]["reason"]
    # an inspection (or unknown-mode) test is judged on what the brake delivered, and says so
    t = _test("b", 0.45, mode="inspection", peak={"mu_tire": None})
    assert V.verdicts([t], V.DEFAULT_RULES)["efficiency"]["b"]["severity"] == "major"


def test_imbalance_needs_both_wheels_judged() -> None:
    v = V.verdicts([_test("l", 0.8, side="left"), _test("r", None, side="right")], V.DEFAULT_RULES)
    (pair,) = v["imbalance"]
    assert pair["severity"] == V.NO_VERDICT and not pair["judged"]
