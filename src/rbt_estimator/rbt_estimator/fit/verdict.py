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


def efficiency_verdict(peak_efficiency: float | None, rules: RuleSet) -> dict[str, Any]:
    if peak_efficiency is None or not math.isfinite(peak_efficiency):
        return {"rule": f"efficiency >= {rules.min_efficiency}", "value": None, "severity": "not judged",
                "reason": f"no {rules.efficiency_quantity} peak efficiency"}
    ok = peak_efficiency >= rules.min_efficiency
    return {"rule": f"efficiency >= {rules.min_efficiency:g} (Fx/W, {rules.efficiency_quantity})",
            "value": peak_efficiency, "severity": "pass" if ok else rules.efficiency_severity}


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


def verdicts(tests: list[dict[str, Any]], rules: RuleSet) -> dict[str, Any]:
    """Per-test efficiency and, where left and right tests exist, per-pair imbalance; overall worst."""
    key = "peak_mu_corrected" if rules.efficiency_quantity == "corrected" else "peak_mu"
    per_test = {t["id"]: efficiency_verdict(t.get(key), rules) for t in tests}
    left = [t for t in tests if t.get("side") == "left"]
    right = [t for t in tests if t.get("side") == "right"]
    pairs = []
    for lt, rt in zip(left, right, strict=False):
        lf, rf = lt.get(key), rt.get(key)
        if lf is None or rf is None:
            continue
        v = imbalance_verdict(lf * lt["wheel_load_n"], rf * rt["wheel_load_n"], rules)
        pairs.append({"left": lt["id"], "right": rt["id"], **v})
    overall = "pass"
    for v in [*per_test.values(), *pairs]:
        if v["severity"] in SEVERITIES:
            overall = _worst(overall, v["severity"])
    return {"rule_set": rules.name, "efficiency": per_test, "imbalance": pairs, "overall": overall,
            "note": "per-wheel efficiency Fx/W; imbalance needs left and right stations (namespaces .../left, "
                    ".../right)" if not pairs else "per-wheel efficiency Fx/W"}
