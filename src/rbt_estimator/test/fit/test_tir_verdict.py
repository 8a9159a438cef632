"""The .tir export parses back to the same curve; verdict rule sets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rbt_estimator.fit import verdict as V  # noqa: N812
from rbt_estimator.fit.errors import RuleSetError, TirFormatError
from rbt_common.tir import parse_tir, read_tir, write_tir
from rbt_common.tire import MagicFormulaParams, mu

N = 5350.4


def test_tir_round_trip(tmp_path: Path) -> None:
    p = MagicFormulaParams(FNOMIN=N, PCX1=1.7046724450276574, PDX1=0.7016749645031071, PEX1=0.9176132288771729,
                           PKX1=45.692847382327294)
    path = write_tir(tmp_path / "t.tir", p, title="test", source="unit test")
    doc = parse_tir(path.read_text())
    assert doc["MODEL"]["PROPERTY_FILE_FORMAT"] == "PAC2002"
    assert doc["VERTICAL"]["FNOMIN"] == pytest.approx(N, rel=1e-10)
    back = read_tir(path)
    s = np.linspace(0.0, 1.0, 1001)
    # 10 significant digits written: the curves agree to ~1e-9 relative
    np.testing.assert_allclose(mu(s, back, N), mu(s, p, N), rtol=0, atol=1e-8)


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
                                              "severity")])
def test_bad_rules_name_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "r.yaml"
    path.write_text(text)
    with pytest.raises(RuleSetError, match=field):
        V.load_rules(path)
