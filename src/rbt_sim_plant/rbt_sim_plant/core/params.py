"""The simulator's parameters: the cell configuration plus the plant model.

Two files, two owners:

* the **cell configuration** (:class:`rbt_common.cell.CellConfig`, section ``cell:``): geometry,
  sensors and wheel load, what a commissioning engineer knows; every node reads it;
* the **plant model** (this module, section ``plant:``): what only the simulator knows, the
  physics the estimator has to identify from measured data. Files: ``config/plant/*.yaml``.

Plant-model file (a ROS parameter file; every key required unless marked)::

    /**:
      ros__parameters:
        plant:
          tester:                       # the tester's mechanics beyond its geometry
            roller_inertia_kg_m2        # J_r, each roller
            ring_gear_inertia_kg_m2     # J_ring
            idler_inertia_kg_m2         # J_id
            drivetrain_viscous_nm_s_rad # bearing loss at the roller axis
            coast_drag_nm               # optional (default 20): drag while the motor is off
          vehicle:
            wheel_load_n                # the TRUE wheel load (cell.wheel_load_n is what the tester is told)
            tire_radius_m               # r_w
            wheel_inertia_kg_m2         # J_w
            rolling_resistance_coeff    # f_r
          motor:
            model: paper | kloss
            inertia_kg_m2               # Jm
            paper: {torque_nm, viscous_nm_s_rad}                    # required when model is paper
            kloss: {rated_power_w, rated_speed_rad_s, synchronous_speed_rad_s,
                    breakdown_torque_ratio, breakdown_slip}         # required when model is kloss
          tire:
            model: julien | magic_formula | brush | burckhardt
            relaxation_length_m         # 0: the force follows the slip instantly
            <model>: {...}              # rbt_common.tire parameters of the selected model
          sensors:
            roller_encoder: {timing_jitter_s}
            idler_encoder: {timing_jitter_s}
            load_cell: {noise_sigma_n, bias_n}
            wheel_switch: {delay_s, publish_period_s}
          integrator: {substeps, method: bdf2 | euler, slip_speed_floor_m_s}

Strict: an unknown key, a missing key, a value of the wrong type or out of range raises
:class:`~rbt_common.errors.ConfigError` (:class:`~rbt_common.errors.ParameterError` for one
value) naming the dotted key; a key of the cell configuration (geometry, encoder resolution,
load-cell range and resolution, DAQ rate, block size) is refused as such. Nothing falls back to
the paper's values. The documented defaults, all "feature absent" values:

* the section of the motor law or tire model that is not selected may be given (it is
  validated, then unused) or left out;
* Magic Formula: only ``FNOMIN``, ``PCX1``, ``PDX1``, ``PEX1`` and ``PKX1`` are required; an
  absent coefficient takes its neutral value as in a .tir file (0 for the load, camber and shift
  coefficients, 1 for the scaling factors ``L*``).

:func:`load_params` reads a cell file and a plant file; :func:`params_from_dict` the combined
tree ``{cell: {...}, plant: {...}}`` (what :func:`params_to_tree` writes); the two records a bag
stores (``rbt.cell_yaml``, ``rbt.plant_yaml``) give the parameters back through
:func:`params_from_records`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

import yaml
from rbt_common.cell import SECTION as CELL_SECTION
from rbt_common.cell import CellConfig, cell_from_tree, load_cell
from rbt_common.errors import ConfigError, ParameterError
from rbt_common.fields import read_yaml_tree, spec, unwrap, validate
from rbt_common.tire import (
    BrushParams,
    BurckhardtParams,
    JulienParams,
    MagicFormulaParams,
    TireModelParams,
    tire_params_from_dict,
)

#: the section of a parameter file that holds the plant model
SECTION = "plant"

MOTOR_MODELS = ("kloss", "paper")
TIRE_MODELS: dict[str, type[Any]] = {
    "julien": JulienParams,
    "magic_formula": MagicFormulaParams,
    "brush": BrushParams,
    "burckhardt": BurckhardtParams,
}
INTEGRATOR_METHODS = ("bdf2", "euler")
#: Magic Formula coefficients a plant model must give (the others default to their neutral value)
MAGIC_FORMULA_REQUIRED = ("FNOMIN", "PCX1", "PDX1", "PEX1", "PKX1")

__all__ = [
    "MAGIC_FORMULA_REQUIRED",
    "PAPER_CELL",
    "PAPER_PLANT",
    "SECTION",
    "EncoderParams",
    "IntegratorParams",
    "KlossMotorParams",
    "LoadCellParams",
    "MotorParams",
    "PaperMotorParams",
    "PlantParams",
    "SensorParams",
    "TesterParams",
    "TireParams",
    "VehicleParams",
    "WheelSwitchParams",
    "load_params",
    "load_plant",
    "params_from_dict",
    "params_from_records",
    "params_to_tree",
    "plant_from_section",
    "plant_from_tree",
    "plant_to_yaml",
    "plant_tree",
    "shipped_cell_file",
    "shipped_plant_file",
    "with_plant",
]

_P = SECTION + "."


# ---------------------------------------------------------------------------------------------
# the plant model's sections
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TesterParams:
    """The tester's mechanics beyond the geometry of the cell configuration."""

    roller_inertia_kg_m2: float = spec("kg m^2", "J_r, each of the two rollers", 1e-3, 1e3)
    ring_gear_inertia_kg_m2: float = spec("kg m^2", "J_ring, ring gear on the roller axis", 0.0, 1e3)
    idler_inertia_kg_m2: float = spec("kg m^2", "J_id, idler (sensing roller)", 0.0, 1e2)
    drivetrain_viscous_nm_s_rad: float = spec("N m s/rad", "bearing loss c_d at the roller axis", 0.0, 1e4)
    #: optional key (a plant file may leave it out): the rollers' drag at the roller axis while the
    #: motor is switched off -- bearings, seals, the gear mesh and the motor's fan. With the motor on
    #: the motor law includes them (the paper's Tm - Cm w is the shaft characteristic, docs/model.md
    #: E5), so only a coasting drive feels it. The default, 20 N m (2.2 % of the paper motor's stall
    #: torque at the rollers, a gear's typical no-load loss), stops the paper's rollers from their
    #: no-load 12.6 rad/s in 12.6 / (20 / 9.91) = 6.2 s; 0 = the paper's frictionless coast.
    coast_drag_nm: float = spec("N m", "drag at the roller axis while the motor is off (coast-down)", 0.0, 1e4,
                                default=20.0)

    def __post_init__(self) -> None:
        validate(self, _P + "tester.")

    @property
    def inertia_jc_kg_m2(self) -> float:
        """Jc = J_ring + 2 J_r (paper Eq. 43)."""
        return self.ring_gear_inertia_kg_m2 + 2.0 * self.roller_inertia_kg_m2


