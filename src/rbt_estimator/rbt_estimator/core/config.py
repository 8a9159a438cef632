"""Estimator configuration: what the filter uses, resolved from three sources and nothing else.

1. the **cell configuration** (:class:`rbt_common.cell.CellConfig`, section ``cell``): geometry,
   sensors and wheel load, every key required — never the paper's values by default;
2. the **tuning** (section ``estimator``; :class:`EstimatorTuning`): filter noise densities,
   thresholds and calibration windows, each with a documented default (a design decision of the
   filter, not a property of the plant);
3. the **calibration record** (:class:`~rbt_estimator.core.types.CalibrationRecord`): what the
   no-wheel spin-up and the braking tests identified — load-cell noise, the drive's acceleration
   characteristic and (from braking data) the drive-side inertia. See :func:`with_calibration`.

Nothing of the plant model (inertias, motor law, tire, noise, bias) is read: a parameter file that
also holds a ``plant`` section is fine, that section belongs to the simulator and is ignored here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from rbt_common.cell import CellConfig, cell_from_tree
from rbt_common.errors import ConfigError
from rbt_common.fields import FieldSpec, read_yaml_tree, section_values, spec, unwrap, validate

#: the section of a parameter file that holds the estimator's tuning
SECTION = "estimator"

__all__ = [
    "FIELD_SPECS",
    "SECTION",
    "EstimatorConfig",
    "EstimatorTuning",
    "config_from_cell",
    "config_from_mapping",
    "load_config",
    "tuning_from_tree",
]


@dataclass(frozen=True)
class EstimatorTuning:
    """Filter tuning and thresholds (section ``estimator``). Defaults are documented design choices."""

    load_cell_sigma_prior_n: float = spec(
        "N", "load-cell noise (1 sigma) assumed until a calibration has measured it at rest", 1e-6, 1.0e4,
        default=5.0)
    speed_sigma_rad_s: float = spec("rad/s", "noise of speed-only sensors (no counts), 1 sigma", 1e-9, 100.0,
                                    default=0.05)
    q_drive_nm2_s3: float = spec("N^2 m^2/s^3", "spectral density of d2T_drive/dt2 (drive filter)", 1e-6, 1e14,
                                 default=1.0e5)
    q_load_nm2_s: float = spec("N^2 m^2/s", "spectral density of d(L*F_l)/dt", 1e-6, 1e14, default=1.5e3)
    q_snap_rad2_s7: float = spec("rad^2/s^7", "spectral density of the snap (kinematic filter)", 1e-6, 1e16,
                                 default=1.0e5)
    q_idler_jerk_rad2_s5: float = spec("rad^2/s^5", "spectral density of the idler jerk", 1e-6, 1e16,
                                       default=1.0e4)
    event_drive_sigma_nm: float = spec(
        "N m", "1 sigma of the drive-torque and load-cell-torque steps at a motor on/off event", 1e-3, 1e7,
        default=1000.0)
    event_alpha_sigma_rad_s2: float = spec(
        "rad/s^2", "kinematic filter: 1 sigma of the acceleration step at a motor on/off event", 1e-3, 1e7,
        default=500.0)
    event_rate_time_s: float = spec("s", "motor event: sigma of the step's rate = step sigma / this time",
                                    1e-4, 10.0, default=1.0)
    min_slip_speed_rad_s: float = spec("rad/s", "roller speed below which slip is not computed", 1e-6, 100.0,
                                       default=0.5)
    sensor_timeout_s: float = spec("s", "a stream silent this long (in stream time) is dead", 1e-3, 60.0,
                                   default=0.1)
    max_bridged_gap_s: float = spec("s", "longer roller gaps restart the filter", 0.0, 10.0, default=0.05)
    transient_sigmas: float = spec(
        "-", "a load-cell innovation beyond this many of its sigmas marks a model transient (flag TRANSIENT)",
        1.0, 1.0e6, default=6.0)
    event_detect_sigmas: float = spec(
        "-", "a load-cell innovation beyond this many sigmas outside a known motor event is taken as an "
        "unannounced event (the filter re-converges as at a motor switch); 0 = off", 0.0, 1.0e6, default=20.0)
    transient_hold_s: float = spec("s", "samples stay flagged TRANSIENT this long after the last large "
                                   "innovation or a motor event (offline: also before)", 0.0, 10.0, default=0.01)
    event_hold_s: float = spec("s", "samples stay flagged TRANSIENT this long after a motor event (known or "
                               "detected): the filter's event transient rings ~15 ms", 0.0, 10.0, default=0.02)
    tare_min_rest_s: float = spec("s", "standstill needed before a motor switch-on to tare the load cell",
                                  0.0, 60.0, default=0.05)
    # 0.3 s: over the hold-out grid (2 motors x 2 testers x 2 sensor sets x 12 seeds) the errors
    # were within 1.8 sigma and smallest at 0.3 s; 0.15 s gave up to 4 sigma, 0.45 s up to 6 sigma
    calib_window_s: float = spec("s", "integration window of the Jc fit", 1e-3, 10.0, default=0.3)
    calib_end_fit_half_width_s: float = spec("s", "half width of the local speed fit at window ends", 1e-3, 1.0,
                                             default=0.01)
    calib_min_delta_omega_rad_s: float = spec("rad/s", "minimum speed change of a usable spin-up", 0.0, 1e4,
                                              default=2.0)
    calib_min_samples: float = spec("samples", "minimum samples of a usable spin-up", 10, 1e9, default=200)
    calib_max_idler_speed_rad_s: float = spec("rad/s", "idler faster than this means a wheel is present",
                                              0.0, 1e4, default=0.5)
    calib_fit_offset: bool = True
    calib_fit_viscous: bool = False

    def __post_init__(self) -> None:
        validate(self, SECTION + ".")


@dataclass(frozen=True, kw_only=True)
class EstimatorConfig(EstimatorTuning):
    """Resolved configuration of the filter (the tuning plus the following). SI units; see :func:`config_from_cell`.

    The geometry comes from the cell configuration; ``drive_inertia_kg_m2`` /
    ``drive_damping_nm_s_rad`` / ``load_cell_sigma_n`` from the calibration record (0 drive inertia
    = the kinematic filter, used until the drive has been identified).
    """

    roller_radius_m: float = spec("m", "roller radius r_r", 0.01, 2.0)
    idler_radius_m: float = spec("m", "idler radius r_id (Eq. 11)", 0.005, 2.0)
    lever_arm_m: float = spec("m", "gearbox lever length L to the load cell", 0.01, 5.0)
    wheel_load_n: float = spec("N", "wheel load W (mu = F/W)", 1.0, 1.0e6)
    beta_rad: float = spec("rad", "angle between the roller contacts beta (N = W/cos(beta/2))", 0.0, 3.0)
    load_cell_range_n: float = spec("N", "load-cell range: |F| at or above is saturated", 1.0, 1.0e7)
    load_cell_sigma_n: float = spec("N", "load-cell noise, 1 sigma (filter R)", 1e-6, 1.0e4)
    drive_inertia_kg_m2: float = spec(
        "kg m^2", "drive-side inertia (motor+pinion at the roller), identified; 0 = kinematic filter",
        0.0, 1.0e4, default=0.0)
    drive_damping_nm_s_rad: float = spec(
        "N m s/rad", "drive torque-speed slope at the roller, identified (T_drive = T0 - slope*omega)",
        0.0, 1.0e7, default=0.0)
    load_cell_lowpass_pole: float = spec(
        "-", "a of the load-cell amplifier's low-pass y_k = a*y_(k-1) + (1-a)*x_k (cell configuration; 0 = none)",
        0.0, 0.999999, default=0.0)
    tester_digest: str = ""

    def __post_init__(self) -> None:
        validate(self)  # the tuning fields too

    @property
    def normal_force_n(self) -> float:
        """N = W / cos(beta/2) (docs/model.md: the two normalisations of friction)."""
        return self.wheel_load_n / math.cos(self.beta_rad / 2.0)

    @property
    def use_drive_model(self) -> bool:
        """Model-based acceleration filter once the drive inertia is identified (> 0)."""
        return self.drive_inertia_kg_m2 > 0.0

    def digest(self) -> str:
        """Short text identifying the tester configuration (calibration provenance)."""
        return self.tester_digest or (f"r_r={self.roller_radius_m:g} m, r_id={self.idler_radius_m:g} m, "
                                      f"L={self.lever_arm_m:g} m")

    def replace(self, **changes: Any) -> EstimatorConfig:
        """A copy with some fields changed (validated)."""
        values = asdict(self)
        values.update(changes)
        return EstimatorConfig(**values)


def _field_specs() -> dict[str, FieldSpec]:
    out: dict[str, FieldSpec] = {}
    for cls in (EstimatorTuning,):
        for f in fields(cls):
            s = f.metadata.get("spec")
            if isinstance(s, FieldSpec):
                out[f.name] = s
    return out


#: unit, description and range of every tuning key (ROS parameter descriptors)
FIELD_SPECS: dict[str, FieldSpec] = _field_specs()


def tuning_from_tree(tree: Mapping[str, Any]) -> EstimatorTuning:
    """The ``estimator`` section of a parameter tree (absent: every default); unknown keys refused."""
    values = section_values(unwrap(tree), SECTION, EstimatorTuning, required=False)
    return EstimatorTuning(**values)


def config_from_cell(cell: CellConfig, tuning: EstimatorTuning | None = None, *,
                     drive_inertia_kg_m2: float = 0.0, drive_damping_nm_s_rad: float = 0.0,
                     load_cell_sigma_n: float | None = None) -> EstimatorConfig:
    """The filter's configuration for a cell (drive and noise as identified, else kinematic/prior)."""
    tv = asdict(tuning or EstimatorTuning())
    prior = tv["load_cell_sigma_prior_n"]
    return EstimatorConfig(
        roller_radius_m=cell.roller_radius_m, idler_radius_m=cell.idler_radius_m, lever_arm_m=cell.lever_arm_m,
        wheel_load_n=cell.wheel_load_n, beta_rad=cell.beta_rad, load_cell_range_n=cell.load_cell_range_n,
        load_cell_sigma_n=prior if load_cell_sigma_n is None else load_cell_sigma_n,
        drive_inertia_kg_m2=drive_inertia_kg_m2, drive_damping_nm_s_rad=drive_damping_nm_s_rad,
        load_cell_lowpass_pole=cell.load_cell_lowpass_pole, tester_digest=cell.digest(), **tv)


def config_from_mapping(tree: Mapping[str, Any], **overrides: Any) -> EstimatorConfig:
    """Cell configuration (required) + tuning of one parameter tree; ``overrides`` replace fields."""
    cell = cell_from_tree(tree)
    cfg = config_from_cell(cell, tuning_from_tree(tree))
    return cfg.replace(**overrides) if overrides else cfg


def load_config(path: str | Path, **overrides: Any) -> EstimatorConfig:
    """Read a parameter file holding a ``cell`` section (and optionally ``estimator``)."""
    tree = read_yaml_tree(path)
    try:
        return config_from_mapping(tree, **overrides)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
