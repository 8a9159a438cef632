"""An axle: two wheel stations (left, right) run together under one brake pedal.

An inspection lane tests both wheels of an axle at once: two roller sets, each a complete cell
(its own cell configuration and plant model, topics in its own namespace, by default
``/rbt/left`` and ``/rbt/right``), the wheels braked by one pedal. Each wheel has its own tire,
load and brake; the brakes differ (asymmetry), and each may have a disc ovality and a binding.

Scenario file: an ordinary scenario (the common timeline: motor, wheel, the pedal as the brake
profile at gain 1) plus an ``axle:`` section::

    scenario:
      name: axle_asymmetric
      duration_s: 9.0
      motor: {enabled_at_start: true}
      wheel: {present_at_start: false, events: [{t_s: 3.2, present: true}]}
      brake:
        start_s: 6.0                        # the pedal: torque of a wheel brake at gain 1
        profile: {type: ramp, from_nm: 0.0, to_nm: 2400.0, duration_s: 1.5}
      axle:
        left:
          brake_gain: 1.0                   # this wheel's torque = gain x pedal torque (>= 0)
          brake_delay_s: 0.0                # the brake acts this long after the pedal (>= 0)
          ovality: {amplitude: 0.0, phase_rad: 0.0}   # scenario.BrakeDisc
          binding_torque_nm: 0.0
          plant: {vehicle: {wheel_load_n: 4500.0}}    # plant-model overrides of this side (with_plant)
          cell: {wheel_load_n: 4500.0}                # cell-configuration overrides of this side
        right:
          brake_gain: 0.7

Every key of a side is optional (defaults: gain 1, no delay, no ovality, no binding, no
overrides); unknown keys are refused. The brake profile must be open-loop (a pedal is not a slip
controller). Both stations run on one time grid: their cells must have the same sample rate and
block size. The noise of the two stations is independent (:func:`station_seeds`).

:class:`AxleSimulator` steps two :class:`~rbt_sim_plant.core.simulator.PlantSimulator` instances
sample by sample in lockstep; :func:`simulate_axle` runs a finite scenario to its end.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml
from rbt_common.cell import CellConfig

from rbt_sim_plant.core.errors import ConfigError, ScenarioError, SimulationError
from rbt_sim_plant.core.params import PlantParams, with_plant
from rbt_sim_plant.core.scenario import (
    BrakeDisc,
    Scenario,
    brake_disc_from_dict,
    find_scenario,
    read_scenario_document,
    scenario_from_dict,
)
from rbt_sim_plant.core.simulator import BATCH_CHUNK_SAMPLES, PlantSimulator, SampleBlock, SimResult, concat_blocks

__all__ = [
    "DEFAULT_NAMESPACES",
    "SIDES",
    "AxleScenario",
    "AxleSide",
    "AxleSimulator",
    "axle_from_dict",
    "axle_record",
    "load_axle_scenario",
    "side_params",
    "side_scenario",
    "simulate_axle",
    "station_namespaces",
    "station_seeds",
]

SIDES = ("left", "right")
#: station namespaces under the default prefix /rbt
DEFAULT_NAMESPACES = {"left": "/rbt/left", "right": "/rbt/right"}
_SIDE_KEYS = ("brake_gain", "brake_delay_s", "ovality", "binding_torque_nm", "plant", "cell")
#: upper bound of a brake gain (a side braking 10x the pedal's nominal torque is a typo)
MAX_BRAKE_GAIN = 10.0
#: upper bound of a brake delay [s] (hydraulic lag is tens of milliseconds; seconds are a typo)
MAX_BRAKE_DELAY_S = 5.0


@dataclass(frozen=True)
class AxleSide:
    """One wheel of the axle: its brake relative to the pedal and its own plant and cell changes."""

    brake_gain: float = 1.0
    brake_delay_s: float = 0.0
    disc: BrakeDisc = field(default_factory=BrakeDisc)
    #: plant-model overrides (a nested mapping like the ``plant:`` section, rbt_sim_plant.core.params.with_plant)
    plant_overrides: Mapping[str, Any] = field(default_factory=dict)
    #: cell-configuration overrides (CellConfig field -> value), e.g. this wheel's load
    cell_overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        g = self.brake_gain
        if not (isinstance(g, int | float) and math.isfinite(g) and 0.0 <= g <= MAX_BRAKE_GAIN):
            raise ScenarioError(f"axle.<side>.brake_gain = {g!r}: allowed [0, {MAX_BRAKE_GAIN:g}]")
        d = self.brake_delay_s
        if not (isinstance(d, int | float) and math.isfinite(d) and 0.0 <= d <= MAX_BRAKE_DELAY_S):
            raise ScenarioError(f"axle.<side>.brake_delay_s = {d!r}: allowed [0, {MAX_BRAKE_DELAY_S:g}] s")


@dataclass(frozen=True)
class AxleScenario:
    """The common timeline and pedal (``scenario``) and the two wheels."""

    scenario: Scenario
    left: AxleSide
    right: AxleSide

    def side(self, name: str) -> AxleSide:
        if name not in SIDES:
            raise ScenarioError(f"axle side {name!r}: one of {list(SIDES)}")
        return self.left if name == "left" else self.right


def _side_from_dict(raw: object, name: str) -> AxleSide:
    where = f"axle.{name}"
    if raw is None:
        return AxleSide()
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where} = {raw!r}: must be a mapping")
    for k in raw:
        if k not in _SIDE_KEYS:
            raise ScenarioError(f"{where}.{k}: unknown key (known: {', '.join(_SIDE_KEYS)})")
    vals: dict[str, Any] = {}
    for k in ("brake_gain", "brake_delay_s"):
        if k in raw:
            v = raw[k]
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ScenarioError(f"{where}.{k} = {v!r}: must be a number")
            vals[k] = float(v)
    try:
        disc = brake_disc_from_dict({k: raw[k] for k in ("ovality", "binding_torque_nm") if k in raw})
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from exc
    for k in ("plant", "cell"):
        if k in raw and not isinstance(raw[k], dict):
            raise ScenarioError(f"{where}.{k} = {raw[k]!r}: must be a mapping of overrides")
    try:
        return AxleSide(disc=disc, plant_overrides=dict(raw.get("plant") or {}),
                        cell_overrides=dict(raw.get("cell") or {}), **vals)
    except ScenarioError as exc:
        raise ScenarioError(str(exc).replace("axle.<side>", where)) from exc


def axle_from_dict(doc: dict[str, Any], default_name: str = "axle") -> AxleScenario | None:
    """The axle scenario of a scenario document (None when it has no ``scenario.axle`` section)."""
    scenario = scenario_from_dict(doc, default_name)
    raw = doc["scenario"].get("axle")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ScenarioError(f"axle = {raw!r}: must be a mapping with left and right")
    for k in raw:
        if k not in SIDES:
            raise ScenarioError(f"axle.{k}: unknown key (known: left, right)")
    if scenario.brake.kind == "slip_hold":
        raise ScenarioError("axle: the brake profile is the pedal and must be open-loop (none, ramp, step, points, "
                            "segments), not slip_hold")
    if not scenario.brake_disc.ideal:
        raise ScenarioError("axle: give ovality and binding per side (axle.left / axle.right), not under brake:")
    return AxleScenario(scenario, _side_from_dict(raw.get("left"), "left"), _side_from_dict(raw.get("right"), "right"))


def load_axle_scenario(name_or_path: str) -> AxleScenario | None:
    """The axle scenario of a scenario file (found as by scenario.find_scenario); None without ``axle:``."""
    p = find_scenario(name_or_path)
    return axle_from_dict(read_scenario_document(p), default_name=p.stem)


def side_scenario(axle: AxleScenario, side: str) -> Scenario:
    """The scenario of one station: the pedal profile times the side's gain, starting the side's
    delay after the pedal, with the side's ovality and binding."""
    s = axle.scenario
    a = axle.side(side)
    b = s.brake
    profile = dataclasses.replace(b, points=tuple((t, y * a.brake_gain) for t, y in b.points))
    start = None if s.brake_start_s is None else s.brake_start_s + a.brake_delay_s
    return dataclasses.replace(s, name=f"{s.name}/{side}", brake=profile, brake_start_s=start, brake_disc=a.disc)