@dataclass(frozen=True)
class VehicleParams:
    """The wheel on the rollers. ``wheel_load_n`` is the true load (not what the tester is told)."""

    wheel_load_n: float = spec("N", "true static wheel load W", 1.0, 1e6)
    tire_radius_m: float = spec("m", "rolling radius r_w", 0.05, 2.0)
    wheel_inertia_kg_m2: float = spec("kg m^2", "J_w, wheel with tire and brake disc", 1e-3, 1e3)
    rolling_resistance_coeff: float = spec("-", "f_r (T_rr = f_r W r_w)", 0.0, 0.5)

    def __post_init__(self) -> None:
        validate(self, _P + "vehicle.")


@dataclass(frozen=True)
class PaperMotorParams:
    """The paper's motor, Eq. 1: T = Tm - Cm * omega_m (Tm constant)."""

    torque_nm: float = spec("N m", "Tm, torque at standstill", 1e-3, 1e5)
    viscous_nm_s_rad: float = spec("N m s/rad", "Cm, torque-speed slope", 1e-6, 1e3)

    def __post_init__(self) -> None:
        validate(self, _P + "motor.paper.")


@dataclass(frozen=True)
class KlossMotorParams:
    """Induction motor, Kloss formula T = 2 T_b / (s/s_b + s_b/s), s = (w_sync - w)/w_sync.

    The breakdown slip is derived from the rated point when ``breakdown_slip`` is 0:
    s_b = s_r (k + sqrt(k^2 - 1)) with k = T_b / T_rated and T_rated = P_rated / w_rated.
    """

    rated_power_w: float = spec("W", "rated mechanical power", 1.0, 1e7)
    rated_speed_rad_s: float = spec("rad/s", "rated speed (below synchronous)", 1e-3, 1e4)
    synchronous_speed_rad_s: float = spec("rad/s", "synchronous speed", 1.0, 1e4)
    breakdown_torque_ratio: float = spec("-", "T_breakdown / T_rated", 1.0, 10.0)
    breakdown_slip: float = spec("-", "s_b (0: derived from the rated point)", 0.0, 1.0)

    def __post_init__(self) -> None:
        validate(self, _P + "motor.kloss.")
        if self.rated_speed_rad_s >= self.synchronous_speed_rad_s:
            raise ParameterError(_P + "motor.kloss.rated_speed_rad_s", self.rated_speed_rad_s,
                                 f"must be below plant.motor.kloss.synchronous_speed_rad_s = "
                                 f"{self.synchronous_speed_rad_s!r} rad/s (an induction motor slips)")

    @property
    def rated_torque_nm(self) -> float:
        return self.rated_power_w / self.rated_speed_rad_s

    @property
    def breakdown_torque_nm(self) -> float:
        return self.breakdown_torque_ratio * self.rated_torque_nm

    @property
    def breakdown_slip_effective(self) -> float:
        if self.breakdown_slip > 0.0:
            return self.breakdown_slip
        s_r = 1.0 - self.rated_speed_rad_s / self.synchronous_speed_rad_s
        k = self.breakdown_torque_ratio
        return s_r * (k + math.sqrt(k * k - 1.0))


