"""Driver configuration: one frozen, validated dataclass, read from the ROS parameter YAML.

All limits of the interlocks live here. Defaults follow the German brake-tester guideline where it
gives a number (slip switch-off 27 +/- 3 %, minimum roller speed under load 4 km/h for M1/N1); the
shipped ``config/driver.yaml`` adapts them to the paper's tester (see the comments there).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from rbt_common.errors import ConfigError as CommonConfigError
from rbt_common.errors import ParameterError
from rbt_common.fields import FieldSpec, check, get_dotted, read_yaml_tree, unwrap

from rbt_driver.core.errors import ConfigError

KMH = 1.0 / 3.6  # [m/s per km/h]
#: German guideline: actual slip at switch-off 27 +/- 3 %.
GUIDELINE_SLIP_CUTOFF = 0.27
GUIDELINE_SLIP_CUTOFF_MIN = 0.24
GUIDELINE_SLIP_CUTOFF_MAX = 0.30
#: German guideline: minimum roller surface speed under load for M1/N1 (2 km/h for other classes).
GUIDELINE_MIN_SPEED_M1_N1_M_S = 4.0 * KMH


FIELD_SPECS: dict[str, FieldSpec] = {
    "slip_cutoff": FieldSpec("-", "inspection-mode slip switch-off (guideline 27 +/- 3 %)", 0.01, 0.99),
    "slip_cutoff_min": FieldSpec("-", "lowest slip_cutoff the rule set allows", 0.01, 0.99),
    "slip_cutoff_max": FieldSpec("-", "highest slip_cutoff the rule set allows", 0.01, 0.99),
    "slip_confirm_samples": FieldSpec("samples", "consecutive samples above the cut-off that trip it", 1, 1000,
                                      integer=True),
    "lockup_slip": FieldSpec("-", "slip at or above which the wheel counts as locked", 0.5, 1.0),
    "lockup_time_limit_s": FieldSpec("s", "tire-modelling mode: longest allowed lock-up", 0.01, 30.0),
    "min_roller_surface_speed_under_load_m_s": FieldSpec(
        "m/s", "roller surface speed below which a loaded test is cut off", 0.0, 10.0),
    "load_threshold_n": FieldSpec("N", "brake force above which the tester is under load", 0.0, 1.0e6),
    "min_speed_confirm_s": FieldSpec("s", "time below the minimum speed (under load) that trips it", 0.0, 5.0),
    "max_test_duration_s": FieldSpec("s", "longest test (TESTING state)", 0.1, 3600.0),
    "sensor_timeout_s": FieldSpec("s", "a sensor block stream silent this long is a FAULT", 0.005, 60.0),
    "watchdog_stall_s": FieldSpec("s", "a watchdog tick this late after the previous one only re-arms "
                                  "(the driver itself was not scheduled)", 0.005, 1.0),
    "presence_timeout_s": FieldSpec("s", "the wheel-present switch silent this long is a FAULT", 0.005, 60.0),
    "estimate_timeout_s": FieldSpec("s", "estimates silent this long during a test is a FAULT", 0.005, 60.0),
    "watchdog_periods": FieldSpec("periods", "a stream's silence limit is at least this many of its own "
                                  "periods (median spacing of its sensor stamps)", 1.0, 1000.0),
    "stream_startup_timeout_s": FieldSpec("s", "a sensor or estimate stream not received this long after the "
                                          "driver started is a FAULT; also the longest silence limit", 0.1, 600.0),
    "wheel_loss_attribution_s": FieldSpec(
        "s", "the wheel leaving this soon after a test's cut-off is reported as leaving during the test",
        0.0, 5.0),
    "steady_window_s": FieldSpec("s", "window of the steady-speed detector", 0.02, 10.0),
    "steady_accel_tol_rad_s2": FieldSpec("rad/s^2", "|fitted roller acceleration| below which speed is steady",
                                         1e-6, 1.0e3),
    "spin_up_timeout_s": FieldSpec("s", "spin-up (with wheel) must reach steady speed within this", 0.1, 600.0),
    "calibration_timeout_s": FieldSpec("s", "no-wheel calibration run must reach steady speed within this",
                                       0.1, 600.0),
    "calibration_settle_s": FieldSpec("s", "motor stays on this long after steady speed (calibration run)",
                                      0.0, 60.0),
    "min_calibration_surface_speed_m_s": FieldSpec("m/s", "steady speed of a calibration run must exceed this",
                                                   0.0, 10.0),
    "standstill_speed_rad_s": FieldSpec("rad/s", "roller speed below which the rollers are at rest", 0.0, 100.0),
    "roller_radius_m": FieldSpec("m", "roller radius r_r", 0.01, 2.0),
    "beta_rad": FieldSpec("rad", "angle between the roller contacts beta (retainer rule mu_p >= sin beta)",
                          0.01, 3.0),
    "peak_window_samples": FieldSpec("samples", "moving-average length of the peak detector", 1, 1000,
                                     integer=True),
    "motor_heartbeat_period_s": FieldSpec("s", "the controller re-sends its motor state (motor/heartbeat) this often",
                                          0.005, 10.0),
    "motor_feedback_timeout_s": FieldSpec("s", "the motor feedback (motor/status) must follow a command within this",
                                          0.01, 10.0),
    "runaway_accel_rad_s2": FieldSpec("rad/s^2", "rollers accelerating faster than this with the motor commanded "
                                      "off is a FAULT", 0.01, 1.0e4),
    "runaway_window_s": FieldSpec("s", "window of the fitted roller acceleration with the motor off", 0.02, 10.0),
    "alarm_hold_s": FieldSpec("s", "an alarm raised by an event (a foreign block or command) stays this long",
                              0.0, 600.0),
}


@dataclass(frozen=True)
class DriverConfig:
    """Interlock limits and sequence timing of the cell controller. SI units; slip is [-] (0..1)."""

    slip_cutoff: float = GUIDELINE_SLIP_CUTOFF
    slip_cutoff_min: float = GUIDELINE_SLIP_CUTOFF_MIN
    slip_cutoff_max: float = GUIDELINE_SLIP_CUTOFF_MAX
    slip_confirm_samples: int = 2
    lockup_slip: float = 0.95
    lockup_time_limit_s: float = 1.0
    min_roller_surface_speed_under_load_m_s: float = GUIDELINE_MIN_SPEED_M1_N1_M_S
    load_threshold_n: float = 500.0
    min_speed_confirm_s: float = 0.05
    max_test_duration_s: float = 10.0
    sensor_timeout_s: float = 0.1
    watchdog_stall_s: float = 0.03
    presence_timeout_s: float = 0.5
    estimate_timeout_s: float = 0.25
    watchdog_periods: float = 5.0
    stream_startup_timeout_s: float = 5.0
    wheel_loss_attribution_s: float = 0.2
    steady_window_s: float = 0.3
    steady_accel_tol_rad_s2: float = 1.0
    spin_up_timeout_s: float = 8.0
    calibration_timeout_s: float = 8.0
    calibration_settle_s: float = 0.2
    min_calibration_surface_speed_m_s: float = 0.5
    standstill_speed_rad_s: float = 0.3
    roller_radius_m: float = 0.12
    beta_rad: float = math.radians(58.2)
    peak_window_samples: int = 5
    motor_heartbeat_period_s: float = 0.05
    motor_feedback_timeout_s: float = 0.5
    runaway_accel_rad_s2: float = 5.0
    runaway_window_s: float = 0.1
    alarm_hold_s: float = 2.0
    require_calibration_for_tire_modelling: bool = True
    calibration_requires_standstill: bool = True
    request_calibration_fit: bool = False  # the estimator fits by itself when CALIBRATING ends

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name not in FIELD_SPECS:
                if not isinstance(value, bool):
                    raise ConfigError(f"{f.name} = {value!r}: must be true or false")
                continue
            try:
                check(f.name, value, FIELD_SPECS[f.name])
            except ParameterError as exc:
                raise ConfigError(str(exc)) from exc
        if self.slip_cutoff_min > self.slip_cutoff_max:
            raise ConfigError(f"slip_cutoff_min = {self.slip_cutoff_min!r} > slip_cutoff_max = "
                              f"{self.slip_cutoff_max!r}: the allowed cut-off range is empty")
        if not self.slip_cutoff_min <= self.slip_cutoff <= self.slip_cutoff_max:
            raise ConfigError(f"slip_cutoff = {self.slip_cutoff!r} is outside the rule set's range "
                              f"[{self.slip_cutoff_min:g}, {self.slip_cutoff_max:g}] (German guideline "
                              f"27 +/- 3 %; widen slip_cutoff_min/max for another rule set)")
        longest = max(self.sensor_timeout_s, self.presence_timeout_s, self.estimate_timeout_s)
        if self.stream_startup_timeout_s < longest:
            raise ConfigError(f"stream_startup_timeout_s = {self.stream_startup_timeout_s!r} must be at least the "
                              f"longest stream timeout ({longest:g} s): it also caps every silence limit")
        if self.lockup_slip <= self.slip_cutoff:
            raise ConfigError(f"lockup_slip = {self.lockup_slip!r} must exceed slip_cutoff = {self.slip_cutoff!r}")

    @property
    def sin_beta(self) -> float:
        """sin(beta): a retainer is needed when the tire's peak friction mu_p >= sin(beta) (Eq. 23)."""
        return math.sin(self.beta_rad)

    def replace(self, **changes: Any) -> DriverConfig:
        """A validated copy with some fields changed."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return DriverConfig(**values)


#: keys of the cell configuration that the driver reads
_TESTER_KEYS = {"cell.roller_radius_m": "roller_radius_m", "cell.beta_rad": "beta_rad"}


def config_from_mapping(*trees: Mapping[str, Any], **overrides: Any) -> DriverConfig:
    """Build the config from parameter trees (``/**: ros__parameters:`` wrapped or not), later wins.

    Reads ``cell.roller_radius_m`` and ``cell.beta_rad`` (the cell configuration, shared with the
    estimator) and every ``driver.<field>`` key. Unknown ``driver.*`` keys are an error (typos in a
    safety limit must not pass silently).
    """
    names = {f.name for f in fields(DriverConfig)}
    values: dict[str, Any] = {}
    for raw in trees:
        tree = unwrap(raw)
        for key, name in _TESTER_KEYS.items():
            v = get_dotted(tree, key)
            if v is not None:
                values[name] = float(v)
        drv = get_dotted(tree, "driver")
        if drv is None:
            continue
        if not isinstance(drv, Mapping):
            raise ConfigError(f"driver = {drv!r}: must be a mapping of driver parameters")
        for k, v in drv.items():
            if k not in names:
                raise ConfigError(f"driver.{k}: unknown driver parameter (known: {', '.join(sorted(names))})")
            values[k] = v
    values.update(overrides)
    return DriverConfig(**values)


def load_config(*paths: str | Path, **overrides: Any) -> DriverConfig:
    """Read parameter YAML files (e.g. the plant's paper_table1.yaml and driver.yaml), later wins."""
    try:
        trees = [read_yaml_tree(p) for p in paths]
    except CommonConfigError as exc:
        raise ConfigError(str(exc)) from exc
    return config_from_mapping(*trees, **overrides)