def side_params(params: PlantParams, side: AxleSide) -> PlantParams:
    """``params`` with the side's plant-model and cell-configuration overrides (validated like files)."""
    p = with_plant(params, side.plant_overrides) if side.plant_overrides else params
    if side.cell_overrides:
        known = {f.name for f in dataclasses.fields(CellConfig)}
        bad = sorted(set(side.cell_overrides) - known)
        if bad:
            raise ConfigError(f"axle side cell overrides: unknown cell keys {bad} (known: {', '.join(sorted(known))})")
        p = dataclasses.replace(p, cell=p.cell.replace(**dict(side.cell_overrides)))
    return p


def station_seeds(seed: int) -> tuple[int, int]:
    """Independent noise seeds of the left and right station for one axle seed."""
    a, b = np.random.SeedSequence(seed).generate_state(2, dtype=np.uint32).tolist()
    return int(a), int(b)


def station_namespaces(prefix: str = "/rbt") -> dict[str, str]:
    """``{"left": <prefix>/left, "right": <prefix>/right}``."""
    p = prefix.rstrip("/")
    return {side: f"{p}/{side}" for side in SIDES}


def axle_record(axle: AxleScenario, namespaces: Mapping[str, str] | None = None) -> str:
    """The axle as simulated, as YAML (a simulated bag's ``rbt.axle_yaml``: the brakes' truth)."""
    ns = dict(namespaces or DEFAULT_NAMESPACES)
    doc: dict[str, Any] = {"axle": {}}
    for side in SIDES:
        a = axle.side(side)
        doc["axle"][side] = {
            "namespace": ns[side], "brake_gain": a.brake_gain, "brake_delay_s": a.brake_delay_s,
            "ovality": {"amplitude": a.disc.ovality_amplitude, "phase_rad": a.disc.ovality_phase_rad},
            "binding_torque_nm": a.disc.binding_torque_nm,
            "plant": dict(a.plant_overrides), "cell": dict(a.cell_overrides)}
    s = axle.scenario
    doc["axle"]["pedal"] = {"start_s": s.brake_start_s, "kind": s.brake.kind,
                            "points": [[float(t), float(y)] for t, y in s.brake.points]}
    return str(yaml.safe_dump(doc, sort_keys=False))


