"""Plant parameters: frozen, validated dataclasses read from a ROS parameter YAML file.

File layout (``/**: ros__parameters:`` with nested keys; the estimator reads the same file)::

    /**:
      ros__parameters:
        tester:   {roller_radius_m, idler_radius_m, lever_arm_m, beta_rad | roller_centre_distance_m,
                   gear_ratio, motor... }
        vehicle:  {wheel_load_n, tire_radius_m, wheel_inertia_kg_m2, rolling_resistance_coeff}
        motor:    {model: paper | kloss, inertia_kg_m2, paper: {...}, kloss: {...}}
        tire:     {model: julien | magic_formula | brush | burckhardt, relaxation_length_m, <model>: {...}}
        sensors:  {sample_rate_hz, block_size, roller_encoder: {...}, idler_encoder: {...},
                   load_cell: {...}, wheel_switch: {...}}
        integrator: {substeps, method, slip_speed_floor_m_s}

Every value is validated at construction; a bad value raises
:class:`~rbt_sim_plant.core.errors.ParameterError` naming the dotted field, the value and the
allowed range. Unknown keys are errors too (a typo must not silently fall back to a default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml
from rbt_common.tire import JulienParams, TireModelParams, tire_params_from_dict

from rbt_sim_plant.core.errors import ParameterError

#: libyaml's safe loader when PyYAML was built with it (same safe constructors, ~10x faster)
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

#: given beta and beta from the roller geometry must agree this well (~0.06 deg) [rad]
BETA_CONSISTENCY_RAD = 1e-3

__all__ = [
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
    "params_from_dict",
]


def _num(field_name: str, value: object, lo: float, hi: float, *, lo_open: bool = False,
         hi_open: bool = False) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(float(value))
    if ok:
        v = float(value)  # type: ignore[arg-type]
        ok = (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ParameterError(field_name, value, f"allowed range {lb}{lo:g}, {hi:g}{rb}")


@dataclass(frozen=True)
class TesterParams:
    """The tester's mechanics (paper Table 1 with the readings of docs/model.md)."""

    roller_radius_m: float = 0.12
    idler_radius_m: float = 0.09125  # docs/model.md E2: r_id = 0.25 r_w
    lever_arm_m: float = 0.5
    beta_rad: float = math.radians(58.2)
    roller_centre_distance_m: float = 0.0  # 0: not given (beta_rad given directly)
    gear_ratio: float = 24.67  # G = r_ring / r_pin
    roller_inertia_kg_m2: float = 1.8  # J_r = 2 J_w, each roller
    ring_gear_inertia_kg_m2: float = 0.225  # J_ring = 0.25 J_w
    idler_inertia_kg_m2: float = 0.225  # J_id = 0.25 J_w
    drivetrain_viscous_nm_s_rad: float = 0.0  # extra bearing loss at the roller axis (not in the paper)

    def __post_init__(self) -> None:
        p = "tester."
        _num(p + "roller_radius_m", self.roller_radius_m, 0.01, 1.0)
        _num(p + "idler_radius_m", self.idler_radius_m, 0.005, 1.0)
        _num(p + "lever_arm_m", self.lever_arm_m, 0.01, 5.0)
        _num(p + "beta_rad", self.beta_rad, 0.0, math.pi, hi_open=True)
        _num(p + "roller_centre_distance_m", self.roller_centre_distance_m, 0.0, 5.0)
        _num(p + "gear_ratio", self.gear_ratio, 1.0, 1000.0)
        _num(p + "roller_inertia_kg_m2", self.roller_inertia_kg_m2, 0.0, 1000.0, lo_open=True)
        _num(p + "ring_gear_inertia_kg_m2", self.ring_gear_inertia_kg_m2, 0.0, 1000.0)
        _num(p + "idler_inertia_kg_m2", self.idler_inertia_kg_m2, 0.0, 100.0)
        _num(p + "drivetrain_viscous_nm_s_rad", self.drivetrain_viscous_nm_s_rad, 0.0, 1e4)

    @property
    def inertia_jc_kg_m2(self) -> float:
        """Jc = J_ring + 2 J_r (Eq. 43)."""
        return self.ring_gear_inertia_kg_m2 + 2.0 * self.roller_inertia_kg_m2


