"""Device settings of the ``daq`` node: where the tester PLC is and how its raw values scale.

One frozen, validated dataclass (``daq:`` section of a ROS parameter file, strict: unknown keys and
missing required keys are refused by name). The cell configuration (counts per revolution,
load-cell range, sample rate, block size) comes from the cell file as for every node; these are
what only the device path needs (docs/device.md):

* ``host``, ``port``, ``unit_id`` (required): the PLC's Modbus TCP address;
* ``adc_gain_n_per_count``, ``adc_zero_counts`` (required): the load-cell amplifier's scaling as
  commissioned, ``force = (raw - adc_zero_counts) * adc_gain_n_per_count``;
* the poll design (defaults chosen in docs/device.md, "Poll design"): ``poll_period_s`` (10 ms),
  ``samples_per_read`` (15 = 120 registers, the most whole slots under the 125-register limit),
  ``request_timeout_s``, ``reconnect_period_s``, ``status_period_s``;
* plausibility: ``max_encoder_speed_rad_s`` (a larger count step between samples is garbage);
* ``wheel_switch_publish_period_s``: the switch is published on every change and this often;
* ``io_cpu``: the CPU the I/O worker (the poll loop with the PLC's heartbeat) is pinned to (-1:
  any; an isolated core on a real-time host; scripts/launch_cell.sh pins the worker and the PLC
  emulator to the same CPU, docs/device.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from rbt_common.errors import ConfigError as CommonConfigError
from rbt_common.errors import ParameterError
from rbt_common.fields import read_yaml_tree, section_values, spec, unwrap, validate
from rbt_common.plc_map import MAX_READ_REGS, SLOT_REGS

from rbt_driver.core.errors import ConfigError

SECTION = "daq"
#: keys without a default: the station's own values, never assumed
REQUIRED = ("host", "port", "unit_id", "adc_gain_n_per_count", "adc_zero_counts")

__all__ = ["REQUIRED", "SECTION", "DaqConfig", "daq_from_tree", "load_daq"]


@dataclass(frozen=True)
class DaqConfig:
    """Settings of the device node (see the module docstring); SI units."""

    host: str
    port: int = spec("-", "Modbus TCP port of the PLC (502 is the protocol's own)", 1, 65535, integer=True)
    unit_id: int = spec("-", "Modbus unit identifier of the PLC", 0, 255, integer=True)
    adc_gain_n_per_count: float = spec("N/count", "load-cell force per raw ADC count (negative: inverted wiring)",
                                       -1.0e4, 1.0e4)
    adc_zero_counts: float = spec("counts", "raw ADC value at zero force", -2.0**31, 2.0**31)
    poll_period_s: float = spec("s", "period of the poll cycle (heartbeat, ring reads)", 0.001, 0.05, default=0.01)
    samples_per_read: int = spec("samples", "ring slots per read request (8 registers each, <= 125 registers)",
                                 1, MAX_READ_REGS // SLOT_REGS, integer=True, default=MAX_READ_REGS // SLOT_REGS)
    request_timeout_s: float = spec("s", "a request without a response this long breaks the connection",
                                    0.005, 5.0, default=0.5)
    reconnect_period_s: float = spec("s", "wait between connection attempts", 0.01, 60.0, default=0.1)
    status_period_s: float = spec("s", "period of the PLC status read (trip reason, ownership)", 0.01, 10.0,
                                  default=0.2)
    max_encoder_speed_rad_s: float = spec("rad/s", "an encoder step between samples above this speed is garbage",
                                          1.0, 1.0e5, default=1000.0)
    wheel_switch_publish_period_s: float = spec("s", "the wheel switch is published on change and this often",
                                                0.001, 10.0, default=0.1)
    io_cpu: int = spec("-", "CPU the I/O worker is pinned to (-1: any)", -1, 4095, integer=True, default=-1)

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host.strip():
            raise ParameterError(f"{SECTION}.host", self.host, "must be a host name or IP address")
        validate(self, SECTION + ".")
        if self.adc_gain_n_per_count == 0.0:
            raise ParameterError(f"{SECTION}.adc_gain_n_per_count", 0.0, "must not be 0")

    def with_address(self, host: str, port: int) -> DaqConfig:
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(host=host, port=port)
        return DaqConfig(**values)


def daq_from_tree(tree: Mapping[str, Any], **overrides: Any) -> DaqConfig:
    """The ``daq:`` section of a parameter tree (wrapped or not); required keys must be given."""
    try:
        values = section_values(unwrap(tree), SECTION, DaqConfig)
    except CommonConfigError as exc:
        raise ConfigError(str(exc)) from exc
    values.update(overrides)
    missing = [k for k in REQUIRED if k not in values]
    if missing:
        raise ConfigError("device settings incomplete: missing " + ", ".join(f"{SECTION}.{k}" for k in missing)
                          + " (the PLC's address and the load-cell scaling of this station)")
    for f in fields(DaqConfig):
        s = f.metadata.get("spec")
        v = values.get(f.name)
        if s is not None and s.integer and isinstance(v, float) and math.isfinite(v) and v.is_integer():
            values[f.name] = int(v)
    try:
        return DaqConfig(**values)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from exc


def load_daq(path: str | Path, **overrides: Any) -> DaqConfig:
    tree = read_yaml_tree(path)
    try:
        return daq_from_tree(tree, **overrides)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