class AxleSimulator:
    """Two stations stepped sample by sample on one time grid (see the module docstring)."""

    def __init__(self, params: Mapping[str, PlantParams], axle: AxleScenario, seed: int = 0) -> None:
        missing = [s for s in SIDES if s not in params]
        if missing:
            raise SimulationError(f"AxleSimulator needs the parameters of both sides (missing {missing})")
        cl, cr = params["left"].cell, params["right"].cell
        for key in ("sample_rate_hz", "block_size"):
            if getattr(cl, key) != getattr(cr, key):
                raise SimulationError(f"the two stations of an axle run on one time grid: cell.{key} differs "
                                      f"(left {getattr(cl, key)!r}, right {getattr(cr, key)!r})")
        self.axle = axle
        self.params = dict(params)
        seeds = dict(zip(SIDES, station_seeds(seed), strict=True))
        self.sims = {s: PlantSimulator(self.params[s], side_scenario(axle, s), seeds[s]) for s in SIDES}

    @property
    def sample_index(self) -> int:
        return self.sims["left"].sample_index

    @property
    def n_samples_total(self) -> int:
        return self.sims["left"].n_samples_total

    @property
    def done(self) -> bool:
        return self.sims["left"].done

    def advance(self, n_samples: int) -> dict[str, SampleBlock]:
        """The next ``n_samples`` samples of both stations (the same sample indices and times)."""
        return {s: self.sims[s].advance(n_samples) for s in SIDES}


def simulate_axle(params: Mapping[str, PlantParams], axle: AxleScenario, seed: int = 0) -> dict[str, SimResult]:
    """Run a finite axle scenario to its end: ``{"left": SimResult, "right": SimResult}``."""
    if axle.scenario.duration_s <= 0.0:
        raise SimulationError("simulate_axle() needs a scenario with duration_s > 0")
    sim = AxleSimulator(params, axle, seed)
    blocks: dict[str, list[SampleBlock]] = {s: [] for s in SIDES}
    total = sim.n_samples_total
    while not sim.done:
        for s, b in sim.advance(min(BATCH_CHUNK_SAMPLES, total - sim.sample_index)).items():
            blocks[s].append(b)
    return {s: concat_blocks(blocks[s], sim.params[s]) for s in SIDES}