@dataclass(frozen=True)
class VehicleParams:
    wheel_load_n: float = 4675.0
    tire_radius_m: float = 0.365
    wheel_inertia_kg_m2: float = 0.9
    rolling_resistance_coeff: float = 0.02

    def __post_init__(self) -> None:
        p = "vehicle."
        _num(p + "wheel_load_n", self.wheel_load_n, 0.0, 1e6, lo_open=True)
        _num(p + "tire_radius_m", self.tire_radius_m, 0.05, 2.0)
        _num(p + "wheel_inertia_kg_m2", self.wheel_inertia_kg_m2, 0.0, 1000.0, lo_open=True)
        _num(p + "rolling_resistance_coeff", self.rolling_resistance_coeff, 0.0, 0.5)


@dataclass(frozen=True)
class PaperMotorParams:
    """The paper's motor, Eq. 1: T = Tm - Cm * omega_m (Tm constant)."""

    torque_nm: float = 35.7
    viscous_nm_s_rad: float = 0.1137

    def __post_init__(self) -> None:
        _num("motor.paper.torque_nm", self.torque_nm, 0.0, 1e5, lo_open=True)
        _num("motor.paper.viscous_nm_s_rad", self.viscous_nm_s_rad, 0.0, 1e3, lo_open=True)


@dataclass(frozen=True)
class KlossMotorParams:
    """Induction motor, Kloss formula T = 2 T_b / (s/s_b + s_b/s), s = (w_sync - w)/w_sync.

    The breakdown slip is derived from the rated point unless given (> 0):
    s_b = s_r (k + sqrt(k^2 - 1)) with k = T_b / T_rated and T_rated = P_rated / w_rated.
    """

    rated_power_w: float = 11000.0
    rated_speed_rad_s: float = 2945.0 * 2.0 * math.pi / 60.0  # 308.4 rad/s (docs/model.md E5)
    synchronous_speed_rad_s: float = 3000.0 * 2.0 * math.pi / 60.0
    breakdown_torque_ratio: float = 2.5
    breakdown_slip: float = 0.0  # 0: derived from the rated point

    def __post_init__(self) -> None:
        p = "motor.kloss."
        _num(p + "rated_power_w", self.rated_power_w, 0.0, 1e7, lo_open=True)
        _num(p + "synchronous_speed_rad_s", self.synchronous_speed_rad_s, 1.0, 1e4)
        _num(p + "rated_speed_rad_s", self.rated_speed_rad_s, 0.0, self.synchronous_speed_rad_s,
             lo_open=True, hi_open=True)
        _num(p + "breakdown_torque_ratio", self.breakdown_torque_ratio, 1.0, 10.0, lo_open=True)
        _num(p + "breakdown_slip", self.breakdown_slip, 0.0, 1.0)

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
    model: str = "paper"  # "paper" | "kloss"
    inertia_kg_m2: float = 0.01  # docs/model.md E1
    paper: PaperMotorParams = field(default_factory=PaperMotorParams)
    kloss: KlossMotorParams = field(default_factory=KlossMotorParams)

    def __post_init__(self) -> None:
        if self.model not in ("paper", "kloss"):
            raise ParameterError("motor.model", self.model, "one of ['kloss', 'paper']")
        _num("motor.inertia_kg_m2", self.inertia_kg_m2, 0.0, 100.0)


@dataclass(frozen=True)
class TireParams:
    model: str = "julien"
    relaxation_length_m: float = 0.0  # 0: no relaxation (force follows slip instantly)
    curve: TireModelParams = field(default_factory=JulienParams)

    def __post_init__(self) -> None:
        _num("tire.relaxation_length_m", self.relaxation_length_m, 0.0, 5.0)


