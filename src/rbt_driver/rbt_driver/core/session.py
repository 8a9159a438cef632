"""A scripted test session (ROS-free): the plan file and the accuracy check of a recorded session.

Plan file (YAML)::

    session:
      name: paper_session
      description: free text
      steps:
        - {action: wheel, present: false}          # the simulated vehicle: wheel off / on the rollers
        - {action: calibrate, timeout_s: 20}       # no-wheel calibration run, waits for a valid Jc
        - {action: wheel, present: true}
        - {action: test, id: paper_100, mode: tire_modelling, brake: paper_100, stop_after_s: 3.0}
        - {action: test, id: insp, mode: inspection, brake: paper_100, stop_after_s: 3.0}
        - {action: stop}

A ``test`` step selects the brake profile of scenario ``brake`` in the simulated vehicle, asks the
driver for the test, applies the brake once the cell is TESTING and, unless an interlock has ended
the test first, requests a stop ``stop_after_s`` after the brake was applied.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from rbt_driver.core.errors import SessionPlanError
from rbt_driver.core.types import Mode

ACTIONS = ("wheel", "calibrate", "test", "stop")
MODES = {"inspection": Mode.INSPECTION, "tire_modelling": Mode.TIRE_MODELLING}


@dataclass(frozen=True)
class Step:
    action: str
    present: bool = True  # wheel
    timeout_s: float = 20.0  # calibrate / test: longest wait for the step's outcome
    test_id: str = ""
    mode: Mode = Mode.INSPECTION
    brake: str = ""  # scenario whose brake profile the vehicle applies
    stop_after_s: float = 3.0  # after the brake is applied


@dataclass(frozen=True)
class SessionPlan:
    name: str
    description: str
    steps: tuple[Step, ...]

    @property
    def test_ids(self) -> list[str]:
        return [s.test_id for s in self.steps if s.action == "test"]


def _num(d: Mapping[str, Any], key: str, default: float, where: str, *, low: float, high: float) -> float:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise SessionPlanError(f"{where}.{key} = {v!r}: must be a number in [{low:g}, {high:g}]")
    if not low <= float(v) <= high:
        raise SessionPlanError(f"{where}.{key} = {v!r}: outside the allowed range [{low:g}, {high:g}]")
    return float(v)


def plan_from_dict(doc: Any) -> SessionPlan:
    if not isinstance(doc, Mapping) or not isinstance(doc.get("session"), Mapping):
        raise SessionPlanError("a session plan needs a top-level 'session:' mapping")
    s = doc["session"]
    raw = s.get("steps")
    if not isinstance(raw, list) or not raw:
        raise SessionPlanError("session.steps must be a non-empty list")
    steps: list[Step] = []
    ids: set[str] = set()
    for i, d in enumerate(raw):
        where = f"session.steps[{i}]"
        if not isinstance(d, Mapping):
            raise SessionPlanError(f"{where} = {d!r}: must be a mapping with an 'action'")
        action = d.get("action")
        if action not in ACTIONS:
            raise SessionPlanError(f"{where}.action = {action!r}: one of {', '.join(ACTIONS)}")
        if action == "wheel":
            present = d.get("present")
            if not isinstance(present, bool):
                raise SessionPlanError(f"{where}.present = {present!r}: must be true or false")
            steps.append(Step("wheel", present=present))
        elif action == "calibrate":
            steps.append(Step("calibrate", timeout_s=_num(d, "timeout_s", 20.0, where, low=1.0, high=600.0)))
        elif action == "test":
            tid = d.get("id")
            if not isinstance(tid, str) or not tid or tid in ids:
                raise SessionPlanError(f"{where}.id = {tid!r}: must be a unique non-empty string")
            ids.add(tid)
            mode = d.get("mode", "inspection")
            if mode not in MODES:
                raise SessionPlanError(f"{where}.mode = {mode!r}: one of {', '.join(MODES)}")
            brake = d.get("brake", "")
            if not isinstance(brake, str) or not brake:
                raise SessionPlanError(f"{where}.brake = {brake!r}: the scenario whose brake profile is applied")
            steps.append(Step("test", test_id=tid, mode=MODES[mode], brake=brake,
                              stop_after_s=_num(d, "stop_after_s", 3.0, where, low=0.1, high=600.0),
                              timeout_s=_num(d, "timeout_s", 30.0, where, low=1.0, high=600.0)))
        else:
            steps.append(Step("stop"))
    return SessionPlan(str(s.get("name", "session")), str(s.get("description", "")), tuple(steps))


def load_plan(path: str | Path) -> SessionPlan:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise SessionPlanError(f"cannot read session plan {path}: {exc}") from exc
    return plan_from_dict(yaml.safe_load(text))


# ----------------------------------------------------------------------------- accuracy check
FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class MuErrors:
    """mu_corrected (and mu) against the truth mu = friction_force / W over the braking samples."""

    rms_corrected: float
    max_corrected: float
    rms_uncorrected: float
    max_uncorrected: float
    samples: int


def mu_errors(est_index: IntArray, mu_corrected: FloatArray, mu: FloatArray, *, truth_index: IntArray,
              mu_true: FloatArray, braking: npt.NDArray[np.bool_]) -> MuErrors:
    """Errors on the samples present in both streams (matched by sample index) where ``braking``.

    ``braking`` is per truth sample. Samples whose estimate is NaN count as missing estimates and
    make the result NaN (a live estimator must deliver every braking sample).
    """
    common, ie, it = np.intersect1d(est_index, truth_index, assume_unique=False, return_indices=True)
    del common
    sel = braking[it]
    ec = (mu_corrected[ie] - mu_true[it])[sel]
    eu = (mu[ie] - mu_true[it])[sel]
    if ec.shape[0] == 0:
        return MuErrors(math.nan, math.nan, math.nan, math.nan, 0)
    return MuErrors(float(np.sqrt(np.mean(ec**2))), float(np.max(np.abs(ec))), float(np.sqrt(np.mean(eu**2))),
                    float(np.max(np.abs(eu))), int(ec.shape[0]))


def braking_mask(t_ns: IntArray, brake_torque_nm: FloatArray, roller_omega_rad_s: FloatArray,
                 testing: Sequence[tuple[int, int]], min_omega_rad_s: float = 0.1) -> npt.NDArray[np.bool_]:
    """Braking phases of a session: brake torque applied, rollers turning, inside a TESTING interval.

    The estimator's braking phase (brake onset while the roller turns) restricted to the tests:
    after a cut-off the motor is off and the coast-down is not test data.
    """
    inside = np.zeros(t_ns.shape[0], dtype=bool)
    for a, b in testing:
        inside |= (t_ns >= a) & (t_ns < b)
    return inside & (brake_torque_nm > 0.0) & (roller_omega_rad_s > min_omega_rad_s)


def index_gaps(first_indices: Sequence[int], lengths: Sequence[int]) -> list[tuple[int, int]]:
    """Missing sample-index ranges [a, b) of a block stream (blocks in arrival order)."""
    gaps: list[tuple[int, int]] = []
    nxt: int | None = None
    for f, n in zip(first_indices, lengths, strict=True):
        if nxt is not None and f > nxt:
            gaps.append((nxt, f))
        nxt = f + n if nxt is None else max(nxt, f + n)
    return gaps
