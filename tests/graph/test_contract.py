"""docs/interfaces.md and rbt_msgs agree: every message and service, every field with its type, every constant.

The contract's message and service blocks are parsed (``# Name.msg`` / ``# Name.srv`` headers, field lines
``type name``, constant lines ``type NAME = value``, ``---`` between request and response) and compared with the
generated Python types in both directions, so neither a renamed field nor an undocumented addition goes unnoticed.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from rbt_tools.samples import import_type

REPO = Path(__file__).resolve().parents[2]
CONTRACT = REPO / "docs" / "interfaces.md"
MSG_DIR = REPO / "src" / "rbt_msgs"
# .msg primitive names -> rosidl Python field type names
_TYPE_MAP = {
    "float64": "double",
    "float32": "float",
    "bool": "boolean",
    "byte": "octet",
}

Part = dict[str, list[tuple[str, str]]]  # "fields" / "constants" -> [(type, name or "NAME=value")]


def _block(heading: str) -> str:
    """The first fenced block after the markdown heading ``heading``."""
    text = CONTRACT.read_text(encoding="utf-8")
    marker = f"\n{heading}\n"
    assert marker in text, f"{CONTRACT} has no heading {heading!r}"
    return text.split(marker, 1)[1].split("```", 2)[1]


def _parse(heading: str, suffix: str) -> dict[str, list[Part]]:
    """Name -> parts (one for a message, request and response for a service)."""
    out: dict[str, list[Part]] = {}
    current: list[Part] | None = None
    for line in _block(heading).splitlines():
        header = re.match(rf"#\s*(\w+)\.{suffix}\b", line)
        if header:
            current = out.setdefault(header.group(1), [{"fields": [], "constants": []}])
            continue
        body = line.split("#", 1)[0].strip()
        if current is None or not body:
            continue
        if body == "---":
            current.append({"fields": [], "constants": []})
        elif "=" in body:
            decl, value = (s.strip() for s in body.split("=", 1))
            type_str, name = decl.split()
            current[-1]["constants"].append((type_str, f"{name}={value}"))
        else:
            type_str, name = body.split()[:2]
            current[-1]["fields"].append((type_str, name))
    return out


def _messages() -> dict[str, list[Part]]:
    return _parse("## Messages", "msg")


def _services() -> dict[str, list[Part]]:
    return _parse("## Services (types)", "srv")


def _rosidl_type(type_str: str) -> str:
    base = type_str[:-2] if type_str.endswith("[]") else type_str
    base = _TYPE_MAP.get(base, base)
    return f"sequence<{base}>" if type_str.endswith("[]") else base


def _check_part(label: str, cls: type, part: Part) -> None:
    fields = cls.get_fields_and_field_types()  # type: ignore[attr-defined]
    documented = {name: type_str for type_str, name in part["fields"]}
    assert set(documented) == set(fields), (
        f"{label}: documented {sorted(documented)} != generated {sorted(fields)}")
    for name, type_str in documented.items():
        assert fields[name] == _rosidl_type(type_str), f"{label}.{name}: {fields[name]} != {type_str}"
    for _type_str, spec in part["constants"]:
        name, value = spec.split("=", 1)
        assert hasattr(cls, name), f"{label}.{name}: documented constant missing"
        assert getattr(cls, name) == int(value), f"{label}.{name} = {getattr(cls, name)} != {value}"


def test_contract_covers_every_interface_file() -> None:
    # the parse must find exactly the .msg / .srv files of rbt_msgs: a missing or extra name is a doc error
    assert set(_messages()) == {p.stem for p in (MSG_DIR / "msg").glob("*.msg")}
    assert set(_services()) == {p.stem for p in (MSG_DIR / "srv").glob("*.srv")}
    assert all(len(parts) == 1 for parts in _messages().values()), "a message block holds '---'"
    assert all(len(parts) == 2 for parts in _services().values()), "a service needs request --- response"


def test_contract_v1_messages_are_there() -> None:
    # contract v1 fixed these seven messages; renaming or dropping one breaks users
    assert {"SpeedSamples", "ForceSamples", "PlantTruth", "BrakeEstimate", "InertiaCalibration", "CellState",
            "MotorCommand"} <= set(_messages())


@pytest.mark.parametrize("name", sorted(_messages()))
def test_message_matches_contract(workspace_built: Path, name: str) -> None:
    _check_part(name, import_type(f"rbt_msgs/msg/{name}"), _messages()[name][0])


@pytest.mark.parametrize("name", sorted(_services()))
def test_service_matches_contract(workspace_built: Path, name: str) -> None:
    srv = import_type(f"rbt_msgs/srv/{name}")
    request, response = _services()[name]
    _check_part(f"{name}.Request", srv.Request, request)
    _check_part(f"{name}.Response", srv.Response, response)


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
