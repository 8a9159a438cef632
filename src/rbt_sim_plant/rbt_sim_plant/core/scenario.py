"""Scenarios: the timeline of a simulated run (motor, wheel, brake input), read from YAML.

File format (all times in seconds from the scenario start)::

    scenario:
      name: paper_100
      description: free text
      duration_s: 4.0                     # 0: open-ended (live node runs until stopped); <= 3600
      time_offset_ns: 0                   # stamp of t = 0 (integer ns); see offline/simulate_cli
      initial: {roller_omega_rad_s: 0.0, wheel_omega_rad_s: 0.0}
      motor:
        enabled_at_start: true
        events: [{t_s: 3.0, enabled: false}]
      wheel:
        present_at_start: true
        events: [{t_s: 3.0, present: true, omega_rad_s: 0.0}]   # omega: wheel speed when placed
      brake:
        start_s: 2.0                      # profile time 0; null/absent: waits for start_brake()
        profile: {type: ramp, from_nm: 0.0, to_nm: 1800.0, duration_s: 0.5}
        ovality: {amplitude: 0.0, phase_rad: 0.0}   # optional: the disc's once-per-revolution fluctuation
        binding_torque_nm: 0.0            # optional: residual drag of the released brake

Brake profiles (times relative to ``start_s``; the torque before the start is 0):

* ``none``;
* ``ramp``  {from_nm, to_nm, duration_s}: linear, then held;
* ``step``  {torque_nm}: a step at the start, held;
* ``points`` {points: [[t_s, torque_nm], ...]}: piecewise linear, held after the last point;
* ``segments`` {segments: [{ramp: {to_nm, duration_s}} | {hold: {duration_s}} | {step: {to_nm}}]}:
  ramps, steps and holds in sequence (converted to points);
* ``slip_hold`` {target_slip, approach_rate_nm_s, kp_nm, ki_nm_s, max_torque_nm}: the brake
  torque rises at ``approach_rate_nm_s`` until the slip reaches ``target_slip``, then a PI
  controller on the true slip holds it (the paper's 25 % and 2.5 % cases; past the tire's peak the
  slip is open-loop unstable, docs/model.md E7, so holding it needs feedback).

The wheel brake's imperfections (:class:`BrakeDisc`, both absent by default): ``ovality``
makes the applied torque fluctuate once per wheel revolution, ``T = T_profile (1 + a sin(theta_w +
phase))`` with ``a = amplitude`` in [0, 1) and ``theta_w`` the wheel angle; ``binding_torque_nm``
is a drag the brake exerts with the pedal released, added to the applied torque (set-valued
friction like the brake itself). A two-wheel axle scenario (an ``axle:`` section) is read by
:mod:`rbt_sim_plant.core.axle`; this module ignores that section.

Every key is checked: an unknown key (a typo) is refused naming it and the known ones, a value
of the wrong type (a bool or a string where a number belongs) is refused, ``duration_s`` is bounded
by :data:`MAX_DURATION_S` (an hour: longer than any session on a tester; an offline bag of that
length is ~0.3 GB). Keys not written take the defaults shown above (0, true, absent); only
``duration_s``, the profile's ``type`` and the values each profile names without a default
(``ramp.duration_s``, ``ramp.to_nm``, ``step.torque_nm``, ``slip_hold.target_slip``) are required.

Scenarios are resolved by name from (in order) ``$RBT_SIM_SCENARIO_PATH`` (colon-separated),
the package share directory ``share/rbt_sim_plant/scenarios`` (ament index) and the source tree;
anything containing a ``/`` or ending in ``.yaml`` is taken as a path.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rbt_common.errors import ConfigError
from rbt_common.fields import read_text_file, yaml_error_text

from rbt_sim_plant.core.errors import ScenarioError

#: longest scenario [s] (0 = open-ended is allowed too): bounds an offline bag's size and run time
MAX_DURATION_S = 3600.0

#: libyaml's safe loader when PyYAML was built with it (same safe constructors, ~10x faster)
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

__all__ = [
    "MAX_DURATION_S",
    "BrakeDisc",
    "BrakeProfile",
    "MotorEvent",
    "Scenario",
    "SlipHoldParams",
    "WheelEvent",
    "brake_disc_from_dict",
    "find_scenario",
    "load_scenario",
    "read_scenario_document",
    "scenario_from_dict",
]


@dataclass(frozen=True)
class MotorEvent:
    """A scripted motor switch of the scenario at ``t_s`` [s] from the scenario start.

    A plant input in scenario time, not the estimator's ``rbt_common.blocks.MotorEvent`` (a clock
    stamp [ns] of a motor command): the live plant takes motor/command messages instead."""

    t_s: float
    enabled: bool


@dataclass(frozen=True)
class WheelEvent:
    t_s: float
    present: bool
    omega_rad_s: float = 0.0


@dataclass(frozen=True)
class SlipHoldParams:
    target_slip: float
    approach_rate_nm_s: float = 3600.0
    kp_nm: float = 10000.0  # N m per unit slip
    ki_nm_s: float = 500000.0  # N m per (unit slip * s)
    max_torque_nm: float = 5000.0

    def __post_init__(self) -> None:
        if not 0.0 < self.target_slip < 1.0:
            raise ScenarioError(f"brake.profile.target_slip = {self.target_slip!r}: allowed (0, 1)")
        for name in ("approach_rate_nm_s", "kp_nm", "ki_nm_s", "max_torque_nm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ScenarioError(f"brake.profile.{name} = {v!r}: must be > 0")


@dataclass(frozen=True)
class BrakeProfile:
    """Brake torque input. ``points`` for open-loop profiles, ``slip_hold`` for the controller."""

    kind: str = "none"  # "none" | "points" | "slip_hold"
    points: tuple[tuple[float, float], ...] = ()
    slip_hold: SlipHoldParams | None = None

    def open_loop_torque_nm(self, t_rel_s: float) -> float:
        """Open-loop torque at ``t_rel_s`` after the brake start (0 before it, held after the end)."""
        pts = self.points
        if self.kind != "points" or not pts or t_rel_s < 0.0:
            return 0.0
        if t_rel_s >= pts[-1][0]:
            return pts[-1][1]
        # linear search is fine: profiles have a handful of points
        for (t0, y0), (t1, y1) in itertools.pairwise(pts):
            if t_rel_s < t1:
                if t1 <= t0:
                    return y1
                return y0 + (y1 - y0) * (t_rel_s - t0) / (t1 - t0)
        return pts[-1][1]


@dataclass(frozen=True)
class BrakeDisc:
    """The wheel brake's imperfections: ovality (disc run-out, thickness variation) and binding.

    ``torque_nm(applied, theta)`` is what the brake exerts for the applied (pedal) torque at the
    wheel angle ``theta`` [rad]: ``applied (1 + a sin(theta + phase)) + binding``.
    """

    ovality_amplitude: float = 0.0  # a, fraction of the applied torque, [0, 1)
    ovality_phase_rad: float = 0.0  # phase of the fluctuation at wheel angle 0 [rad]
    binding_torque_nm: float = 0.0  # drag of the released brake [N m], >= 0

    def __post_init__(self) -> None:
        a = self.ovality_amplitude
        if not (isinstance(a, int | float) and math.isfinite(a) and 0.0 <= a < 1.0):
            raise ScenarioError(f"brake.ovality.amplitude = {a!r}: allowed [0, 1) (fraction of the applied torque)")
        if not (isinstance(self.ovality_phase_rad, int | float) and math.isfinite(self.ovality_phase_rad)):
            raise ScenarioError(f"brake.ovality.phase_rad = {self.ovality_phase_rad!r}: must be a finite number")
        b = self.binding_torque_nm
        if not (isinstance(b, int | float) and math.isfinite(b) and 0.0 <= b <= 1e5):
            raise ScenarioError(f"brake.binding_torque_nm = {b!r}: allowed [0, 1e5] N m")

    @property
    def ideal(self) -> bool:
        """No ovality and no binding (the torque is the applied torque)."""
        return self.ovality_amplitude == 0.0 and self.binding_torque_nm == 0.0

    def torque_nm(self, applied_nm: float, wheel_angle_rad: float) -> float:
        """The torque the brake exerts for ``applied_nm`` at the wheel angle ``wheel_angle_rad``."""
        a = self.ovality_amplitude
        if a == 0.0 or applied_nm == 0.0:
            return applied_nm + self.binding_torque_nm
        return applied_nm * (1.0 + a * math.sin(wheel_angle_rad + self.ovality_phase_rad)) + self.binding_torque_nm


def brake_disc_from_dict(brake: dict[str, Any]) -> BrakeDisc:
    """The :class:`BrakeDisc` of a scenario's ``brake:`` mapping (absent keys: no imperfection)."""
    ov = brake.get("ovality") or {}
    if not isinstance(ov, dict):
        raise ScenarioError(f"brake.ovality = {ov!r}: must be a mapping {{amplitude, phase_rad}}")
    for k in ov:
        if k not in ("amplitude", "phase_rad"):
            raise ScenarioError(f"brake.ovality.{k}: unknown key (amplitude, phase_rad)")
    return BrakeDisc(ovality_amplitude=_f(ov, "amplitude", 0.0, "brake.ovality"),
                     ovality_phase_rad=_f(ov, "phase_rad", 0.0, "brake.ovality"),
                     binding_torque_nm=_f(brake, "binding_torque_nm", 0.0, "brake"))


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    description: str = ""
    time_offset_ns: int = 0
    initial_roller_omega_rad_s: float = 0.0
    initial_wheel_omega_rad_s: float = 0.0
    motor_enabled_at_start: bool = True
    motor_events: tuple[MotorEvent, ...] = ()
    wheel_present_at_start: bool = True
    wheel_events: tuple[WheelEvent, ...] = ()
    brake_start_s: float | None = None
    brake: BrakeProfile = field(default_factory=BrakeProfile)
    brake_disc: BrakeDisc = field(default_factory=BrakeDisc)


