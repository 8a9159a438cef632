"""QoS profile (de)serialisation and the no-ROS rule of the library."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from rbt_bag.errors import QosError
from rbt_bag.qos import INFINITE_DURATION, dump_offered_qos, normalize_qos, parse_offered_qos, qos_profile


def test_names_map_to_rmw_enum_values() -> None:
    # rmw/types.h: KEEP_LAST=1, RELIABLE=1, BEST_EFFORT=2, TRANSIENT_LOCAL=1, VOLATILE=2
    p = qos_profile("best_effort", "transient_local", "keep_last", 7)
    assert (p["history"], p["reliability"], p["durability"], p["depth"]) == (1, 2, 1, 7)
    assert p["deadline"] == INFINITE_DURATION


def test_dump_parse_round_trip_and_v9_lists() -> None:
    profiles = [qos_profile("reliable", "volatile", "keep_last", 100), qos_profile("best_effort")]
    text = dump_offered_qos(profiles)
    assert isinstance(text, str) and text.startswith("- history: 1")
    assert parse_offered_qos(text) == profiles
    v9 = [{"history": "keep_last", "depth": 100, "reliability": "reliable", "durability": "volatile"}]
    assert parse_offered_qos(v9) == [profiles[0]]
    assert parse_offered_qos("") == [] and parse_offered_qos(None) == []


@pytest.mark.parametrize("bad", [{"reliability": "sometimes"}, {"depth": -1}, {"colour": 1},
                                 {"durability": 9}])
def test_bad_profiles_name_the_field(bad: dict[str, object]) -> None:
    with pytest.raises(QosError, match=next(iter(bad))):
        normalize_qos(bad)


def test_library_does_not_import_rclpy() -> None:
    src = Path(__file__).resolve().parents[1]
    code = ("import sys; import rbt_bag.writer, rbt_bag.reader, rbt_bag.recover, rbt_bag.types, rbt_bag.qos;"
            "rbt_bag.types.typestore(); bad=[m for m in sys.modules if m.startswith(('rclpy','rosidl'))];"
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=src, env={"PYTHONPATH": str(src)})
