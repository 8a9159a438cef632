"""ROS parameter descriptors of validated configuration fields (one shape for every node).

A field spec is anything with ``unit``, ``description``, ``low``, ``high`` and ``integer`` (the
``FieldSpec`` of ``rbt_common.fields`` and of the driver's configuration): the descriptor says
``[unit] description`` and carries the allowed range, so ``ros2 param describe`` shows both.
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

__all__ = ["descriptor"]


def descriptor(spec: Any, *, read_only: bool = False, note: str = "") -> ParameterDescriptor:
    """The descriptor of one numeric field; note is appended to the description (e.g. its source)."""
    text = f"[{spec.unit}] {spec.description}" + (f" {note}" if note else "")
    d = ParameterDescriptor(description=text, read_only=read_only)
    if spec.integer:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    else:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
    return d
