"""Type store and ros2msg schema text."""

from __future__ import annotations

import pytest
from rbt_bag.errors import UnknownTypeError
from rbt_bag.types import SCHEMA_SEPARATOR, msg_definition, type_hash, typestore


def test_typestore_has_jazzy_and_all_rbt_msgs() -> None:
    from rbt_bag.types import _source_tree_msg_dir

    src = _source_tree_msg_dir("rbt_msgs")
    assert src is not None
    names = {p.stem for p in src.glob("*.msg")}
    assert names  # the repository ships messages
    store = typestore()
    for name in names:
        assert f"rbt_msgs/msg/{name}" in store.fielddefs
    assert "sensor_msgs/msg/Imu" in store.fielddefs  # Jazzy base store


def test_schema_text_has_dependencies_in_rosbag2_layout() -> None:
    text = msg_definition("rbt_msgs/msg/SpeedSamples")
    blocks = text.split(SCHEMA_SEPARATOR + "\n")
    assert len(SCHEMA_SEPARATOR) == 80 and set(SCHEMA_SEPARATOR) == {"="}
    assert "uint64 first_index" in blocks[0]
    assert blocks[1].startswith("MSG: std_msgs/Header\n")
    assert blocks[2].startswith("MSG: builtin_interfaces/Time\n")
    assert len(blocks) == 3  # each dependency once


def test_schema_text_parses_back_to_the_same_fields() -> None:
    from rosbags.typesys import get_types_from_msg

    for msgtype in ("rbt_msgs/msg/PlantTruth", "rbt_msgs/msg/BrakeEstimate", "std_msgs/msg/String",
                    "rbt_msgs/msg/InertiaCalibration"):
        parsed = get_types_from_msg(msg_definition(msgtype), msgtype)
        assert parsed[msgtype] == typestore().fielddefs[msgtype]


def test_type_hash_format_and_unknown_type() -> None:
    assert type_hash("std_msgs/msg/String").startswith("RIHS01_")
    # Known REP-2011 hash of std_msgs/msg/String (rosidl, Jazzy), independent of this code.
    assert type_hash("std_msgs/msg/String") == (
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")
    with pytest.raises(UnknownTypeError):
        msg_definition("nope_msgs/msg/Nope")


def test_type_hashes_match_rosidl_generated_json() -> None:
    """rosidl writes each type's RIHS01 hash into share/<pkg>/msg/<T>.json; ours must agree."""
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[3]
    jsons = sorted((root / "install" / "rbt_msgs" / "share" / "rbt_msgs" / "msg").glob("*.json"))
    if not jsons:
        pytest.skip("rbt_msgs not built (no install/rbt_msgs/share/rbt_msgs/msg/*.json)")
    for path in jsons:
        data = json.loads(path.read_text())
        expected = data["type_hashes"][0]["hash_string"]
        assert type_hash(f"rbt_msgs/msg/{path.stem}") == expected, path.stem