def _f(d: dict[str, Any], key: str, default: float | None, where: str) -> float:
    v = d.get(key, default)
    if v is None and key not in d:
        raise ScenarioError(f"{where}.{key}: missing (a finite number)")
    return _num(v, f"{where}.{key}")


def _num(v: object, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise ScenarioError(f"{where} = {v!r}: must be a finite number")
    return float(v)


def _mapping(v: object, where: str, known: tuple[str, ...]) -> dict[str, Any]:
    """``v`` as a mapping whose keys are all in ``known`` (None/absent: empty)."""
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise ScenarioError(f"{where} = {v!r}: must be a mapping of {', '.join(known)}")
    for k in v:
        if k not in known:
            raise ScenarioError(f"{where}.{k}: unknown key (known: {', '.join(known)})")
    return v


def _events(raw: object, where: str, known: tuple[str, ...]) -> list[dict[str, Any]]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ScenarioError(f"{where} = {raw!r}: must be a list of mappings of {', '.join(known)}")
    return [_mapping(e, f"{where}[{i}]", known) for i, e in enumerate(raw)]


def _str(d: dict[str, Any], key: str, default: str, where: str) -> str:
    v = d.get(key, default)
    if not isinstance(v, str):
        raise ScenarioError(f"{where}.{key} = {v!r}: must be a string")
    return v


#: the keys of each brake profile type (``type`` included)
_PROFILE_KEYS: dict[str, tuple[str, ...]] = {
    "none": ("type",),
    "ramp": ("type", "from_nm", "to_nm", "duration_s"),
    "step": ("type", "torque_nm"),
    "points": ("type", "points"),
    "segments": ("type", "from_nm", "segments"),
    "slip_hold": ("type", "target_slip", "approach_rate_nm_s", "kp_nm", "ki_nm_s", "max_torque_nm"),
}
#: the keys of each segment of a ``segments`` profile
_SEGMENT_KEYS: dict[str, tuple[str, ...]] = {"ramp": ("to_nm", "duration_s"), "hold": ("duration_s",),
                                             "step": ("to_nm",)}


def _b(d: dict[str, Any], key: str, default: bool, where: str) -> bool:
    v = d.get(key, default)
    if not isinstance(v, bool):
        raise ScenarioError(f"{where}.{key} = {v!r}: must be true or false")
    return v


def _profile(d: dict[str, Any] | None) -> BrakeProfile:
    w = "brake.profile"
    if d is None:
        return BrakeProfile()
    if not isinstance(d, dict):
        raise ScenarioError(f"{w} = {d!r}: must be a mapping with a type ({', '.join(_PROFILE_KEYS)})")
    kind = d.get("type", "none")
    if not isinstance(kind, str) or kind not in _PROFILE_KEYS:
        raise ScenarioError(f"{w}.type = {kind!r}: one of {', '.join(_PROFILE_KEYS)}")
    _mapping(d, w, _PROFILE_KEYS[kind])
    if kind == "none":
        return BrakeProfile()
    if kind == "ramp":
        dur = _f(d, "duration_s", None, w)
        if dur < 0.0:
            raise ScenarioError(f"{w}.duration_s = {dur}: must be >= 0")
        return BrakeProfile("points", ((0.0, _f(d, "from_nm", 0.0, w)), (dur, _f(d, "to_nm", None, w))))
    if kind == "step":
        return BrakeProfile("points", ((0.0, _f(d, "torque_nm", None, w)),))
    if kind == "points":
        raw = d.get("points")
        if not isinstance(raw, list) or not raw:
            raise ScenarioError(f"{w}.points = {raw!r}: must be a non-empty list of [t_s, torque_nm]")
        pts: list[tuple[float, float]] = []
        for i, p in enumerate(raw):
            if not (isinstance(p, list | tuple) and len(p) == 2):
                raise ScenarioError(f"{w}.points[{i}] = {p!r}: must be [t_s, torque_nm]")
            t, y = _num(p[0], f"{w}.points[{i}][0]"), _num(p[1], f"{w}.points[{i}][1]")
            if pts and t < pts[-1][0]:
                raise ScenarioError(f"{w}.points[{i}] = {p!r}: times must not decrease")
            pts.append((t, y))
        return BrakeProfile("points", tuple(pts))
    if kind == "segments":
        segs = d.get("segments")
        if not isinstance(segs, list) or not segs:
            raise ScenarioError(f"{w}.segments = {segs!r}: must be a non-empty list")
        t, y = 0.0, _f(d, "from_nm", 0.0, w)
        pts = [(t, y)]
        for i, seg in enumerate(segs):
            where = f"{w}.segments[{i}]"
            if not isinstance(seg, dict) or len(seg) != 1:
                raise ScenarioError(f"{where} = {seg!r}: must be one of {{ramp: ...}}, {{hold: ...}}, {{step: ...}}")
            (what, args), = seg.items()
            if what not in _SEGMENT_KEYS:
                raise ScenarioError(f"{where}: unknown segment {what!r} (ramp, hold, step)")
            args = _mapping(args, f"{where}.{what}", _SEGMENT_KEYS[what])
            if what == "ramp":
                t += _f(args, "duration_s", None, where)
                y = _f(args, "to_nm", None, where)
            elif what == "hold":
                t += _f(args, "duration_s", None, where)
            elif what == "step":
                y = _f(args, "to_nm", None, where)
            else:
                raise ScenarioError(f"{where}: unknown segment {what!r} (ramp, hold, step)")
            pts.append((t, y))
        return BrakeProfile("points", tuple(pts))
    if kind == "slip_hold":
        sh = SlipHoldParams(
            target_slip=_f(d, "target_slip", None, w),
            approach_rate_nm_s=_f(d, "approach_rate_nm_s", 3600.0, w),
            kp_nm=_f(d, "kp_nm", 10000.0, w),
            ki_nm_s=_f(d, "ki_nm_s", 500000.0, w),
            max_torque_nm=_f(d, "max_torque_nm", 5000.0, w),
        )
        return BrakeProfile("slip_hold", (), sh)
    raise AssertionError(kind)  # every type of _PROFILE_KEYS is handled above


#: the keys of the ``scenario:`` mapping (``axle`` is read by rbt_sim_plant.core.axle)
_SCENARIO_KEYS = ("name", "description", "duration_s", "time_offset_ns", "initial", "motor", "wheel", "brake",
                  "axle")


def scenario_from_dict(doc: dict[str, Any], default_name: str = "scenario") -> Scenario:
    """Build a :class:`Scenario` from the mapping under the top-level ``scenario`` key."""
    if not isinstance(doc, dict) or not isinstance(doc.get("scenario"), dict):
        raise ScenarioError("a scenario file must have a top-level 'scenario:' mapping")
    s = _mapping(doc["scenario"], "scenario", _SCENARIO_KEYS)
    w = "scenario"
    duration = _f(s, "duration_s", None, w)
    if not 0.0 <= duration <= MAX_DURATION_S:
        raise ScenarioError(f"scenario.duration_s = {duration:g}: allowed [0, {MAX_DURATION_S:g}] s "
                            "(0 = open-ended, live node only)")
    initial = _mapping(s.get("initial"), "initial", ("roller_omega_rad_s", "wheel_omega_rad_s"))
    motor = _mapping(s.get("motor"), "motor", ("enabled_at_start", "events"))
    wheel = _mapping(s.get("wheel"), "wheel", ("present_at_start", "events"))
    brake = _mapping(s.get("brake"), "brake", ("start_s", "profile", "ovality", "binding_torque_nm"))
    offset = s.get("time_offset_ns", 0)
    if isinstance(offset, bool) or not isinstance(offset, int) or offset < 0:
        raise ScenarioError(f"scenario.time_offset_ns = {offset!r}: must be an integer >= 0")
    m_events = tuple(sorted(
        (MotorEvent(_f(e, "t_s", None, "motor.events[]"), _b(e, "enabled", True, "motor.events[]"))
         for e in _events(motor.get("events"), "motor.events", ("t_s", "enabled"))), key=lambda e: e.t_s))
    w_events = tuple(sorted(
        (WheelEvent(_f(e, "t_s", None, "wheel.events[]"), _b(e, "present", True, "wheel.events[]"),
                    _f(e, "omega_rad_s", 0.0, "wheel.events[]"))
         for e in _events(wheel.get("events"), "wheel.events", ("t_s", "present", "omega_rad_s"))),
        key=lambda e: e.t_s))
    start = brake.get("start_s")
    return Scenario(
        name=_str(s, "name", default_name, w),
        description=_str(s, "description", "", w),
        duration_s=duration,
        time_offset_ns=offset,
        initial_roller_omega_rad_s=_f(initial, "roller_omega_rad_s", 0.0, "initial"),
        initial_wheel_omega_rad_s=_f(initial, "wheel_omega_rad_s", 0.0, "initial"),
        motor_enabled_at_start=_b(motor, "enabled_at_start", True, "motor"),
        motor_events=m_events,
        wheel_present_at_start=_b(wheel, "present_at_start", True, "wheel"),
        wheel_events=w_events,
        brake_start_s=None if start is None else _f(brake, "start_s", None, "brake"),
        brake=_profile(brake.get("profile")),
        brake_disc=brake_disc_from_dict(brake),
    )


def _search_dirs() -> list[Path]:
    dirs = [Path(p) for p in os.environ.get("RBT_SIM_SCENARIO_PATH", "").split(":") if p]
    try:  # ament_index is not ROS middleware: allowed in core, optional
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("rbt_sim_plant")) / "scenarios")
    except Exception:
        pass
    dirs.append(Path(__file__).resolve().parents[2] / "scenarios")
    return dirs


