"""Estimator configuration: one frozen, validated dataclass, built from the shared parameter YAML."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from rbt_estimator.core.errors import ConfigError

# Table 1 of the paper with the model-notes readings (r_id = 0.25 r_w; Jm = 0.01 kg m^2, G = 24.67).
_PAPER_DRIVE_INERTIA_KG_M2 = 0.01 * 24.67**2
# Torque-speed slope of the paper's motor (Eq. 1: T = Tm - Cm w_m, Cm = 0.1137 N m s/rad) at the
# roller: Cm*G^2 (drivetrain viscous damping 0 in Table 1).
_PAPER_DRIVE_DAMPING_NM_S_RAD = 0.1137 * 24.67**2


@dataclass(frozen=True)
class FieldSpec:
    """Unit, description and allowed closed range of one config field (used for ROS descriptors)."""

    unit: str
    description: str
    low: float
    high: float


@dataclass(frozen=True)
class EstimatorConfig:
    """Tester geometry, sensor noise and estimator tuning. SI units throughout."""

    roller_radius_m: float = 0.12
    idler_radius_m: float = 0.09125
    lever_arm_m: float = 0.5
    wheel_load_n: float = 4675.0
    beta_rad: float = math.radians(58.2)
    drive_inertia_kg_m2: float = _PAPER_DRIVE_INERTIA_KG_M2
    drive_damping_nm_s_rad: float = _PAPER_DRIVE_DAMPING_NM_S_RAD
    load_cell_sigma_n: float = 5.0
    load_cell_range_n: float = 2500.0
    speed_sigma_rad_s: float = 0.05
    q_drive_nm2_s3: float = 1.0e5
    q_load_nm2_s: float = 1.5e3
    q_snap_rad2_s7: float = 1.0e5
    q_idler_jerk_rad2_s5: float = 1.0e4
    event_drive_sigma_nm: float = 1000.0
    event_alpha_sigma_rad_s2: float = 500.0
    event_rate_time_s: float = 1.0
    min_slip_speed_rad_s: float = 0.5
    sensor_timeout_s: float = 0.1
    max_bridged_gap_s: float = 0.05
    calib_window_s: float = 0.15
    calib_end_fit_half_width_s: float = 0.01
    calib_min_delta_omega_rad_s: float = 2.0
    calib_min_samples: float = 200
    calib_max_idler_speed_rad_s: float = 0.5
    calib_fit_offset: bool = True
    calib_fit_viscous: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool):
                continue
            spec = FIELD_SPECS[f.name]
            if not isinstance(value, int | float) or not math.isfinite(float(value)):
                raise ConfigError(f"{f.name} = {value!r} is not a finite number "
                                  f"(allowed [{spec.low}, {spec.high}] {spec.unit})")
            if not spec.low <= float(value) <= spec.high:
                raise ConfigError(f"{f.name} = {value!r} is outside the allowed range "
                                  f"[{spec.low}, {spec.high}] {spec.unit}")

    @property
    def normal_force_n(self) -> float:
        """N = W / cos(beta/2) (model-notes item 9)."""
        return self.wheel_load_n / math.cos(self.beta_rad / 2.0)

    @property
    def use_drive_model(self) -> bool:
        """Model-based acceleration filter when the drive inertia is known (> 0)."""
        return self.drive_inertia_kg_m2 > 0.0

    def digest(self) -> str:
        """Short text identifying the tester configuration (calibration provenance)."""
        return (f"r_r={self.roller_radius_m:g} m, r_id={self.idler_radius_m:g} m, "
                f"L={self.lever_arm_m:g} m, J_drive={self.drive_inertia_kg_m2:g} kg m^2")

    def replace(self, **changes: Any) -> EstimatorConfig:
        """A copy with some fields changed (validated)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return EstimatorConfig(**values)


FIELD_SPECS: dict[str, FieldSpec] = {
    "roller_radius_m": FieldSpec("m", "roller radius r_r", 0.01, 2.0),
    "idler_radius_m": FieldSpec("m", "idler radius r_id (Eq. 11)", 0.005, 2.0),
    "lever_arm_m": FieldSpec("m", "gearbox lever length L to the load cell", 0.01, 5.0),
    "wheel_load_n": FieldSpec("N", "wheel load W (mu = F/W)", 1.0, 1.0e6),
    "beta_rad": FieldSpec("rad", "angle between the roller contacts beta (N = W/cos(beta/2))", 0.0, 3.0),
    "drive_inertia_kg_m2": FieldSpec(
        "kg m^2", "motor+pinion inertia reflected to the roller (Jm*G^2); 0 = kinematic filter", 0.0, 1.0e4),
    "drive_damping_nm_s_rad": FieldSpec(
        "N m s/rad", "drive torque-speed slope at the roller (motor Cm*G^2 + drivetrain viscous; "
        "drive model T_drive = T0 - slope*omega; 0 = T_drive a free random walk)", 0.0, 1.0e6),
    "load_cell_sigma_n": FieldSpec("N", "load-cell noise, 1 sigma", 1e-6, 1.0e4),
    "load_cell_range_n": FieldSpec("N", "load-cell range: |F| at or above is saturated", 1.0, 1.0e7),
    "speed_sigma_rad_s": FieldSpec("rad/s", "noise of speed-only sensors (no counts), 1 sigma", 1e-9, 100.0),
    "q_drive_nm2_s3": FieldSpec("N^2 m^2/s^3", "spectral density of d2T_drive/dt2 (drive filter)", 1e-6, 1e14),
    "q_load_nm2_s": FieldSpec("N^2 m^2/s", "spectral density of d(L*F_l)/dt", 1e-6, 1e14),
    "q_snap_rad2_s7": FieldSpec("rad^2/s^7", "spectral density of the snap (kinematic filter)", 1e-6, 1e16),
    "q_idler_jerk_rad2_s5": FieldSpec("rad^2/s^5", "spectral density of the idler jerk", 1e-6, 1e16),
    "event_drive_sigma_nm": FieldSpec(
        "N m", "1 sigma of the drive-torque and load-cell-torque steps at a motor on/off event", 1e-3, 1e7),
    "event_alpha_sigma_rad_s2": FieldSpec(
        "rad/s^2", "kinematic filter: 1 sigma of the acceleration step at a motor on/off event", 1e-3, 1e7),
    "event_rate_time_s": FieldSpec(
        "s", "motor event: sigma of the step's rate = step sigma / this time", 1e-4, 10.0),
    "min_slip_speed_rad_s": FieldSpec("rad/s", "roller speed below which slip is not computed", 1e-6, 100.0),
    "sensor_timeout_s": FieldSpec("s", "a stream silent this long (in stream time) is dead", 1e-3, 60.0),
    "max_bridged_gap_s": FieldSpec("s", "longer roller gaps restart the filter", 0.0, 10.0),
    "calib_window_s": FieldSpec("s", "integration window of the Jc fit", 1e-3, 10.0),
    "calib_end_fit_half_width_s": FieldSpec("s", "half width of the local speed fit at window ends",
                                            1e-3, 1.0),
    "calib_min_delta_omega_rad_s": FieldSpec("rad/s", "minimum speed change of a usable spin-up", 0.0, 1e4),
    "calib_min_samples": FieldSpec("samples", "minimum samples of a usable spin-up", 10, 1e9),
    "calib_max_idler_speed_rad_s": FieldSpec("rad/s", "idler faster than this means a wheel is present",
                                             0.0, 1e4),
}


