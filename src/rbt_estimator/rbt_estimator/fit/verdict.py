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

An optional ``axle:`` section judges the axle measures of fit/axle.py (a bag with a ``left`` and a
``right`` station; docs/axle.md)::

      axle:
        brake: service                    # service | parking: which brake the rule set is for
        quantity: corrected               # corrected | uncorrected: which measures are judged
        max_imbalance:                    # |F_L - F_R| / max(F_L, F_R) at equal times over the ramp
          - {limit: 0.25, severity: major}          # German HU service brake: <= 25 %
        min_efficiency: 0.50              # (F_L + F_R) / (W_L + W_R); null: not judged
        efficiency_severity: major
        max_ovality: []                   # fluctuation 2 A / mean over a wheel revolution
        max_binding_fraction_of_w: []     # binding / W of that wheel

The top-level ``imbalance`` rules (``min_ratio``) judge the axle's peak ratio (lower / higher
brake force). With an ``axle:`` section and axle results, the axle verdicts replace the pairing
of left and right tests by their per-wheel efficiency. A value within 2 sigma of its limit is
judged on the value and flagged ``near_limit`` (its uncertainty could move it across).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rbt_common.errors import ConfigError
from rbt_common.fields import read_text_file, yaml_error_text

from rbt_estimator.fit.errors import RuleSetError

SEVERITIES = ("pass", "minor", "major", "dangerous")
AXLE_BRAKES = ("service", "parking")
#: a judged value within this many sigma of its limit is flagged near_limit
NEAR_LIMIT_SIGMAS = 2.0


def _number(v: object) -> bool:
    """A finite int or float (a bool is not a number)."""
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


@dataclass(frozen=True)
class ImbalanceRule:
    min_ratio: float
    severity: str
    steered_axle_only: bool = False

    def __post_init__(self) -> None:
        if not (_number(self.min_ratio) and 0.0 < self.min_ratio <= 1.0):
            raise RuleSetError(f"imbalance.min_ratio = {self.min_ratio!r}: allowed (0, 1]")
        if not isinstance(self.steered_axle_only, bool):
            raise RuleSetError(f"imbalance.steered_axle_only = {self.steered_axle_only!r}: must be true or false")
        if self.severity not in SEVERITIES[1:]:
            raise RuleSetError(f"imbalance.severity = {self.severity!r}: allowed {list(SEVERITIES[1:])}")


@dataclass(frozen=True)
class LimitRule:
    """A measure above ``limit`` (a fraction) has ``severity``."""

    limit: float
    severity: str

    def __post_init__(self) -> None:
        if not (_number(self.limit) and 0.0 <= self.limit <= 10.0):
            raise RuleSetError(f"axle limit = {self.limit!r}: allowed [0, 10] (a fraction)")
        if self.severity not in SEVERITIES[1:]:
            raise RuleSetError(f"axle severity = {self.severity!r}: allowed {list(SEVERITIES[1:])}")


@dataclass(frozen=True)
class AxleRules:
    """The ``axle:`` section of a rule set (see the module docstring)."""

    brake: str = "service"
    quantity: str = "corrected"
    max_imbalance: tuple[LimitRule, ...] = ()
    min_efficiency: float | None = None
    efficiency_severity: str = "major"
    max_ovality: tuple[LimitRule, ...] = ()
    max_binding_fraction_of_w: tuple[LimitRule, ...] = ()

    def __post_init__(self) -> None:
        if self.brake not in AXLE_BRAKES:
            raise RuleSetError(f"axle.brake = {self.brake!r}: allowed {list(AXLE_BRAKES)}")
        if self.quantity not in ("corrected", "uncorrected"):
            raise RuleSetError(f"axle.quantity = {self.quantity!r}: allowed corrected | uncorrected")
        e = self.min_efficiency
        if e is not None and not (_number(e) and 0.0 <= e <= 3.0):
            raise RuleSetError(f"axle.min_efficiency = {e!r}: allowed [0, 3] ((F_L + F_R)/(W_L + W_R)) or null")
        if self.efficiency_severity not in SEVERITIES[1:]:
            raise RuleSetError(f"axle.efficiency_severity = {self.efficiency_severity!r}: allowed "
                               f"{list(SEVERITIES[1:])}")


_AXLE_LISTS = ("max_imbalance", "max_ovality", "max_binding_fraction_of_w")


