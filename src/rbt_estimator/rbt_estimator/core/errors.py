"""Typed exceptions of the estimator core."""

from __future__ import annotations

from rbt_common.errors import BlockError
from rbt_common.errors import ConfigError as CommonConfigError


class EstimatorError(Exception):
    """Base class of all estimator errors."""


class ConfigError(EstimatorError, CommonConfigError):
    """A configuration value is outside its allowed range (the message names field, value, range)."""


class InputError(EstimatorError, BlockError):
    """An input the estimator cannot use (an unknown block type, a bag without sensor topics, ...).

    The block constructors of ``rbt_common.blocks`` raise its base, BlockError."""


class IdentificationError(EstimatorError):
    """The data cannot identify Jc; `reason` is a short machine-readable tag, str() explains."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class CalibrationFileError(EstimatorError):
    """A persisted calibration record cannot be read or does not match the tester."""
