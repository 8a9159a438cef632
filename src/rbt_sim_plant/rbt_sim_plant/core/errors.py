"""Typed exceptions of the simulated plant (house style: typed errors in core/errors.py)."""

from __future__ import annotations

from rbt_common.errors import ConfigError, ParameterError

__all__ = ["ConfigError", "ParameterError", "PlantError", "ScenarioError", "SimulationError"]


class PlantError(Exception):
    """Base class of every error raised by rbt_sim_plant.core."""


class ScenarioError(PlantError, ValueError):
    """A scenario file cannot be found or does not describe a valid run."""


class SimulationError(PlantError, RuntimeError):
    """The integrator failed (non-finite state, Newton did not converge)."""


class FaultError(PlantError, ValueError):
    """A fault injection request names an unknown sensor or mode, or a mode the sensor has not."""