@dataclass(frozen=True)
class MotorParams:
    """Motor inertia and law; exactly the selected law's parameters are held."""

    model: str
    inertia_kg_m2: float = spec("kg m^2", "Jm, motor rotor", 0.0, 100.0)
    paper: PaperMotorParams | None = None
    kloss: KlossMotorParams | None = None

    def __post_init__(self) -> None:
        if self.model not in MOTOR_MODELS:
            raise ParameterError(_P + "motor.model", self.model, f"must be one of {list(MOTOR_MODELS)}")
        validate(self, _P + "motor.")
        if getattr(self, self.model) is None:
            raise ConfigError(f"{_P}motor.{self.model}: missing (the parameters of the selected "
                              f"plant.motor.model = {self.model!r})")


@dataclass(frozen=True)
class TireParams:
    model: str
    curve: TireModelParams
    relaxation_length_m: float = spec("m", "relaxation length sigma (0: the force follows the slip)", 0.0, 5.0)

    def __post_init__(self) -> None:
        cls = TIRE_MODELS.get(self.model)
        if cls is None:
            raise ParameterError(_P + "tire.model", self.model, f"must be one of {sorted(TIRE_MODELS)}")
        validate(self, _P + "tire.")
        if not isinstance(self.curve, cls):
            raise ConfigError(f"{_P}tire.model = {self.model!r} but the curve is {type(self.curve).__name__}")


@dataclass(frozen=True)
class EncoderParams:
    """What the encoder adds to the ideal count (its resolution is the cell's)."""

    timing_jitter_s: float = spec("s", "1-sigma jitter of the sampling instant", 0.0, 1e-3)

    def __post_init__(self) -> None:
        validate(self, _P + "sensors.*_encoder.")


@dataclass(frozen=True)
class LoadCellParams:
    """What the load cell adds to the true force (its range, ADC step and low-pass are the cell's)."""

    noise_sigma_n: float = spec("N", "1-sigma Gaussian noise", 0.0, 1e4)
    bias_n: float = spec("N", "constant offset", -1e5, 1e5)

    def __post_init__(self) -> None:
        validate(self, _P + "sensors.load_cell.")