@dataclass(frozen=True)
class EncoderParams:
    counts_per_rev: int = 4096
    timing_jitter_s: float = 0.0  # 1-sigma sampling-instant jitter

    def __post_init__(self) -> None:
        if isinstance(self.counts_per_rev, bool) or not isinstance(self.counts_per_rev, int) or not (
            1 <= self.counts_per_rev <= 2**24
        ):
            raise ParameterError("sensors.*_encoder.counts_per_rev", self.counts_per_rev,
                                 "integer in [1, 16777216]")
        _num("sensors.*_encoder.timing_jitter_s", self.timing_jitter_s, 0.0, 1e-3)


@dataclass(frozen=True)
class LoadCellParams:
    noise_sigma_n: float = 5.0
    bias_n: float = 0.0
    resolution_n: float = 0.1  # ADC step (LSB) [N]; 0: no quantisation
    range_min_n: float = -2500.0
    range_max_n: float = 2500.0
    lowpass_cutoff_hz: float = 0.0  # first-order sensor bandwidth; 0: none

    def __post_init__(self) -> None:
        p = "sensors.load_cell."
        _num(p + "noise_sigma_n", self.noise_sigma_n, 0.0, 1e4)
        _num(p + "bias_n", self.bias_n, -1e5, 1e5)
        _num(p + "resolution_n", self.resolution_n, 0.0, 1e3)
        _num(p + "range_min_n", self.range_min_n, -1e6, 1e6)
        _num(p + "range_max_n", self.range_max_n, self.range_min_n, 1e6, lo_open=True)
        _num(p + "lowpass_cutoff_hz", self.lowpass_cutoff_hz, 0.0, 1e5)


@dataclass(frozen=True)
class WheelSwitchParams:
    delay_s: float = 0.0  # switch closes/opens this long after the wheel arrives/leaves
    publish_period_s: float = 0.1  # live node: periodic re-publication of the state

    def __post_init__(self) -> None:
        _num("sensors.wheel_switch.delay_s", self.delay_s, 0.0, 10.0)
        _num("sensors.wheel_switch.publish_period_s", self.publish_period_s, 0.0, 60.0, lo_open=True)


@dataclass(frozen=True)
class SensorParams:
    sample_rate_hz: float = 1000.0
    block_size: int = 10
    roller_encoder: EncoderParams = field(default_factory=EncoderParams)
    idler_encoder: EncoderParams = field(default_factory=EncoderParams)
    load_cell: LoadCellParams = field(default_factory=LoadCellParams)
    wheel_switch: WheelSwitchParams = field(default_factory=WheelSwitchParams)

    def __post_init__(self) -> None:
        _num("sensors.sample_rate_hz", self.sample_rate_hz, 1.0, 1e5)
        if isinstance(self.block_size, bool) or not isinstance(self.block_size, int) or not (
            1 <= self.block_size <= 100000
        ):
            raise ParameterError("sensors.block_size", self.block_size, "integer in [1, 100000]")

    @property
    def sample_period_s(self) -> float:
        return 1.0 / self.sample_rate_hz