def axle_rules_from_dict(d: object) -> AxleRules:
    if not isinstance(d, dict):
        raise RuleSetError(f"axle = {d!r}: must be a mapping")
    known = {f for f in AxleRules.__dataclass_fields__}
    for k in d:
        if k not in known:
            raise RuleSetError(f"rule_set.axle.{k}: unknown key; known: {sorted(known)}")
    kw: dict[str, Any] = {k: v for k, v in d.items() if k not in _AXLE_LISTS}
    for k in _AXLE_LISTS:
        if k in d:
            rules = d[k] if d[k] is not None else []
            if not isinstance(rules, list):
                raise RuleSetError(f"axle.{k} = {rules!r}: must be a list of {{limit, severity}}")
            try:
                kw[k] = tuple(LimitRule(**r) for r in rules)
            except TypeError as exc:
                raise RuleSetError(f"axle.{k}: {exc}") from exc
    return AxleRules(**kw)


@dataclass(frozen=True)
class RuleSet:
    name: str = "eu_2014_45_m1"
    efficiency_quantity: str = "corrected"
    min_efficiency: float = 0.50
    efficiency_severity: str = "major"
    imbalance: tuple[ImbalanceRule, ...] = field(default_factory=lambda: (
        ImbalanceRule(0.70, "major"), ImbalanceRule(0.50, "dangerous", steered_axle_only=True)))
    steered_axle: bool = True
    #: the axle measures' rules (None: the axle measures are reported, only the peak ratio is judged)
    axle: AxleRules | None = None

    def __post_init__(self) -> None:
        if self.efficiency_quantity not in ("corrected", "uncorrected"):
            raise RuleSetError(f"efficiency_quantity = {self.efficiency_quantity!r}: allowed corrected | uncorrected")
        if not (_number(self.min_efficiency) and 0.0 <= self.min_efficiency <= 3.0):
            raise RuleSetError(f"min_efficiency = {self.min_efficiency!r}: allowed [0, 3] (Fx/W)")
        if not isinstance(self.steered_axle, bool):
            raise RuleSetError(f"steered_axle = {self.steered_axle!r}: must be true or false")
        if not isinstance(self.name, str):
            raise RuleSetError(f"name = {self.name!r}: must be a string")
        if self.efficiency_severity not in SEVERITIES[1:]:
            raise RuleSetError(f"efficiency_severity = {self.efficiency_severity!r}: allowed {list(SEVERITIES[1:])}")


DEFAULT_RULES = RuleSet()


def rules_from_dict(d: dict[str, Any]) -> RuleSet:
    body = d.get("rule_set", d)
    if not isinstance(body, dict):
        raise RuleSetError(f"rule_set = {body!r}: must be a mapping")
    known = {"name", "efficiency_quantity", "min_efficiency", "efficiency_severity", "imbalance", "steered_axle",
             "axle"}
    for k in body:
        if k not in known:
            raise RuleSetError(f"rule_set.{k}: unknown key; known: {sorted(known)}")
    kw: dict[str, Any] = {k: v for k, v in body.items() if k not in ("imbalance", "axle")}
    if body.get("axle") is not None:
        kw["axle"] = axle_rules_from_dict(body["axle"])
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
        doc = yaml.safe_load(read_text_file(path, "rule set"))
    except ConfigError as exc:
        raise RuleSetError(str(exc)) from exc
    except yaml.YAMLError as exc:
        raise RuleSetError(f"rule set {path} is not valid YAML: {yaml_error_text(exc)}") from exc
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


def _limit_row(measure: str, rule: str, value: float | None, sigma: float | None, *, rules: tuple[LimitRule, ...],
               why_none: str) -> dict[str, Any]:
    """One measure against its maximum limits (the worst exceeded severity)."""
    if value is None or not math.isfinite(value):
        return {"measure": measure, "rule": rule, "value": None, "sigma": sigma, "severity": NO_VERDICT,
                "judged": False, "reason": why_none}
    sev, limit_hit = "pass", None
    for r in rules:
        if value > r.limit and SEVERITIES.index(r.severity) > SEVERITIES.index(sev):
            sev, limit_hit = r.severity, r.limit
    near = [r.limit for r in rules if sigma is not None and abs(value - r.limit) < NEAR_LIMIT_SIGMAS * sigma]
    row: dict[str, Any] = {"measure": measure, "rule": rule, "value": value, "sigma": sigma, "severity": sev,
                           "judged": True, "limit_exceeded": limit_hit}
    if near:
        row["near_limit"] = near
    return row