@dataclass(frozen=True)
class WheelSwitchParams:
    delay_s: float = spec("s", "the switch changes this long after the wheel arrives/leaves", 0.0, 10.0)
    publish_period_s: float = spec("s", "live node: periodic re-publication of the state", 1e-3, 60.0)

    def __post_init__(self) -> None:
        validate(self, _P + "sensors.wheel_switch.")


@dataclass(frozen=True)
class SensorParams:
    roller_encoder: EncoderParams
    idler_encoder: EncoderParams
    load_cell: LoadCellParams
    wheel_switch: WheelSwitchParams


@dataclass(frozen=True)
class IntegratorParams:
    """Fixed-step implicit integration (see simulator.py for the justification).

    substeps: internal steps per DAQ sample (h = T_s / substeps).
    method: "bdf2" (2nd order, L-stable-like damping of the stiff slip mode) or "euler" (backward).
    slip_speed_floor_m_s: denominator floor of the slip near standstill.
    """

    method: str
    substeps: int = spec("-", "internal steps per DAQ sample", 1, 1000, integer=True)
    slip_speed_floor_m_s: float = spec("m/s", "denominator floor of the slip", 1e-4, 5.0)

    def __post_init__(self) -> None:
        if self.method not in INTEGRATOR_METHODS:
            raise ParameterError(_P + "integrator.method", self.method, f"must be one of {list(INTEGRATOR_METHODS)}")
        validate(self, _P + "integrator.")


@dataclass(frozen=True)
class PlantParams:
    """Everything the simulator needs: the cell configuration and the plant model.

    Geometry, sensor resolution, DAQ rate and block size come from ``cell``; the rest is the plant
    model. Derived quantities are properties.
    """

    cell: CellConfig
    tester: TesterParams
    vehicle: VehicleParams
    motor: MotorParams
    tire: TireParams
    sensors: SensorParams
    integrator: IntegratorParams

    def __post_init__(self) -> None:
        if not isinstance(self.cell, CellConfig):
            raise ConfigError(f"PlantParams.cell must be a CellConfig, not {type(self.cell).__name__}")

    # --- derived quantities -------------------------------------------------------------------
    @property
    def beta_rad(self) -> float:
        """beta, the angle between the two roller contact normals (cell configuration)."""
        return self.cell.beta_rad

    @property
    def sample_period_s(self) -> float:
        return self.cell.sample_period_s

    @property
    def normal_force_n(self) -> float:
        """The true tire normal load N = W / cos(beta / 2) (paper Eq. 15) of the true W."""
        return self.vehicle.wheel_load_n / math.cos(self.beta_rad / 2.0)

    @property
    def inertia_jc_kg_m2(self) -> float:
        """Jc = J_ring + 2 J_r (Eq. 43): what the load cell sees through Eq. 38."""
        return self.tester.inertia_jc_kg_m2

    @property
    def roller_frame_inertia_kg_m2(self) -> float:
        """Jm G^2 + Jc: motor reflected through the gear plus ring gear and rollers."""
        return self.motor.inertia_kg_m2 * self.cell.gear_ratio**2 + self.inertia_jc_kg_m2

    @property
    def wheel_frame_inertia_kg_m2(self) -> float:
        """J_w + J_id (r_w / r_id)^2: the idler rolls on the tire without slip."""
        ratio = self.vehicle.tire_radius_m / self.cell.idler_radius_m
        return self.vehicle.wheel_inertia_kg_m2 + self.tester.idler_inertia_kg_m2 * ratio**2

    @property
    def rolling_resistance_torque_nm(self) -> float:
        """T_rr = f_r W r_w (34.13 N m for Table 1)."""
        v = self.vehicle
        return v.rolling_resistance_coeff * v.wheel_load_n * v.tire_radius_m

    @property
    def retainer_required(self) -> bool:
        """Eq. 23: the vehicle tends to move backwards (retainer needed) when mu_p >= sin(beta)."""
        return self.peak_mu >= math.sin(self.beta_rad)

    @property
    def peak_mu(self) -> float:
        """Peak tire-surface friction coefficient of the configured tire curve (numerically)."""
        import numpy as np  # local: keeps module import light
        from rbt_common.tire import mu

        s = np.linspace(0.0, 1.0, 20001)
        return float(np.max(mu(s, self.tire.curve, self.normal_force_n)))


