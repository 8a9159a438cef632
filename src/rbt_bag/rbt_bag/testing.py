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
