"""QoS profiles as rosbag2 stores them (``offered_qos_profiles``), without ROS.

A profile is a plain dict in the rosbag2 metadata version 8 layout: enum policies as integers
(``rmw_qos_*_policy_t`` values), durations as ``{sec, nsec}``. Version 8 stores the list of
profiles as one YAML *string* per topic (version 9 changed that to a YAML list; we write 8, which
Humble through Kilted read). The recorder and replay nodes convert these dicts to and from rclpy
``QoSProfile`` objects; nothing here imports ROS.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from .errors import QosError

#: rmw enum values (rmw/types.h), as rosbag2 metadata version 8 writes them.
HISTORY = {"system_default": 0, "keep_last": 1, "keep_all": 2, "unknown": 3}
RELIABILITY = {"system_default": 0, "reliable": 1, "best_effort": 2, "unknown": 3, "best_available": 4}
DURABILITY = {"system_default": 0, "transient_local": 1, "volatile": 2, "unknown": 3, "best_available": 4}
LIVELINESS = {"system_default": 0, "automatic": 1, "manual_by_node": 2, "manual_by_topic": 3, "unknown": 4,
              "best_available": 5}
#: rosbag2's spelling of an infinite duration (RMW_DURATION_INFINITE split into sec/nsec).
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}
_ENUMS = {"history": HISTORY, "reliability": RELIABILITY, "durability": DURABILITY, "liveliness": LIVELINESS}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")
_YAML_DUMPER: Any = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml's when there
_YAML_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _enum(field: str, value: Any) -> int:
    table = _ENUMS[field]
    if isinstance(value, bool):
        raise QosError(f"QoS {field}={value!r}: expected one of {sorted(table)} or 0..{max(table.values())}")
    if isinstance(value, int):
        if value not in table.values():
            raise QosError(f"QoS {field}={value}: expected an integer in 0..{max(table.values())}")
        return value
    if isinstance(value, str):
        key = value.strip().lower()
        if key in table:
            return table[key]
    raise QosError(f"QoS {field}={value!r}: expected one of {sorted(table)} or 0..{max(table.values())}")


def _duration(field: str, value: Any) -> dict[str, int]:
    if value is None:
        return dict(INFINITE_DURATION)
    if isinstance(value, Mapping) and "sec" in value and "nsec" in value:
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    raise QosError(f"QoS {field}={value!r}: expected a mapping with 'sec' and 'nsec'")


def qos_profile(
    reliability: str | int = "reliable",
    durability: str | int = "volatile",
    history: str | int = "keep_last",
    depth: int = 10,
) -> dict[str, Any]:
    """A complete profile dict (other policies at rosbag2's defaults)."""
    return normalize_qos({"reliability": reliability, "durability": durability, "history": history,
                          "depth": depth})


def normalize_qos(profile: Mapping[str, Any]) -> dict[str, Any]:
    """A complete version-8 profile from a partial one; policy values may be names or integers.

    Raises:
        QosError: unknown policy value, negative depth or unknown key.
    """
    unknown = set(profile) - set(_ENUMS) - set(_DURATIONS) - {"depth", "avoid_ros_namespace_conventions"}
    if unknown:
        raise QosError(f"QoS keys {sorted(unknown)} unknown; allowed: "
                       f"{sorted([*_ENUMS, *_DURATIONS, 'depth', 'avoid_ros_namespace_conventions'])}")
    depth = profile.get("depth", 0)
    if not isinstance(depth, int) or isinstance(depth, bool) or depth < 0:
        raise QosError(f"QoS depth={depth!r}: expected an integer >= 0")
    return {
        "history": _enum("history", profile.get("history", "keep_last")),
        "depth": depth,
        "reliability": _enum("reliability", profile.get("reliability", "reliable")),
        "durability": _enum("durability", profile.get("durability", "volatile")),
        "deadline": _duration("deadline", profile.get("deadline")),
        "lifespan": _duration("lifespan", profile.get("lifespan")),
        "liveliness": _enum("liveliness", profile.get("liveliness", "automatic")),
        "liveliness_lease_duration": _duration("liveliness_lease_duration",
                                               profile.get("liveliness_lease_duration")),
        "avoid_ros_namespace_conventions": bool(profile.get("avoid_ros_namespace_conventions", False)),
    }


def dump_offered_qos(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The version-8 ``offered_qos_profiles`` YAML string of a list of profiles ('' for none)."""
    if not profiles:
        return ""
    text: str = yaml.dump([normalize_qos(p) for p in profiles], Dumper=_YAML_DUMPER, default_flow_style=False,
                               sort_keys=False)
    return text.strip()


def parse_offered_qos(value: str | Sequence[Mapping[str, Any]] | None) -> list[dict[str, Any]]:
    """Profiles from a stored ``offered_qos_profiles`` (v8 string or v9 list; empty -> [])."""
    if value is None or (isinstance(value, str) and not value.strip()):
        return []
    if isinstance(value, str):
        try:
            loaded = yaml.load(value, Loader=_YAML_LOADER)
        except yaml.YAMLError as exc:
            raise QosError(f"offered_qos_profiles is not valid YAML: {exc}") from None
    else:
        loaded = list(value)
    if loaded is None:
        return []
    if not isinstance(loaded, list) or not all(isinstance(p, Mapping) for p in loaded):
        raise QosError(f"offered_qos_profiles must be a list of mappings, got {type(loaded).__name__}")
    return [normalize_qos(p) for p in loaded]


def offered_qos_text(qos: str | Sequence[Mapping[str, Any]] | None) -> str:
    """Whatever :meth:`BagWriter.add_topic` accepts, as the v8 string (validated)."""
    if qos is None:
        return ""
    if isinstance(qos, str):
        return dump_offered_qos(parse_offered_qos(qos))
    return dump_offered_qos(list(qos))