# ---------------------------------------------------------------------------------------------
# reading the plant-model tree (strict)
# ---------------------------------------------------------------------------------------------
#: keys of the old combined layout that are the cell configuration's (plant-relative -> cell key)
_LEGACY_CELL_KEYS = {
    "tester.roller_radius_m": "roller_radius_m",
    "tester.idler_radius_m": "idler_radius_m",
    "tester.lever_arm_m": "lever_arm_m",
    "tester.beta_rad": "beta_rad",
    "tester.roller_centre_distance_m": "beta_rad",
    "tester.gear_ratio": "gear_ratio",
    "sensors.sample_rate_hz": "sample_rate_hz",
    "sensors.block_size": "block_size",
    "sensors.roller_encoder.counts_per_rev": "roller_encoder_counts_per_rev",
    "sensors.idler_encoder.counts_per_rev": "idler_encoder_counts_per_rev",
    "sensors.load_cell.range_min_n": "load_cell_range_min_n",
    "sensors.load_cell.range_max_n": "load_cell_range_max_n",
    "sensors.load_cell.resolution_n": "load_cell_resolution_n",
    "sensors.load_cell.lowpass_cutoff_hz": "load_cell_lowpass_cutoff_hz",
}
_CELL_FIELDS = frozenset(f.name for f in fields(CellConfig))
#: the one plant key that shares a name with a cell key: the true load against the tester's input
_NOT_CELL_KEYS = frozenset({"vehicle.wheel_load_n"})


def _refuse_key(rel: str, value: object) -> ConfigError:
    """The error for an unknown key ``plant.<rel>``: a cell key, the cell section, or a typo."""
    key = rel.rsplit(".", 1)[-1]
    cell_key = _LEGACY_CELL_KEYS.get(rel) or (key if key in _CELL_FIELDS and rel not in _NOT_CELL_KEYS else None)
    if cell_key is not None:
        return ConfigError(f"{_P}{rel}: a cell key, not part of the plant model (geometry, sensor resolution and "
                           "ranges, DAQ rate, block size and the wheel load the tester is told are the cell "
                           f"configuration: {CELL_SECTION}.{cell_key} in the cell file)")
    if key == CELL_SECTION:
        return ConfigError(f"{_P}{rel}: the cell configuration is not part of the plant model (pass the cell file "
                           "separately)")
    return ConfigError(f"{_P}{rel} = {value!r}: unknown key")


def _mapping(raw: object, rel: str) -> Mapping[str, Any]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{_P}{rel} = {raw!r}: must be a mapping")
    return raw


def _scalar(cls: type[Any], name: str, value: object, key: str) -> Any:
    """Type check of one value against the field ``name`` of ``cls`` (ranges: __post_init__)."""
    s = next(f for f in fields(cls) if f.name == name).metadata.get("spec")
    if s is None:  # a string choice (model, method)
        if not isinstance(value, str):
            raise ParameterError(key, value, "must be a string")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(key, value, "must be " + ("an integer" if s.integer else "a number"))
    if s.integer:
        if not isinstance(value, int):
            raise ParameterError(key, value, "must be an integer")
        return value
    return float(value)


