"""Typed exceptions of the driver core."""

from __future__ import annotations

from rbt_common.errors import ConfigError as CommonConfigError


class DriverError(Exception):
    """Base class of all driver-core errors."""


class ConfigError(DriverError, CommonConfigError):
    """An invalid configuration value (the message names the field, the value and the range)."""


class SessionPlanError(DriverError, ValueError):
    """A session plan (scripted sequence of runs) is malformed."""
