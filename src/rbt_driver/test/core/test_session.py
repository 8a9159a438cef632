"""Session plan parsing and the bag-check arithmetic (hand-computed references)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rbt_driver.core.errors import SessionPlanError
from rbt_driver.core.session import braking_mask, index_gaps, load_plan, mu_errors, plan_from_dict
from rbt_driver.core.types import Mode

SHIPPED = Path(__file__).resolve().parents[2] / "config/session_paper.yaml"


def test_shipped_plan_is_the_issue_sequence() -> None:
    plan = load_plan(SHIPPED)
    assert [s.action for s in plan.steps] == ["wheel", "calibrate", "wheel", "test", "test", "test", "test", "test",
                                             "stop"]
    assert plan.steps[0].present is False and plan.steps[2].present is True
    # a commissioning test first: its braking data identify the drive inertia (docs/estimator.md)
    assert plan.test_ids == ["commissioning", "paper_100", "paper_25", "paper_2p5", "inspection"]
    modes = [s.mode for s in plan.steps if s.action == "test"]
    assert modes == [Mode.TIRE_MODELLING] * 4 + [Mode.INSPECTION]


@pytest.mark.parametrize(("doc", "match"), [
    ({}, "top-level 'session:'"),
    ({"session": {"steps": []}}, "non-empty list"),
    ({"session": {"steps": [{"action": "fly"}]}}, r"steps\[0\].action = 'fly'"),
    ({"session": {"steps": [{"action": "wheel"}]}}, r"present = None: must be true or false"),
    ({"session": {"steps": [{"action": "test", "id": "a", "brake": "x"}, {"action": "test", "id": "a",
                                                                       "brake": "x"}]}}, "unique"),
    ({"session": {"steps": [{"action": "test", "id": "a", "brake": "x", "mode": "race"}]}}, "mode = 'race'"),
    ({"session": {"steps": [{"action": "test", "id": "a"}]}}, "brake = ''"),
    ({"session": {"steps": [{"action": "test", "id": "a", "brake": "x", "stop_after_s": 0.0}]}},
     r"stop_after_s = 0.0: outside the allowed range \[0.1, 600\]"),
])
def test_bad_plans(doc: object, match: str) -> None:
    with pytest.raises(SessionPlanError, match=match):
        plan_from_dict(doc)


def test_mu_errors_on_matched_indices() -> None:
    est_i = np.array([0, 1, 2, 3, 5])
    mc = np.array([0.1, 0.2, 0.3, 0.4, 0.6])
    mu = np.array([0.0, 0.1, 0.2, 0.3, 0.5])
    tr_i = np.arange(6)
    true = np.array([0.1, 0.21, 0.28, 0.4, 9.0, 0.6])
    braking = np.array([False, True, True, True, True, True])
    e = mu_errors(est_i, mc, mu, truth_index=tr_i, mu_true=true, braking=braking)
    # samples 1, 2, 3, 5 (4 has no estimate, 0 is not braking): errors -0.01, 0.02, 0, 0
    assert e.samples == 4
    assert math.isclose(e.rms_corrected, math.sqrt((0.01**2 + 0.02**2) / 4), rel_tol=1e-12)
    assert math.isclose(e.max_corrected, 0.02, rel_tol=1e-9)
    assert math.isclose(e.max_uncorrected, 0.11, rel_tol=1e-9)
    none = mu_errors(est_i, mc, mu, truth_index=tr_i, mu_true=true, braking=np.zeros(6, dtype=bool))
    assert none.samples == 0 and math.isnan(none.rms_corrected)


def test_braking_mask_is_brake_on_rollers_turning_inside_a_test() -> None:
    t = np.arange(10) * 1_000_000
    tb = np.array([0, 5, 5, 5, 5, 5, 5, 0, 5, 5], dtype=float)
    wr = np.array([9, 9, 9, 0.05, 9, 9, 9, 9, 9, 9], dtype=float)
    m = braking_mask(t, tb, wr, [(1_000_000, 6_000_000), (9_000_000, 2**62)])
    assert m.tolist() == [False, True, True, False, True, True, False, False, False, True]


def test_index_gaps() -> None:
    assert index_gaps([0, 10, 20], [10, 10, 10]) == []
    assert index_gaps([0, 10, 40, 50], [10, 10, 10, 10]) == [(20, 40)]
    assert index_gaps([0, 0, 10], [10, 10, 10]) == []  # a duplicate is not a gap