def _section(cls: type[Any], raw: object, rel: str, *, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """The scalar keys of one section, every one required but those with a documented default
    (:attr:`TesterParams.coast_drag_nm`), unknown ones refused."""
    d = _mapping(raw, rel)
    names = [f.name for f in fields(cls) if f.name not in skip]
    for k, v in d.items():
        if k not in names and k not in skip:
            known = ", ".join(sorted([*names, *skip]))
            raise ConfigError(f"{_refuse_key(f'{rel}.{k}', v)} (known in {_P}{rel}: {known})")
    optional = {f.name for f in fields(cls) if f.default is not MISSING}  # documented defaults
    missing = [n for n in names if n not in d and n not in optional]
    if missing:
        raise ConfigError(f"{_P}{rel}: missing " + ", ".join(f"{_P}{rel}.{m}" for m in missing)
                          + " (every plant-model key is required)")
    return {n: _scalar(cls, n, d[n], f"{_P}{rel}.{n}") for n in names if n in d}


def _motor(raw: object) -> MotorParams:
    d = _mapping(raw, "motor")
    values = _section(MotorParams, {k: v for k, v in d.items() if k in ("model", "inertia_kg_m2")}, "motor",
                      skip=MOTOR_MODELS)
    for k, v in d.items():
        if k not in ("model", "inertia_kg_m2", *MOTOR_MODELS):
            raise ConfigError(f"{_refuse_key(f'motor.{k}', v)} (known in {_P}motor: inertia_kg_m2, kloss, "
                              "model, paper)")
    model = values["model"]
    if model not in MOTOR_MODELS:
        raise ParameterError(_P + "motor.model", model, f"must be one of {list(MOTOR_MODELS)}")
    laws: dict[str, Any] = {}
    for name, cls in (("paper", PaperMotorParams), ("kloss", KlossMotorParams)):
        if name in d:
            law = cls(**_section(cls, d[name], f"motor.{name}"))  # an unused law is validated too
            if name == model:
                laws[name] = law
        elif name == model:
            raise ConfigError(f"{_P}motor.{name}: missing (the parameters of the selected plant.motor.model = "
                              f"{model!r})")
    return MotorParams(model=model, inertia_kg_m2=values["inertia_kg_m2"], **laws)


def _tire_curve(model: str, raw: object) -> TireModelParams:
    rel = f"tire.{model}"
    d = dict(_mapping(raw, rel))
    cls = TIRE_MODELS[model]
    required = MAGIC_FORMULA_REQUIRED if cls is MagicFormulaParams else tuple(f.name for f in fields(cls))
    missing = [n for n in required if n not in d]
    if missing:
        raise ConfigError(f"{_P}{rel}: missing " + ", ".join(f"{_P}{rel}.{m}" for m in missing)
                          + (" (the other Magic Formula coefficients default to their neutral value)"
                             if cls is MagicFormulaParams else " (every tire parameter is required)"))
    return tire_params_from_dict(model, d, prefix=_P + "tire")


def _tire(raw: object) -> TireParams:
    d = _mapping(raw, "tire")
    head = {k: v for k, v in d.items() if k in ("model", "relaxation_length_m")}
    values = _section(TireParams, head, "tire", skip=("curve",))
    for k, v in d.items():
        if k not in ("model", "relaxation_length_m", *TIRE_MODELS):
            raise ConfigError(f"{_refuse_key(f'tire.{k}', v)} (known in {_P}tire: model, relaxation_length_m, "
                              + ", ".join(sorted(TIRE_MODELS)) + ")")
    model = values["model"]
    if model not in TIRE_MODELS:
        raise ParameterError(_P + "tire.model", model, f"must be one of {sorted(TIRE_MODELS)}")
    if model not in d:
        raise ConfigError(f"{_P}tire.{model}: missing (the parameters of the selected plant.tire.model = {model!r})")
    curve: TireModelParams | None = None
    for name in TIRE_MODELS:
        if name in d:
            c = _tire_curve(name, d[name])  # an unused model is validated too
            if name == model:
                curve = c
    assert curve is not None
    return TireParams(model=model, relaxation_length_m=values["relaxation_length_m"], curve=curve)


def _sensors(raw: object) -> SensorParams:
    d = _mapping(raw, "sensors")
    parts = {"roller_encoder": EncoderParams, "idler_encoder": EncoderParams, "load_cell": LoadCellParams,
             "wheel_switch": WheelSwitchParams}
    for k, v in d.items():
        if k not in parts:
            raise ConfigError(f"{_refuse_key(f'sensors.{k}', v)} (known in {_P}sensors: "
                              + ", ".join(sorted(parts)) + ")")
    missing = [k for k in parts if k not in d]
    if missing:
        raise ConfigError(f"{_P}sensors: missing " + ", ".join(f"{_P}sensors.{m}" for m in missing))
    built = {k: cls(**_section(cls, d[k], f"sensors.{k}")) for k, cls in parts.items()}
    return SensorParams(**built)


_SECTIONS = ("tester", "vehicle", "motor", "tire", "sensors", "integrator")


def plant_from_section(cell: CellConfig, raw: object) -> PlantParams:
    """:class:`PlantParams` from a cell configuration and the content of a ``plant:`` section."""
    d = _mapping(raw, "")  # message: "plant. = ...: must be a mapping"
    for k, v in d.items():
        if k not in _SECTIONS:
            raise ConfigError(f"{_refuse_key(k, v)} (known in {SECTION}: {', '.join(_SECTIONS)})")
    missing = [k for k in _SECTIONS if k not in d]
    if missing:
        raise ConfigError(f"{SECTION}: missing " + ", ".join(f"{_P}{m}" for m in missing)
                          + " (every plant-model section is required)")
    return PlantParams(
        cell=cell,
        tester=TesterParams(**_section(TesterParams, d["tester"], "tester")),
        vehicle=VehicleParams(**_section(VehicleParams, d["vehicle"], "vehicle")),
        motor=_motor(d["motor"]),
        tire=_tire(d["tire"]),
        sensors=_sensors(d["sensors"]),
        integrator=IntegratorParams(**_section(IntegratorParams, d["integrator"], "integrator")),
    )


def plant_from_tree(cell: CellConfig, tree: Mapping[str, Any]) -> PlantParams:
    """:class:`PlantParams` from a cell configuration and a plant-model parameter tree.

    The tree (``/**: ros__parameters:`` wrapped or not) must hold the ``plant`` section and
    nothing else: a ``cell`` section is refused (the cell configuration is its own file), and so
    are the sections of the old combined layout (``tester``, ``vehicle``, ... at the top).
    """
    t = unwrap(tree)
    for k in t:
        if k == SECTION:
            continue
        if k == CELL_SECTION:
            raise ConfigError(f"{CELL_SECTION}: a plant-model file must not hold the cell configuration (give the "
                              "cell file separately)")
        if k in _SECTIONS:
            raise ConfigError(f"{k}: a top-level section of the old combined layout; the plant model is now under "
                              f"'{SECTION}:' (geometry and sensors are the cell configuration's)")
        raise ConfigError(f"{k}: unknown section of a plant-model file (known: {SECTION})")
    if SECTION not in t:
        raise ConfigError(f"{SECTION}: section missing (a plant-model file holds '/**: ros__parameters: {SECTION}:')")
    return plant_from_section(cell, t[SECTION])


def load_plant(cell: CellConfig, path: str | Path) -> PlantParams:
    """Read a plant-model file for the given cell configuration (see :func:`plant_from_tree`)."""
    tree = read_yaml_tree(path)
    try:
        return plant_from_tree(cell, tree)
    except ConfigError as exc:
        if isinstance(exc, ParameterError):
            raise ParameterError(f"{path}: {exc.field}", exc.value, exc.allowed) from exc
        raise ConfigError(f"{path}: {exc}") from exc


def load_params(cell_path: str | Path, plant_path: str | Path) -> PlantParams:
    """The simulator's parameters from a cell file (``cell:``) and a plant-model file (``plant:``)."""
    return load_plant(load_cell(cell_path), plant_path)


def params_from_dict(tree: Mapping[str, Any]) -> PlantParams:
    """:class:`PlantParams` from the combined tree ``{cell: {...}, plant: {...}}`` (wrapped or not).

    Both sections are required and nothing else may be there (what :func:`params_to_tree` writes).
    """
    t = unwrap(tree)
    for k in t:
        if k not in (CELL_SECTION, SECTION):
            raise ConfigError(f"{k}: unknown section (the simulator's parameters are {CELL_SECTION} and {SECTION})")
    if CELL_SECTION not in t:
        raise ConfigError(f"{CELL_SECTION}: section missing (the cell configuration)")
    if SECTION not in t:
        raise ConfigError(f"{SECTION}: section missing (the plant model)")
    return plant_from_section(cell_from_tree({CELL_SECTION: t[CELL_SECTION]}), t[SECTION])


# ---------------------------------------------------------------------------------------------
# the shipped files
# ---------------------------------------------------------------------------------------------
#: the paper's tester: cell configuration (rbt_common) and plant model (this package)
PAPER_CELL = "paper_tester"
PAPER_PLANT = "paper_plant"


def _shipped(package: str, rel: str, source: Path) -> Path:
    try:  # ament_index is not ROS middleware: allowed in core, optional
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory(package)) / rel
        if p.is_file():
            return p
    except Exception:  # not installed: the source tree
        pass
    return source / rel


