"""Typed exceptions of the simulated plant (house style: typed errors in core/errors.py)."""

from __future__ import annotations


class PlantError(Exception):
    """Base class of every error raised by rbt_sim_plant.core."""


class ParameterError(PlantError, ValueError):
    """A parameter is missing, of the wrong type or outside its allowed range.

    The message always names the field (dotted path), the offending value and what is allowed.
    """

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r}: {allowed}")


class ScenarioError(PlantError, ValueError):
    """A scenario file cannot be found or does not describe a valid run."""


class SimulationError(PlantError, RuntimeError):
    """The integrator failed (non-finite state, Newton did not converge)."""


class FaultError(PlantError, ValueError):
    """A fault injection request names an unknown sensor or mode, or a mode the sensor has not."""
