"""Verdicts by a configurable rule set (inspection rules differ by jurisdiction).

A rule set YAML (``--rules FILE``; the shipped default is ``DEFAULT_RULES``)::

    rule_set:
      name: eu_2014_45_m1
      efficiency_quantity: corrected      # corrected | uncorrected: which peak Fx/W is judged
      min_efficiency: 0.50                # service brake, per wheel Fx/W (M1: >= 50 %)
      imbalance:
        # a wheel below this fraction of the other on its axle -> that severity
        - {min_ratio: 0.70, severity: major}
        - {min_ratio: 0.50, severity: dangerous, steered_axle_only: true}
      steered_axle: true

Efficiency here is per wheel (peak Fx / W of that wheel): what a single roller station measures;
a vehicle-level efficiency needs every wheel and the vehicle mass, which a bag does not hold.
Imbalance ratio = lower / higher peak brake force of the left and right wheel of one axle
(EU/MOT form: "a wheel below 70 % of the other"); the German form (difference relative to the
higher value, "<= 25 %") is ``min_ratio: 0.75``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from rbt_estimator.fit.errors import RuleSetError

SEVERITIES = ("pass", "minor", "major", "dangerous")


@dataclass(frozen=True)
class ImbalanceRule:
    min_ratio: float
    severity: str
    steered_axle_only: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.min_ratio, int | float) and 0.0 < self.min_ratio <= 1.0):
            raise RuleSetError(f"imbalance.min_ratio = {self.min_ratio!r}: allowed (0, 1]")
        if self.severity not in SEVERITIES[1:]:
            raise RuleSetError(f"imbalance.severity = {self.severity!r}: allowed {list(SEVERITIES[1:])}")


@dataclass(frozen=True)
class RuleSet:
    name: str = "eu_2014_45_m1"
    efficiency_quantity: str = "corrected"
    min_efficiency: float = 0.50
    efficiency_severity: str = "major"
    imbalance: tuple[ImbalanceRule, ...] = field(default_factory=lambda: (
        ImbalanceRule(0.70, "major"), ImbalanceRule(0.50, "dangerous", steered_axle_only=True)))
    steered_axle: bool = True

    def __post_init__(self) -> None:
        if self.efficiency_quantity not in ("corrected", "uncorrected"):
            raise RuleSetError(f"efficiency_quantity = {self.efficiency_quantity!r}: allowed corrected | uncorrected")
        if not (isinstance(self.min_efficiency, int | float) and math.isfinite(self.min_efficiency)
                and 0.0 <= self.min_efficiency <= 3.0):
            raise RuleSetError(f"min_efficiency = {self.min_efficiency!r}: allowed [0, 3] (Fx/W)")
        if self.efficiency_severity not in SEVERITIES[1:]:
            raise RuleSetError(f"efficiency_severity = {self.efficiency_severity!r}: allowed {list(SEVERITIES[1:])}")


DEFAULT_RULES = RuleSet()


def rules_from_dict(d: dict[str, Any]) -> RuleSet:
    body = d.get("rule_set", d)
    if not isinstance(body, dict):
        raise RuleSetError(f"rule_set = {body!r}: must be a mapping")
    known = {"name", "efficiency_quantity", "min_efficiency", "efficiency_severity", "imbalance", "steered_axle"}
    for k in body:
        if k not in known:
            raise RuleSetError(f"rule_set.{k}: unknown key; known: {sorted(known)}")
    kw: dict[str, Any] = {k: v for k, v in body.items() if k != "imbalance"}
    if "imbalance" in body:
        rules = body["imbalance"]
        if not isinstance(rules, list):
            raise RuleSetError(f"imbalance = {rules!r}: must be a list of {{min_ratio, severity}}")
        try:
            kw["imbalance"] = tuple(ImbalanceRule(**r) for r in rules)
        except TypeError as exc:
            raise RuleSetError(f"imbalance: {exc}") from exc
    return RuleSet(**kw)


def load_rules(path: str | Path) -> RuleSet:
    try:
        doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise RuleSetError(f"cannot read rule set {path}: {exc}") from exc
    if not isinstance(doc, dict):
        raise RuleSetError(f"rule set {path}: not a mapping")
    return rules_from_dict(doc)


def _worst(a: str, b: str) -> str:
    return a if SEVERITIES.index(a) >= SEVERITIES.index(b) else b


#: severities of a test that was not judged ("incomplete": the test itself did not finish)
NO_VERDICT = "no verdict"
INCOMPLETE = "incomplete"


def efficiency_verdict(peak_efficiency: float | None, rules: RuleSet, source: str | None = None) -> dict[str, Any]:
    """Judge one value; a missing value is NO_VERDICT (never a pass)."""
    rule = f"efficiency >= {rules.min_efficiency:g} (Fx/W, {rules.efficiency_quantity})"
    if peak_efficiency is None or not math.isfinite(peak_efficiency):
        return {"rule": rule, "value": None, "severity": NO_VERDICT, "judged": False,
                "reason": f"no {rules.efficiency_quantity} efficiency"}
    ok = peak_efficiency >= rules.min_efficiency
    return {"rule": rule, "value": peak_efficiency, "value_source": source, "judged": True,
            "severity": "pass" if ok else rules.efficiency_severity}


def imbalance_verdict(left_force_n: float, right_force_n: float, rules: RuleSet) -> dict[str, Any]:
    hi = max(left_force_n, right_force_n)
    lo = min(left_force_n, right_force_n)
    ratio = lo / hi if hi > 0.0 else 0.0
    sev = "pass"
    hits = []
    for r in rules.imbalance:
        if r.steered_axle_only and not rules.steered_axle:
            continue
        if ratio < r.min_ratio:
            sev = _worst(sev, r.severity)
            hits.append(f"weaker wheel below {r.min_ratio:.0%} of the other")
    return {"rule": "imbalance (lower/higher brake force)", "value": ratio,
            "imbalance_percent": 100.0 * (1.0 - ratio), "severity": sev, "reasons": hits,
            "weaker": "left" if left_force_n < right_force_n else "right"}


def judge_test(t: dict[str, Any], rules: RuleSet, retainer_fitted: bool = False) -> dict[str, Any]:
    """The efficiency verdict of one test of the report (fit.pipeline's test dict).

    Not judged (severity INCOMPLETE or NO_VERDICT, with the reason): an incomplete test; no
    efficiency of the rule's quantity (e.g. corrected without a calibration); a tire with
    mu_p >= sin(beta) when no retainer held the vehicle (paper Eq. 23-24: the reading is not a
    valid brake test). Otherwise the efficiency is judged against the rule.
    """
    ident = {"test": t.get("key", t.get("id")), "test_id": t.get("id"), "bag": t.get("bag"),
             "station": t.get("station"), "side": t.get("side")}
    rule = f"efficiency >= {rules.min_efficiency:g} (Fx/W, {rules.efficiency_quantity})"
    if t.get("status") == INCOMPLETE:
        return {**ident, "rule": rule, "value": None, "severity": INCOMPLETE, "judged": False,
                "reason": f"incomplete test: {t.get('status_reason', '')}"}
    eff = (t.get("efficiency") or {}).get(rules.efficiency_quantity)
    if eff is None:  # a test dict without the efficiency block: its headline peak
        key = "peak_mu_corrected" if rules.efficiency_quantity == "corrected" else "peak_mu"
        eff = {"value": t.get(key), "source": key}
    peak_reached = bool((t.get("peak") or {}).get("mu_tire") is not None) if "peak" in t else True
    if t.get("mode") == "tire-modelling" and not peak_reached:
        return {**ident, "rule": rule, "value": None, "severity": NO_VERDICT, "judged": False,
                "reason": "tire-modelling test whose data never passed the tire's peak: the brake was held below "
                          "its limit (e.g. a slip hold), not a brake efficiency test"}
    v = efficiency_verdict(eff.get("value"), rules, eff.get("source"))
    if not v["judged"]:
        v["reason"] = eff.get("reason") or v["reason"]
    elif not peak_reached:
        v["note"] = ("the tire's peak was not reached: judged on what the brake delivered in this test "
                     "(its sustained maximum)")
    co = t.get("climb_out") or {}
    if co.get("retainer_required"):
        if retainer_fitted:
            v["note"] = "mu_p >= sin(beta): judged because a retainer held the vehicle (fit --retainer)"
        else:
            v = {"rule": rule, "value": v.get("value"), "value_source": v.get("value_source"),
                 "severity": NO_VERDICT, "judged": False,
                 "reason": (f"retainer required: {co.get('note', 'mu_p >= sin(beta)')} (Muthoriq et al. 2023, "
                            "Eq. 23-24); no retainer recorded: rerun with a retainer and fit --retainer")}
    return {**ident, **v}


def verdicts(tests: list[dict[str, Any]], rules: RuleSet, retainer_fitted: bool = False) -> dict[str, Any]:
    """Per-test efficiency (keyed by the test's unique key), per left/right pair imbalance, overall.

    ``overall`` is the worst severity judged when one fails; otherwise "pass" only when every test
    was judged; else NO_VERDICT with ``overall_reason`` (no test at all, or tests not judged).
    """
    per_test: dict[str, dict[str, Any]] = {}
    for i, t in enumerate(tests):
        k = str(t.get("key") or t.get("id") or f"test-{i + 1}")
        if k in per_test:  # keys are unique in a report; a hand-made list may repeat ids
            n = 2
            while f"{k}#{n}" in per_test:
                n += 1
            k = f"{k}#{n}"
        per_test[k] = judge_test(t, rules, retainer_fitted)
    keys = list(per_test)
    left = [(k, t) for k, t in zip(keys, tests, strict=True) if t.get("side") == "left"]
    right = [(k, t) for k, t in zip(keys, tests, strict=True) if t.get("side") == "right"]
    pairs = []
    for (lk, lt), (rk, rt) in zip(left, right, strict=False):
        lv, rv = per_test[lk], per_test[rk]
        if not (lv["judged"] and rv["judged"]):
            pairs.append({"left": lk, "right": rk, "severity": NO_VERDICT, "judged": False,
                          "reason": "both wheels must be judged for an imbalance verdict"})
            continue
        v = imbalance_verdict(lv["value"] * lt["wheel_load_n"], rv["value"] * rt["wheel_load_n"], rules)
        pairs.append({"left": lk, "right": rk, "judged": True, **v})
    judged = [v for v in [*per_test.values(), *pairs] if v.get("judged")]
    not_judged = [v for v in per_test.values() if not v.get("judged")]
    worst = "pass"
    for v in judged:
        worst = _worst(worst, v["severity"])
    if not tests:
        overall, why = NO_VERDICT, "no brake test in the bags: nothing was judged"
    elif worst != "pass":
        overall, why = worst, f"{sum(v['severity'] != 'pass' for v in judged)} judged value(s) fail"
        if not_judged:
            why += f"; {len(not_judged)} test(s) not judged"
    elif not_judged:
        overall = NO_VERDICT
        why = (f"{len(not_judged)} of {len(per_test)} test(s) not judged: "
               + "; ".join(f"{v['test']}: {v['reason']}" for v in not_judged))
    else:
        overall, why = "pass", f"every test judged ({len(per_test)}) passes"
    return {"rule_set": rules.name, "efficiency": per_test, "imbalance": pairs, "overall": overall,
            "overall_reason": why, "judged_tests": sum(1 for v in per_test.values() if v["judged"]),
            "not_judged_tests": len(not_judged), "retainer_fitted": retainer_fitted,
            "climb_out": [{"test": k, **(t.get("climb_out") or {})} for k, t in zip(keys, tests, strict=True)
                          if (t.get("climb_out") or {}).get("retainer_required")],
            "note": "per-wheel efficiency Fx/W; imbalance needs left and right stations (namespaces .../left, "
                    ".../right)" if not pairs else "per-wheel efficiency Fx/W"}
