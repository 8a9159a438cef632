"""Deterministic sample messages of every rbt_msgs type, and a message -> plain data converter.

The sample builder reads each message class's field table, so a field added to a .msg file is
filled (and checked by the round-trip graph test) without touching this module.
"""

from __future__ import annotations

import importlib
import math
import random
from typing import Any

#: Every message type of the rbt_msgs package (contract v1 plus additions).
RBT_MESSAGE_TYPES: tuple[str, ...] = (
    "rbt_msgs/msg/SpeedSamples",
    "rbt_msgs/msg/ForceSamples",
    "rbt_msgs/msg/PresenceSwitch",
    "rbt_msgs/msg/PlantTruth",
    "rbt_msgs/msg/BrakeEstimate",
    "rbt_msgs/msg/InertiaCalibration",
    "rbt_msgs/msg/CellState",
    "rbt_msgs/msg/MotorCommand",
    "rbt_msgs/msg/TestResult",
    "rbt_msgs/msg/SpeedSample",
    "rbt_msgs/msg/ForceSample",
    "rbt_msgs/msg/EstimateSample",
    "rbt_msgs/msg/TestPoints",
)

_INT_RANGES = {
    "octet": (0, 255),
    "uint8": (0, 255),
    "int8": (-128, 127),
    "uint16": (0, 65535),
    "int16": (-32768, 32767),
    "uint32": (0, 2**32 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1),
    "int64": (-(2**63), 2**63 - 1),
}
#: Doubles that must survive CDR bit-exactly, edge cases included.
_SPECIAL_DOUBLES = (0.0, -0.0, 1e-300, -1.5e308, math.inf, -math.inf, math.nan, 0.1)


def import_type(type_name: str) -> Any:
    """The Python class of ``pkg/msg/Type`` (or ``pkg/srv/Type``)."""
    pkg, kind, name = type_name.split("/")
    module = importlib.import_module(f"{pkg}.{kind}")
    return getattr(module, name)


def topic_for(type_name: str) -> str:
    """Probe topic of a type: ``probe/<Type>``."""
    return "probe/" + type_name.rsplit("/", 1)[1]


def _scalar(type_str: str, rng: random.Random) -> Any:
    if type_str in ("double", "float"):
        value = rng.choice((*_SPECIAL_DOUBLES, rng.uniform(-1e6, 1e6)))
        if type_str == "float":
            # float32 fields carry only values that are exact in float32
            value = float(rng.randint(-(2**20), 2**20)) / 8.0
        return value
    if type_str == "boolean":
        return rng.random() < 0.5
    if type_str in _INT_RANGES:
        lo, hi = _INT_RANGES[type_str]
        return rng.choice((lo, hi, rng.randint(lo, hi)))
    if type_str == "string" or type_str.startswith("string<"):
        return "".join(rng.choice("abcXYZ 019_-/äµ%") for _ in range(rng.randint(0, 24)))
    raise ValueError(f"no sample generator for type {type_str!r}")


def make_sample(cls: Any, seed: int) -> Any:
    """A message of class ``cls`` with every field set from a seeded generator."""
    rng = random.Random(seed)
    return _fill(cls, rng)


def _fill(cls: Any, rng: random.Random) -> Any:
    msg = cls()
    for name, type_str in cls.get_fields_and_field_types().items():
        setattr(msg, name, _value(type_str, rng))
    return msg


def _value(type_str: str, rng: random.Random) -> Any:
    if type_str.startswith("sequence<"):
        inner = type_str[len("sequence<") : -1].split(",", maxsplit=1)[0]
        n = rng.randint(0, 12)
        values = [_value(inner, rng) for _ in range(n)]
        if inner in ("double", "float"):
            import array

            return array.array("d" if inner == "double" else "f", values)
        if inner in _INT_RANGES and inner not in ("octet", "uint8"):
            import array

            codes = {
                "int8": "b",
                "uint16": "H",
                "int16": "h",
                "uint32": "I",
                "int32": "i",
                "uint64": "Q",
                "int64": "q",
            }
            return array.array(codes[inner], values)
        return values
    if "/" in type_str:
        return _fill(import_type(_full_type_name(type_str)), rng)
    return _scalar(type_str, rng)


def _full_type_name(type_str: str) -> str:
    pkg, name = type_str.split("/", maxsplit=1)[0], type_str.rsplit("/", maxsplit=1)[-1]
    return f"{pkg}/msg/{name}"


def to_plain(msg: Any) -> Any:
    """Recursively convert a message to JSON-friendly data (NaN and inf as strings)."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: to_plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, float):
        if math.isnan(msg):
            return "nan"
        if math.isinf(msg):
            return "inf" if msg > 0 else "-inf"
        if msg == 0.0 and math.copysign(1.0, msg) < 0:
            return "-0.0"
        return msg
    if isinstance(msg, (bool, int, str)):
        return msg
    if isinstance(msg, bytes):
        return list(msg)
    try:
        return [to_plain(v) for v in msg]
    except TypeError:
        return repr(msg)