@dataclass(frozen=True)
class IntegratorParams:
    """Fixed-step implicit integration (see simulator.py for the justification).

    substeps: internal steps per DAQ sample (h = T_s / substeps).
    method: "bdf2" (2nd order, L-stable-like damping of the stiff slip mode) or "euler" (backward).
    slip_speed_floor_m_s: denominator floor of the slip near standstill.
    """

    substeps: int = 1
    method: str = "bdf2"
    slip_speed_floor_m_s: float = 0.05

    def __post_init__(self) -> None:
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) or not (
            1 <= self.substeps <= 1000
        ):
            raise ParameterError("integrator.substeps", self.substeps, "integer in [1, 1000]")
        if self.method not in ("bdf2", "euler"):
            raise ParameterError("integrator.method", self.method, "one of ['bdf2', 'euler']")
        _num("integrator.slip_speed_floor_m_s", self.slip_speed_floor_m_s, 0.0, 5.0, lo_open=True)


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant needs. Derived quantities as properties (estimator uses the same)."""

    tester: TesterParams = field(default_factory=TesterParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    motor: MotorParams = field(default_factory=MotorParams)
    tire: TireParams = field(default_factory=TireParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    integrator: IntegratorParams = field(default_factory=IntegratorParams)

    def __post_init__(self) -> None:
        t, v = self.tester, self.vehicle
        if t.roller_centre_distance_m > 0.0:
            s = t.roller_centre_distance_m / (2.0 * (t.roller_radius_m + v.tire_radius_m))
            if s >= 1.0:
                raise ParameterError(
                    "tester.roller_centre_distance_m", t.roller_centre_distance_m,
                    f"must be < 2 (r_r + r_w) = {2.0 * (t.roller_radius_m + v.tire_radius_m):g} m "
                    "(the wheel would fall between the rollers)")
        if t.beta_rad <= 0.0 and t.roller_centre_distance_m <= 0.0:
            raise ParameterError("tester.beta_rad", t.beta_rad,
                                 "must be > 0 (or give tester.roller_centre_distance_m > 0)")
        if t.beta_rad > 0.0 and t.roller_centre_distance_m > 0.0:
            geo = self.beta_from_geometry_rad
            if abs(geo - t.beta_rad) > BETA_CONSISTENCY_RAD:
                raise ParameterError(
                    "tester.beta_rad", t.beta_rad,
                    f"given together with tester.roller_centre_distance_m it must agree with the geometry "
                    f"beta = {geo:.6f} rad within {BETA_CONSISTENCY_RAD} rad (or give only one of them)")

    # --- derived quantities -------------------------------------------------------------------
    @property
    def beta_rad(self) -> float:
        """beta: the given tester.beta_rad, else 2 asin(d / (2 (r_r + r_w))) from the geometry."""
        t = self.tester
        return t.beta_rad if t.beta_rad > 0.0 else self.beta_from_geometry_rad

    @property
    def beta_from_geometry_rad(self) -> float:
        """beta computed from the roller centre distance (NaN if that distance is not given)."""
        t = self.tester
        if t.roller_centre_distance_m <= 0.0:
            return math.nan
        return 2.0 * math.asin(t.roller_centre_distance_m / (2.0 * (t.roller_radius_m + self.vehicle.tire_radius_m)))

    @property
    def normal_force_n(self) -> float:
        """N = W / cos(beta / 2) (Eq. 15)."""
        return self.vehicle.wheel_load_n / math.cos(self.beta_rad / 2.0)

    @property
    def inertia_jc_kg_m2(self) -> float:
        """Jc = J_ring + 2 J_r (Eq. 43): what the load cell sees through Eq. 38."""
        return self.tester.inertia_jc_kg_m2

    @property
    def roller_frame_inertia_kg_m2(self) -> float:
        """Jm G^2 + Jc: motor reflected through the gear plus ring gear and rollers."""
        return self.motor.inertia_kg_m2 * self.tester.gear_ratio**2 + self.inertia_jc_kg_m2

    @property
    def wheel_frame_inertia_kg_m2(self) -> float:
        """J_w + J_id (r_w / r_id)^2: the idler rolls on the tire without slip."""
        ratio = self.vehicle.tire_radius_m / self.tester.idler_radius_m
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
# building from dicts / YAML
# ---------------------------------------------------------------------------------------------
def _build(cls: type[Any], values: object, prefix: str) -> Any:
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise ParameterError(prefix, values, "must be a mapping")
    known = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        if key not in known:
            raise ParameterError(f"{prefix}.{key}", value, f"unknown key; known: {sorted(known)}")
        default = getattr(cls(), key)
        name = f"{prefix}.{key}"
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ParameterError(name, value, "must be true or false")
            kwargs[key] = value
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(name, value, "must be an integer")
            kwargs[key] = value
        elif isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(name, value, "must be a number")
            kwargs[key] = float(value)
        elif isinstance(default, str):
            if not isinstance(value, str):
                raise ParameterError(name, value, "must be a string")
            kwargs[key] = value
        else:
            kwargs[key] = _build(type(default), value, name)
    return cls(**kwargs)


#: Top-level sections of the shared parameter file that belong to other nodes (not checked here).
OTHER_NODES_SECTIONS = frozenset({"estimator", "driver", "recorder"})


def params_from_dict(d: dict[str, Any]) -> PlantParams:
    """Build :class:`PlantParams` from the nested mapping under ``ros__parameters``.

    The sections of other nodes (`OTHER_NODES_SECTIONS`) are ignored; any other unknown
    section, and any unknown key inside this package's sections, is an error (a typo)."""
    d = {k: v for k, v in d.items() if k not in OTHER_NODES_SECTIONS}
    known = {"tester", "vehicle", "motor", "tire", "sensors", "integrator"}
    for key in d:
        if key not in known:
            raise ParameterError(key, d[key], f"unknown section; known: {sorted(known)} "
                                 f"(ignored: {sorted(OTHER_NODES_SECTIONS)})")
    tire_d = dict(d.pop("tire", None) or {})
    model = tire_d.pop("model", "julien")
    if not isinstance(model, str):
        raise ParameterError("tire.model", model, "must be a string")
    relax = tire_d.pop("relaxation_length_m", 0.0)
    if isinstance(relax, bool) or not isinstance(relax, int | float):
        raise ParameterError("tire.relaxation_length_m", relax, "must be a number")
    model_values = tire_d.pop(model, None) or {}
    for key, value in tire_d.items():
        if key not in ("julien", "magic_formula", "brush", "burckhardt"):
            raise ParameterError(f"tire.{key}", value, "unknown key; known: model, relaxation_length_m, "
                                 "julien, magic_formula, brush, burckhardt")
    curve = tire_params_from_dict(model, dict(model_values))
    tire = TireParams(model=model, relaxation_length_m=float(relax), curve=curve)
    tester_d = d.get("tester")
    if isinstance(tester_d, dict) and "roller_centre_distance_m" in tester_d and "beta_rad" not in tester_d:
        tester_d = {**tester_d, "beta_rad": 0.0}  # beta from the geometry
    return PlantParams(
        tester=_build(TesterParams, tester_d, "tester"),
        vehicle=_build(VehicleParams, d.get("vehicle"), "vehicle"),
        motor=_build(MotorParams, d.get("motor"), "motor"),
        tire=tire,
        sensors=_build(SensorParams, d.get("sensors"), "sensors"),
        integrator=_build(IntegratorParams, d.get("integrator"), "integrator"),
    )