def _get(tree: Mapping[str, Any], dotted: str) -> Any:
    node: Any = tree
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


# YAML key (shared parameter file) -> config field
_YAML_KEYS = {
    "tester.roller_radius_m": "roller_radius_m",
    "tester.idler_radius_m": "idler_radius_m",
    "tester.lever_arm_m": "lever_arm_m",
    "tester.beta_rad": "beta_rad",
    "vehicle.wheel_load_n": "wheel_load_n",
}


def config_from_mapping(params: Mapping[str, Any], **overrides: Any) -> EstimatorConfig:
    """Build the config from a parameter tree (`/**: ros__parameters:` unwrapped or not).

    Reads the `tester.*` and `vehicle.*` keys shared with the simulator, the drive inertia from
    `motor.inertia_kg_m2` * `tester.gear_ratio`^2 when both exist, the drive's torque-speed slope from
    `motor.paper.viscous_nm_s_rad` * `tester.gear_ratio`^2 for the paper's motor (0 for another
    `motor.model`), the load-cell noise and range from
    `sensors.load_cell.*`, and any `estimator.<field>` key.
    """
    tree: Mapping[str, Any] = params
    for wrapper in ("/**", "ros__parameters"):
        inner = tree.get(wrapper) if isinstance(tree, Mapping) else None
        if isinstance(inner, Mapping):
            tree = inner
    values: dict[str, Any] = {}
    for key, name in _YAML_KEYS.items():
        v = _get(tree, key)
        if v is not None:
            values[name] = float(v)
    if "beta_rad" not in values:
        deg = _get(tree, "tester.beta_deg")
        if deg is not None:
            values["beta_rad"] = math.radians(float(deg))
    jm = _get(tree, "motor.inertia_kg_m2")
    ratio = _get(tree, "tester.gear_ratio")
    if jm is not None and ratio is not None:
        values["drive_inertia_kg_m2"] = float(jm) * float(ratio) ** 2
    model = _get(tree, "motor.model")
    cm = _get(tree, "motor.paper.viscous_nm_s_rad")
    if model is not None and str(model) != "paper":
        # Another motor (e.g. the Kloss induction motor): its torque-speed slope depends on the
        # operating point and is not derived here; the drive torque is then modelled as an unknown
        # slowly varying torque (b = 0) unless estimator.drive_damping_nm_s_rad gives the slope.
        values["drive_damping_nm_s_rad"] = 0.0
    elif cm is not None and ratio is not None:
        # the paper's motor T = Tm - Cm w_m (Eq. 1) seen at the roller: slope Cm G^2
        values["drive_damping_nm_s_rad"] = float(cm) * float(ratio) ** 2
    sigma = _get(tree, "sensors.load_cell.noise_sigma_n")
    if sigma is not None and float(sigma) > 0.0:
        values["load_cell_sigma_n"] = float(sigma)
    lo = _get(tree, "sensors.load_cell.range_min_n")
    hi = _get(tree, "sensors.load_cell.range_max_n")
    if lo is not None and hi is not None:
        values["load_cell_range_n"] = min(abs(float(lo)), abs(float(hi)))
    est = _get(tree, "estimator")
    if est is not None and not isinstance(est, Mapping):
        raise ConfigError(f"estimator = {est!r} must be a mapping of EstimatorConfig fields")
    if isinstance(est, Mapping):
        names = {f.name for f in fields(EstimatorConfig)}
        for k, v in est.items():
            if k not in names:  # a typo must not fall back to the default silently
                raise ConfigError(f"estimator.{k} = {v!r} is not an estimator parameter; known: {sorted(names)}")
            values[k] = v
    values.update(overrides)
    return EstimatorConfig(**values)


def load_config(path: str | Path, **overrides: Any) -> EstimatorConfig:
    """Read a parameter YAML file (see `config_from_mapping`)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read parameter file {path}: {exc}") from exc
    data = yaml.safe_load(text)
    if not isinstance(data, Mapping):
        raise ConfigError(f"parameter file {path} does not hold a mapping")
    return config_from_mapping(data, **overrides)
