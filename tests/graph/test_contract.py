"""rbt_msgs holds every message of the contract (../shared/docs/interfaces.md) with its fields as named there."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from rbt_tools.samples import import_type

CONTRACT = Path(__file__).resolve().parents[3] / "shared" / "docs" / "interfaces.md"
# .msg primitive names -> rosidl Python field type names
_TYPE_MAP = {
    "float64": "double",
    "float32": "float",
    "bool": "boolean",
    "byte": "octet",
}


def _contract_messages() -> dict[str, list[tuple[str, str]]]:
    text = CONTRACT.read_text()
    block = text.split("## Messages", 1)[1].split("```", 2)[1]
    messages: dict[str, list[tuple[str, str]]] = {}
    current = None
    for line in block.splitlines():
        header = re.match(r"#\s*(\w+)\.msg", line)
        if header:
            current = header.group(1)
            messages[current] = []
            continue
        body = line.split("#", 1)[0].strip()
        if current and body:
            type_str, name = body.split()[:2]
            messages[current].append((type_str, name))
    return messages


def _rosidl_type(type_str: str) -> str:
    base = type_str[:-2] if type_str.endswith("[]") else type_str
    base = _TYPE_MAP.get(base, base)
    return f"sequence<{base}>" if type_str.endswith("[]") else base


def test_contract_is_readable() -> None:
    # Contract v1 defines exactly these seven messages; a parse that finds others is broken.
    assert set(_contract_messages()) == {
        "SpeedSamples",
        "ForceSamples",
        "PlantTruth",
        "BrakeEstimate",
        "InertiaCalibration",
        "CellState",
        "MotorCommand",
    }


@pytest.mark.parametrize("name", sorted(_contract_messages()))
def test_message_has_contract_fields(workspace_built: Path, name: str) -> None:
    cls = import_type(f"rbt_msgs/msg/{name}")
    fields = cls.get_fields_and_field_types()
    for type_str, field in _contract_messages()[name]:
        assert field in fields, f"{name}.{field} missing"
        assert fields[field] == _rosidl_type(type_str), f"{name}.{field}: {fields[field]} != {type_str}"


def test_cell_state_constants(workspace_built: Path) -> None:
    cls = import_type("rbt_msgs/msg/CellState")
    names = [
        "IDLE",
        "WAITING_FOR_WHEEL",
        "SPINNING_UP",
        "READY",
        "CALIBRATING",
        "TESTING",
        "STOPPED",
        "FAULT",
        "EMERGENCY_STOP",
    ]
    values = [getattr(cls, n) for n in names]
    assert len(set(values)) == len(names), "state constants must be distinct"