def judge_axle(axle: dict[str, Any], rules: RuleSet) -> dict[str, Any]:
    """The verdict rows of one axle of fit/axle.py and their worst severity.

    Peak ratio: the top-level ``imbalance`` rules (min_ratio, steered_axle_only); the rest from the
    ``axle:`` section when the rule set has one (reported as not judged otherwise)."""
    ar = rules.axle or AxleRules()
    src = axle if ar.quantity == "corrected" else {**axle, **(axle.get("uncorrected") or {})}
    rows: list[dict[str, Any]] = []
    pr = src.get("peak_ratio") or {}
    ratio, s_ratio = pr.get("value"), pr.get("sigma")
    if not rules.imbalance:
        pass  # the rule set has no peak-ratio rule (e.g. HU judges the equal-time difference)
    elif ratio is None:
        rows.append({"measure": "peak_ratio", "rule": "weaker wheel / stronger wheel brake force", "value": None,
                     "severity": NO_VERDICT, "judged": False, "reason": pr.get("reason", "no peak ratio")})
    else:
        sev, hits, near = "pass", [], []
        for r in rules.imbalance:
            if r.steered_axle_only and not rules.steered_axle:
                continue
            if ratio < r.min_ratio:
                sev = _worst(sev, r.severity)
                hits.append(f"weaker wheel below {r.min_ratio:.0%} of the other")
            if s_ratio is not None and abs(ratio - r.min_ratio) < NEAR_LIMIT_SIGMAS * s_ratio:
                near.append(r.min_ratio)
        row = {"measure": "peak_ratio", "rule": "weaker / stronger brake force >= "
               + ", ".join(f"{r.min_ratio:g} ({r.severity})" for r in rules.imbalance), "value": ratio,
               "sigma": s_ratio, "imbalance_percent": 100.0 * (1.0 - ratio), "severity": sev, "judged": True,
               "reasons": hits, "weaker": pr.get("weaker")}
        if near:
            row["near_limit"] = near
        rows.append(row)
    if rules.axle is not None and ar.max_imbalance:
        imb = src.get("imbalance") or {}
        rows.append(_limit_row("imbalance", "max |F_L - F_R| / max(F_L, F_R) at equal times <= "
                               + ", ".join(f"{r.limit:g} ({r.severity})" for r in ar.max_imbalance),
                               imb.get("value"), imb.get("sigma"), rules=ar.max_imbalance,
                               why_none=imb.get("reason", "no imbalance")))
    if rules.axle is not None:
        eff = src.get("efficiency") or {}
        if ar.min_efficiency is not None:
            v, sg = eff.get("value"), eff.get("sigma")
            if v is None:
                rows.append({"measure": "efficiency", "rule": f"(F_L + F_R)/(W_L + W_R) >= {ar.min_efficiency:g}",
                             "value": None, "severity": NO_VERDICT, "judged": False,
                             "reason": eff.get("reason", "no efficiency")})
            else:
                row = {"measure": "efficiency", "rule": f"(F_L + F_R)/(W_L + W_R) >= {ar.min_efficiency:g} "
                       f"({ar.brake} brake)", "value": v, "sigma": sg, "judged": True,
                       "severity": "pass" if v >= ar.min_efficiency else ar.efficiency_severity}
                if sg is not None and abs(v - ar.min_efficiency) < NEAR_LIMIT_SIGMAS * sg:
                    row["near_limit"] = [ar.min_efficiency]
                rows.append(row)
        for side in ("left", "right"):
            wh = (axle.get("wheels") or {}).get(side) or {}
            ov = wh.get("ovality") or {}
            if ar.max_ovality:
                rows.append({**_limit_row("ovality", "fluctuation 2 A / mean over a wheel revolution <= "
                                          + ", ".join(f"{r.limit:g} ({r.severity})" for r in ar.max_ovality),
                                          ov.get("value"), ov.get("sigma"), rules=ar.max_ovality,
                                          why_none=ov.get("reason", "no ovality")), "side": side})
            if ar.max_binding_fraction_of_w:
                w = wh.get("wheel_load_n")
                b, sb = wh.get("binding_n"), wh.get("binding_sigma_n")
                frac = b / w if b is not None and w else None
                rows.append({**_limit_row("binding", "binding / W <= " + ", ".join(
                    f"{r.limit:g} ({r.severity})" for r in ar.max_binding_fraction_of_w), frac,
                    sb / w if sb is not None and w else None, rules=ar.max_binding_fraction_of_w,
                    why_none=wh.get("reason", "no binding")), "side": side})
    if not rows:
        return {"axle": axle.get("id"), "left": (axle.get("tests") or {}).get("left"),
                "right": (axle.get("tests") or {}).get("right"), "rows": [], "severity": NO_VERDICT,
                "judged": False, "quantity": ar.quantity, "brake": ar.brake, "rule": "axle measures (fit/axle.py)",
                "reason": f"the rule set {rules.name} has no axle rule (peak ratio, axle: section)"}
    judged = [row for row in rows if row.get("judged")]
    worst = "pass"
    for row in judged:
        worst = _worst(worst, row["severity"])
    all_judged = len(judged) == len(rows)
    severity = worst if worst != "pass" or all_judged else NO_VERDICT
    return {"axle": axle.get("id"), "left": (axle.get("tests") or {}).get("left"),
            "right": (axle.get("tests") or {}).get("right"), "rows": rows, "severity": severity,
            "judged": bool(judged) and (worst != "pass" or all_judged), "quantity": ar.quantity,
            "brake": ar.brake, "rule": "axle measures (fit/axle.py)",
            **({} if all_judged else {"reason": "; ".join(f"{row['measure']}: {row.get('reason')}" for row in rows
                                                           if not row.get("judged"))})}