def shipped_cell_file(name: str = PAPER_CELL) -> Path:
    """``config/cells/<name>.yaml`` of rbt_common (installed share directory, else the source tree)."""
    return _shipped("rbt_common", f"config/cells/{name}.yaml", Path(__file__).resolve().parents[3] / "rbt_common")


def shipped_plant_file(name: str = PAPER_PLANT) -> Path:
    """``config/plant/<name>.yaml`` of this package (installed share directory, else the source tree)."""
    return _shipped("rbt_sim_plant", f"config/plant/{name}.yaml", Path(__file__).resolve().parents[2])


# ---------------------------------------------------------------------------------------------
# writing (every field, floats exact: the records round-trip)
# ---------------------------------------------------------------------------------------------
def _plain(obj: Any) -> Any:
    return asdict(obj) if is_dataclass(obj) and not isinstance(obj, type) else obj


def plant_tree(params: PlantParams) -> dict[str, Any]:
    """The content of the ``plant:`` section of ``params`` (nested plain dicts, every key)."""
    m = params.motor
    motor: dict[str, Any] = {"model": m.model, "inertia_kg_m2": m.inertia_kg_m2}
    for name in MOTOR_MODELS:
        law = getattr(m, name)
        if law is not None:
            motor[name] = _plain(law)
    t = params.tire
    return {
        "tester": _plain(params.tester),
        "vehicle": _plain(params.vehicle),
        "motor": motor,
        "tire": {"model": t.model, "relaxation_length_m": t.relaxation_length_m, t.model: _plain(t.curve)},
        "sensors": _plain(params.sensors),
        "integrator": _plain(params.integrator),
    }


