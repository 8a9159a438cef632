"""The cell configuration: what a commissioning engineer knows of a roller brake tester.

Geometry (roller and idler radii, lever arm, the angle beta between the two roller contacts, gear
ratio), sensors (encoder counts per revolution, load-cell range and resolution, DAQ rate and block
size) and the wheel load the tester divides by. Nothing here describes the plant's physics
(inertias, motor law, tire, noise, bias): those the estimator identifies from measured data, and
only the simulator knows them (its plant model, a separate file).

Every key is required: a cell configuration never falls back to the paper's tester. The estimator,
the controller and the fitter read only this (plus their own tuning sections); the simulator reads
it and its plant model.

YAML (a ROS parameter file; every node and offline tool reads the same file)::

    /**:
      ros__parameters:
        cell:
          roller_radius_m: 0.12
          idler_radius_m: 0.09125
          lever_arm_m: 0.5
          beta_rad: 1.0157816246606999
          gear_ratio: 24.67
          wheel_load_n: 4675.0
          sample_rate_hz: 1000.0
          block_size: 10
          roller_encoder_counts_per_rev: 4096
          idler_encoder_counts_per_rev: 4096
          load_cell_range_min_n: -2500.0
          load_cell_range_max_n: 2500.0
          load_cell_resolution_n: 0.1
          load_cell_lowpass_cutoff_hz: 0.0
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from rbt_common.errors import ConfigError
from rbt_common.fields import read_yaml_tree, section_values, spec, unwrap, validate

#: the section of a parameter file that holds the cell configuration
SECTION = "cell"

__all__ = ["SECTION", "CellConfig", "cell_from_tree", "cell_to_yaml", "load_cell"]


@dataclass(frozen=True)
class CellConfig:
    """Geometry, sensors and wheel load of one tester station. SI units; every field required."""

    roller_radius_m: float = spec("m", "roller radius r_r", 0.01, 2.0)
    idler_radius_m: float = spec("m", "idler (sensing roller) radius r_id", 0.005, 2.0)
    lever_arm_m: float = spec("m", "gearbox lever length L from the roller axis to the load cell", 0.01, 5.0)
    beta_rad: float = spec("rad", "angle between the two roller contact normals beta (N = W / cos(beta/2))",
                           0.01, 3.0)
    gear_ratio: float = spec("-", "gear ratio G = ring gear / pinion (motor turns per roller turn)", 1.0, 1000.0)
    wheel_load_n: float = spec("N", "static wheel load W the tester divides by (axle scale or operator)",
                               1.0, 1.0e6)
    sample_rate_hz: float = spec("Hz", "DAQ sample rate of every sensor stream", 1.0, 1.0e5)
    block_size: int = spec("samples", "samples per published block", 1, 10000, integer=True)
    roller_encoder_counts_per_rev: int = spec("counts/rev", "roller encoder resolution", 1, 10**7, integer=True)
    idler_encoder_counts_per_rev: int = spec("counts/rev", "idler encoder resolution", 1, 10**7, integer=True)
    load_cell_range_min_n: float = spec("N", "lowest force the load-cell amplifier reports", -1.0e7, 0.0)
    load_cell_range_max_n: float = spec("N", "highest force the load-cell amplifier reports", 0.0, 1.0e7)
    load_cell_resolution_n: float = spec("N", "load-cell ADC step (0 = continuous)", 0.0, 1.0e4)
    load_cell_lowpass_cutoff_hz: float = spec(
        "Hz", "first-order low-pass of the load-cell amplifier / DAQ as configured (0 = none)", 0.0, 1.0e5)

    def __post_init__(self) -> None:
        validate(self, SECTION + ".")
        if self.load_cell_range_min_n >= self.load_cell_range_max_n:
            raise ConfigError(f"cell.load_cell_range_min_n = {self.load_cell_range_min_n!r} must be below "
                              f"cell.load_cell_range_max_n = {self.load_cell_range_max_n!r}")

    @property
    def normal_force_n(self) -> float:
        """Tire normal load N = W / cos(beta/2) (docs/model.md, the two normalisations)."""
        return self.wheel_load_n / math.cos(self.beta_rad / 2.0)

    @property
    def sample_period_s(self) -> float:
        return 1.0 / self.sample_rate_hz

    @property
    def load_cell_range_n(self) -> float:
        """Symmetric saturation bound: |F| at or above is saturated."""
        return min(abs(self.load_cell_range_min_n), abs(self.load_cell_range_max_n))

    @property
    def roller_count_rad(self) -> float:
        """Roller angle per encoder count [rad]."""
        return 2.0 * math.pi / self.roller_encoder_counts_per_rev

    @property
    def idler_count_rad(self) -> float:
        return 2.0 * math.pi / self.idler_encoder_counts_per_rev

    @property
    def load_cell_lowpass_pole(self) -> float:
        """a of the amplifier's discrete low-pass y_k = a*y_(k-1) + (1-a)*x_k (0: no low-pass)."""
        f = self.load_cell_lowpass_cutoff_hz
        return math.exp(-2.0 * math.pi * f / self.sample_rate_hz) if f > 0.0 else 0.0

    @property
    def sin_beta(self) -> float:
        """A wheel climbs out of the rollers without a retainer when mu_p >= sin(beta) (paper Eq. 23-24)."""
        return math.sin(self.beta_rad)

    def digest(self) -> str:
        """Short text identifying the geometry (calibration provenance)."""
        return (f"r_r={self.roller_radius_m:g} m, r_id={self.idler_radius_m:g} m, L={self.lever_arm_m:g} m, "
                f"beta={self.beta_rad:.6g} rad, G={self.gear_ratio:g}, "
                f"{self.roller_encoder_counts_per_rev}/{self.idler_encoder_counts_per_rev} counts/rev")

    def replace(self, **changes: Any) -> CellConfig:
        values = asdict(self)
        values.update(changes)
        return CellConfig(**values)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def cell_from_tree(tree: Mapping[str, Any], **overrides: Any) -> CellConfig:
    """The cell configuration of a parameter tree (``/**: ros__parameters:`` wrapped or not).

    Reads the ``cell`` section only; other sections belong to other readers. Unknown and missing
    ``cell.*`` keys are refused by name.
    """
    values = section_values(unwrap(tree), SECTION, CellConfig)
    values.update(overrides)
    missing = [f.name for f in fields(CellConfig) if f.name not in values]
    if missing:
        raise ConfigError("cell configuration incomplete: missing "
                          + ", ".join(f"{SECTION}.{m}" for m in missing)
                          + " (every cell key is required; nothing falls back to the paper's tester)")
    for k in ("block_size", "roller_encoder_counts_per_rev", "idler_encoder_counts_per_rev"):
        v = values[k]
        if isinstance(v, float) and v.is_integer():
            values[k] = int(v)
    return CellConfig(**values)


def load_cell(path: str | Path, **overrides: Any) -> CellConfig:
    """Read the cell configuration from a parameter file (see :func:`cell_from_tree`)."""
    tree = read_yaml_tree(path)
    try:
        return cell_from_tree(tree, **overrides)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


def cell_to_yaml(cell: CellConfig) -> str:
    """The configuration as a ROS parameter file (what bags record as ``rbt.cell_yaml``)."""
    doc = {"/**": {"ros__parameters": {SECTION: asdict(cell)}}}
    return yaml.safe_dump(doc, sort_keys=False)