def ros_parameters_section(doc: object, source: str = "<yaml>") -> dict[str, Any]:
    """The ``ros__parameters`` mapping of a ROS parameter YAML document (``/**`` or one node key)."""
    if not isinstance(doc, dict) or not doc:
        raise ParameterError(source, doc, "must be a ROS parameter file: '/**: ros__parameters: {...}'")
    key = "/**" if "/**" in doc else next(iter(doc))
    node = doc[key]
    if not isinstance(node, dict) or "ros__parameters" not in node:
        raise ParameterError(f"{source}:{key}", node, "must contain 'ros__parameters'")
    section = node["ros__parameters"]
    if not isinstance(section, dict):
        raise ParameterError(f"{source}:{key}.ros__parameters", section, "must be a mapping")
    return section


def load_params(path: str | Path) -> PlantParams:
    """Read and validate a ROS parameter YAML file (``/**: ros__parameters:`` nested keys).

    Keys used by other packages are ignored only if they live outside the sections known here;
    inside a known section every key must be known.
    """
    p = Path(path)
    try:
        doc = yaml.load(p.read_text(encoding="utf-8"), Loader=_YAML_LOADER)
    except OSError as exc:
        raise ParameterError("params_file", str(p), f"cannot be read ({exc.strerror})") from exc
    section = ros_parameters_section(doc, str(p))
    mine = {k: v for k, v in section.items()
            if k in ("tester", "vehicle", "motor", "tire", "sensors", "integrator")}
    return params_from_dict(mine)