def params_to_tree(params: PlantParams) -> dict[str, Any]:
    """``{cell: {...}, plant: {...}}``: :func:`params_from_dict` gives ``params`` back."""
    return {CELL_SECTION: params.cell.as_dict(), SECTION: plant_tree(params)}


def plant_to_yaml(params: PlantParams) -> str:
    """The plant model as a ROS parameter file (what bags record as ``rbt.plant_yaml``)."""
    return str(yaml.safe_dump({"/**": {"ros__parameters": {SECTION: plant_tree(params)}}}, sort_keys=False))


def params_from_records(cell_yaml: str, plant_yaml: str) -> PlantParams:
    """The parameters back from the two texts a bag records (``rbt.cell_yaml``, ``rbt.plant_yaml``)."""
    try:
        cell_doc = yaml.safe_load(cell_yaml)
        plant_doc = yaml.safe_load(plant_yaml)
    except yaml.YAMLError as exc:
        raise ConfigError(f"parameter record is not valid YAML: {exc}") from exc
    if not isinstance(cell_doc, Mapping) or not isinstance(plant_doc, Mapping):
        raise ConfigError("parameter records must each hold a mapping")
    return plant_from_tree(cell_from_tree(cell_doc), plant_doc)


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def with_plant(params: PlantParams, overrides: Mapping[str, Any]) -> PlantParams:
    """``params`` with some plant-model keys changed (a nested mapping like the ``plant:`` section).

    The result is validated like a file (e.g. ``{"sensors": {"load_cell": {"bias_n": 20.0}}}``;
    ``{"tire": {"model": "brush", "brush": {...}}}`` switches the tire model).
    """
    return plant_from_section(params.cell, _merge(plant_tree(params), overrides))
