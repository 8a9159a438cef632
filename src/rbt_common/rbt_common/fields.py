"""One helper for every validated configuration of rbt.

A configuration is a frozen dataclass whose numeric fields each carry a :class:`FieldSpec` (unit,
description, closed range, integer or not) in the dataclass field's ``metadata`` under the key
``"spec"``. :func:`validate` checks every field against its spec and raises a
:class:`~rbt_common.errors.ParameterError` that names the (dotted) key, the value and the allowed
range; ROS nodes declare their parameters from the same specs (unit and range in the descriptor).

Parameter trees are the YAML of a ROS parameter file (``/**: ros__parameters:`` wrapped or not):
:func:`unwrap` removes the wrappers, :func:`get_dotted` reads a dotted key, :func:`read_yaml_tree`
reads a file, :func:`section_values` takes one strict section (unknown keys are refused).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from rbt_common.errors import ConfigError, ParameterError

#: libyaml's safe loader when PyYAML was built with it (same safe constructors, ~10x faster)
YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

__all__ = [
    "FieldSpec",
    "check",
    "get_dotted",
    "read_text_file",
    "read_yaml_tree",
    "section_values",
    "spec",
    "spec_of",
    "unwrap",
    "validate",
    "yaml_error_text",
]


@dataclass(frozen=True)
class FieldSpec:
    """Unit, description and allowed closed range ``[low, high]`` of one numeric config field."""

    unit: str
    description: str
    low: float
    high: float
    integer: bool = False

    def allowed(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        unit = f" {self.unit}" if self.unit and self.unit != "-" else ""
        return f"must be {kind} in [{self.low:g}, {self.high:g}]{unit}"


def spec(unit: str, description: str, low: float, high: float, *, integer: bool = False,
         default: Any = dataclass) -> Any:
    """A dataclass field carrying its :class:`FieldSpec` (``default=dataclass`` means required)."""
    meta = {"spec": FieldSpec(unit, description, low, high, integer)}
    if default is dataclass:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def spec_of(cls: type[Any], name: str) -> FieldSpec | None:
    """The spec of field ``name`` of dataclass ``cls`` (None for a non-numeric field)."""
    for f in fields(cls):
        if f.name == name:
            s = f.metadata.get("spec")
            return s if isinstance(s, FieldSpec) else None
    raise KeyError(name)


def check(key: str, value: object, s: FieldSpec) -> None:
    """Raise ParameterError naming ``key`` unless ``value`` satisfies ``s`` (a bool is not a number)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
        raise ParameterError(key, value, s.allowed())
    if s.integer and float(value) != int(value):
        raise ParameterError(key, value, s.allowed())
    if not s.low <= float(value) <= s.high:
        raise ParameterError(key, value, s.allowed())


def validate(obj: Any, prefix: str = "") -> None:
    """Check every field of dataclass ``obj``: numbers against their spec, bools are bools.

    Fields without a spec and with a bool default must be bools; other fields without a spec are
    left to the class. Raises ParameterError naming ``prefix + field``.
    """
    for f in fields(obj):
        value = getattr(obj, f.name)
        s = f.metadata.get("spec")
        key = prefix + f.name
        if not isinstance(s, FieldSpec):
            if isinstance(f.default, bool) and not isinstance(value, bool):
                raise ParameterError(key, value, "must be true or false")
            continue
        check(key, value, s)


def unwrap(tree: Mapping[str, Any]) -> Mapping[str, Any]:
    """The parameters of a ROS parameter tree without its ``/**`` / ``ros__parameters`` wrappers."""
    node: Mapping[str, Any] = tree
    for wrapper in ("/**", "ros__parameters"):
        inner = node.get(wrapper) if isinstance(node, Mapping) else None
        if isinstance(inner, Mapping):
            node = inner
    return node


def get_dotted(tree: Mapping[str, Any], dotted: str) -> Any:
    """``tree["a"]["b"]`` for ``"a.b"``; None when any part is missing."""
    node: Any = tree
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def yaml_error_text(exc: yaml.YAMLError) -> str:
    """One line for a YAML error: ``line L, column C: <problem> (<context>)`` (PyYAML's own text
    spreads over several lines with the snippet of the offending line)."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        context = f" ({exc.context})" if exc.context else ""
        return f"{where}{exc.problem or 'syntax error'}{context}"
    return " ".join(str(exc).split())


def read_text_file(path: str | Path, what: str) -> str:
    """The UTF-8 text of a configuration file (ConfigError naming ``what`` and the file when it
    cannot be read or is not text, e.g. random bytes)."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} {path} is not UTF-8 text (byte {exc.start}): not a YAML file") from exc


def read_yaml_tree(path: str | Path) -> Mapping[str, Any]:
    """Read a YAML parameter file that must hold a mapping (ConfigError naming the file otherwise)."""
    text = read_text_file(path, "parameter file")
    try:
        data = yaml.load(text, Loader=YAML_LOADER)
    except yaml.YAMLError as exc:
        raise ConfigError(f"parameter file {path} is not valid YAML: {yaml_error_text(exc)}") from exc
    if not isinstance(data, Mapping):
        raise ConfigError(f"parameter file {path} does not hold a mapping")
    return data


def section_values(tree: Mapping[str, Any], section: str, cls: type[Any], *,
                   required: bool = True) -> dict[str, Any]:
    """The keys of ``section`` (dotted) of an unwrapped tree, checked against the fields of ``cls``.

    Unknown keys are refused with their dotted name and the known ones; with ``required`` a
    missing section is refused too (else an empty dict).
    """
    raw = get_dotted(tree, section)
    if raw is None:
        if required:
            raise ConfigError(f"{section}: section missing (a mapping of {cls.__name__} keys)")
        return {}
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{section} = {raw!r}: must be a mapping of {cls.__name__} keys")
    names = {f.name for f in fields(cls)}
    for k in raw:
        if k not in names:
            raise ConfigError(f"{section}.{k}: unknown key (known: {', '.join(sorted(names))})")
    return dict(raw)
