"""Typed exceptions shared by every configuration of rbt (ROS-free)."""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration is invalid: the message names the key, the value and what is allowed."""


class ParameterError(ConfigError):
    """One parameter is missing, of the wrong type or outside its allowed range."""

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r}: {allowed}")


class TirFormatError(ConfigError):
    """A TNO .tir property file cannot be read."""


class BlockError(ValueError):
    """A sample block is malformed (lengths that disagree, an impossible sample period, ...)."""


class OutputError(Exception):
    """An output path may not or cannot be written (exists without --force, is not a previous output
    of the tool, is an input, or the OS refuses); the message names the path and the way out."""
