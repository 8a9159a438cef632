"""Test helpers for bag code (here and in the recorder/replay tests): sample messages, equality.

Not used by the library itself."""

from __future__ import annotations

import random
from typing import Any

import numpy as np

from .types import typestore

SPEED = "rbt_msgs/msg/SpeedSamples"
FORCE = "rbt_msgs/msg/ForceSamples"
STRING = "std_msgs/msg/String"


def make_speed(i: int, rng: random.Random, block: int = 10) -> Any:
    store = typestore()
    T = store.types
    stamp_ns = 1_700_000_000_000_000_000 + i * 10_000_000
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id="roller")
    return T[SPEED](header=header, first_index=i * block, sample_period=0.001,
                    angular_velocity=np.array([rng.uniform(-50, 50) for _ in range(block)]),
                    count=np.array([rng.randint(-(2**40), 2**40) for _ in range(block)], dtype=np.int64),
                    counts_per_revolution=4096)


def make_force(i: int, rng: random.Random, block: int = 10) -> Any:
    T = typestore().types
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=i, nanosec=5),
                                      frame_id="load_cell")
    return T[FORCE](header=header, first_index=i * block, sample_period=0.001,
                    force=np.array([rng.gauss(0, 1000) for _ in range(block)]),
                    range_min=-5000.0, range_max=float("nan"))


_ZERO = {"bool": False, "string": "", "wstring": ""}
_DTYPES = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
           "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
           "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


def message(msgtype: str, **fields: Any) -> Any:
    """A ``msgtype`` message of :func:`typestore` with ``fields`` set and every other field at its
    zero value (0, '', False, empty sequence, zero-filled array, nested zero message), so a test that
    sets the fields it checks keeps working when the interface gains fields."""
    store = typestore()

    def zero(desc: Any) -> Any:
        kind, arg = desc
        if kind == 1:  # BASE
            name = arg[0]
            return _ZERO.get(name, 0.0 if name.startswith("float") else 0)
        if kind == 2:  # NAME
            return build(str(arg), {})
        (sub_kind, sub_arg), count = arg
        if sub_kind == 1 and sub_arg[0] in _DTYPES:
            return np.zeros(count if kind == 3 else 0, dtype=_DTYPES[sub_arg[0]])
        return [zero((sub_kind, sub_arg)) for _ in range(count if kind == 3 else 0)]

    def build(name: str, given: dict[str, Any]) -> Any:
        values = {f: given[f] if f in given else zero(desc) for f, desc in store.fielddefs[name][1]}
        unknown = set(given) - set(values)
        if unknown:
            raise KeyError(f"{name} has no fields {sorted(unknown)}")
        return store.types[name](**values)

    return build(msgtype, fields)


def serialize(msg: Any, msgtype: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msgtype))


def assert_msg_equal(a: Any, b: Any) -> None:
    """Field-by-field equality of two rosbags messages (NaN == NaN, arrays exactly)."""
    assert type(a).__name__ == type(b).__name__
    for name in a.__dataclass_fields__:
        if name == "__msgtype__":
            continue
        va, vb = getattr(a, name), getattr(b, name)
        if hasattr(va, "__dataclass_fields__"):
            assert_msg_equal(va, vb)
        elif isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb)  # exact: CDR stores IEEE doubles unchanged
        elif isinstance(va, float):
            assert (va == vb) or (np.isnan(va) and np.isnan(vb)), (name, va, vb)
        else:
            assert va == vb, (name, va, vb)