def verdicts(tests: list[dict[str, Any]], rules: RuleSet, retainer_fitted: bool = False,
             axles: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Per-test efficiency (keyed by the test's unique key), per left/right pair imbalance, overall.

    ``overall`` is the worst severity judged when one fails; otherwise "pass" only when every test
    was judged; else NO_VERDICT with ``overall_reason`` (no test at all, or tests not judged).
    ``axles`` (fit/axle.py summaries): their verdicts (:func:`judge_axle`) replace the pairing of
    left and right tests by order.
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
    pairs = [judge_axle(a, rules) for a in axles] if axles else []
    for (lk, lt), (rk, rt) in ([] if axles else zip(left, right, strict=False)):
        lv, rv = per_test[lk], per_test[rk]
        if not (lv["judged"] and rv["judged"]):
            pairs.append({"left": lk, "right": rk, "severity": NO_VERDICT, "judged": False,
                          "reason": "both wheels must be judged for an imbalance verdict"})
            continue
        v = imbalance_verdict(lv["value"] * lt["wheel_load_n"], rv["value"] * rt["wheel_load_n"], rules)
        pairs.append({"left": lk, "right": rk, "judged": True, **v})
    judged = [v for v in [*per_test.values(), *pairs] if v.get("judged")]
    not_judged = [v for v in per_test.values() if not v.get("judged")]
    axles_not_judged = [v for v in pairs if axles and not v.get("judged")]
    worst = "pass"
    for v in judged:
        worst = _worst(worst, v["severity"])
    if not tests:
        overall, why = NO_VERDICT, "no brake test in the bags: nothing was judged"
    elif worst != "pass":
        overall, why = worst, f"{sum(v['severity'] != 'pass' for v in judged)} judged value(s) fail"
        if not_judged:
            why += f"; {len(not_judged)} test(s) not judged"
        if axles_not_judged:
            why += f"; {len(axles_not_judged)} axle(s) not judged"
    elif not_judged or axles_not_judged:
        overall = NO_VERDICT
        parts = []
        if not_judged:
            parts.append(f"{len(not_judged)} of {len(per_test)} test(s) not judged: "
                         + "; ".join(f"{v['test']}: {v['reason']}" for v in not_judged))
        if axles_not_judged:
            parts.append(f"{len(axles_not_judged)} axle(s) not judged: "
                         + "; ".join(f"{v['axle']}: {v.get('reason', '')}" for v in axles_not_judged))
        why = "; ".join(parts)
    else:
        overall, why = "pass", f"every test judged ({len(per_test)}) passes"
    return {"rule_set": rules.name, "efficiency": per_test, "imbalance": pairs, "axles": pairs if axles else [],
            "overall": overall,
            "overall_reason": why, "judged_tests": sum(1 for v in per_test.values() if v["judged"]),
            "not_judged_tests": len(not_judged), "retainer_fitted": retainer_fitted,
            "climb_out": [{"test": k, **(t.get("climb_out") or {})} for k, t in zip(keys, tests, strict=True)
                          if (t.get("climb_out") or {}).get("retainer_required")],
            "note": "per-wheel efficiency Fx/W; imbalance needs left and right stations (namespaces .../left, "
                    ".../right)" if not pairs else "per-wheel efficiency Fx/W"}
