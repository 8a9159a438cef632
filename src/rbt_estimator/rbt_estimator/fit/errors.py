"""Typed exceptions of the fitting and report package (ROS-free)."""

from __future__ import annotations

from rbt_common.errors import TirFormatError

from rbt_estimator.core.errors import EstimatorError

__all__ = ["BagContentError", "CellConfigError", "FitError", "RuleSetError", "TirFormatError"]


class FitError(EstimatorError):
    """A tire model could not be fitted (too few points, no convergence, bad input)."""


class BagContentError(EstimatorError):
    """A bag lacks what the report needs (sensor topics, a test, a load) or holds inconsistent data."""


class RuleSetError(EstimatorError, ValueError):
    """A verdict rule set is invalid; the message names the field, the value and the allowed range."""


class CellConfigError(BagContentError):
    """No usable cell configuration for a bag (neither ``--cell`` nor one recorded in the bag)."""