def find_scenario(name_or_path: str) -> Path:
    """Resolve a scenario name (``paper_100``) or a path to an existing YAML file."""
    if "/" in name_or_path or name_or_path.endswith((".yaml", ".yml")):
        p = Path(name_or_path)
        if not p.is_file():
            raise ScenarioError(f"scenario file {name_or_path!r} does not exist")
        return p
    tried = []
    for d in _search_dirs():
        p = d / f"{name_or_path}.yaml"
        tried.append(str(p))
        if p.is_file():
            return p
    raise ScenarioError(f"scenario {name_or_path!r} not found; looked in: {', '.join(tried)}")


def read_scenario_document(p: Path) -> dict[str, Any]:
    """The YAML document of a scenario file: a mapping with a ``scenario:`` mapping (ScenarioError
    in one line otherwise: unreadable, not UTF-8 text, a YAML syntax error, another shape)."""
    try:
        doc = yaml.load(read_text_file(p, "scenario file"), Loader=_YAML_LOADER)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from exc
    except yaml.YAMLError as exc:
        raise ScenarioError(f"scenario {p} is not valid YAML: {yaml_error_text(exc)}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("scenario"), dict):
        raise ScenarioError(f"scenario {p}: a scenario file must have a top-level 'scenario:' mapping")
    for k in doc:
        if k != "scenario":
            raise ScenarioError(f"scenario {p}: {k}: unknown top-level key (only scenario:)")
    return doc


def load_scenario(name_or_path: str) -> Scenario:
    p = find_scenario(name_or_path)
    return scenario_from_dict(read_scenario_document(p), default_name=p.stem)
