"""Test helpers for bag code (here and in the recorder/replay/estimate tests): sample messages,
equality, and rosbag2-style bags written with the mcap library alone (not rbt_bag's writer), carrying
whatever schemas other tools store.

Not used by the library itself."""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .qos import DURABILITY, HISTORY, LIVELINESS, RELIABILITY, dump_offered_qos, normalize_qos
from .types import msg_definition, typestore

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


@dataclass
class RawTopic:
    """A channel for :func:`write_rosbag2`: schema as stored (any encoding/text) and raw messages."""

    name: str
    msgtype: str
    schema_encoding: str  # 'ros2msg', 'ros2idl' or '' (rosbag2: no definition found)
    schema: str
    #: (log time ns, CDR bytes) with publish time = log time - 1 (0 at 0), or (log, publish, bytes)
    messages: Sequence[tuple[int, bytes] | tuple[int, int, bytes]]
    qos: Sequence[Mapping[str, Any]] = field(default_factory=list)
    type_hash: str = ""

    @staticmethod
    def of(name: str, msgtype: str, messages: Sequence[tuple[int, bytes] | tuple[int, int, bytes]],
           qos: Sequence[Mapping[str, Any]] = ()) -> RawTopic:
        """A topic with the full ros2msg schema text of an installed/known type."""
        return RawTopic(name, msgtype, "ros2msg", msg_definition(msgtype), messages, list(qos))


def _v9_qos(profiles: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Version-9 metadata: enum policies by name (rosbag2 Jazzy writes them so)."""
    names = {k: {v: n for n, v in table.items()} for k, table in
             (("history", HISTORY), ("reliability", RELIABILITY), ("durability", DURABILITY),
              ("liveliness", LIVELINESS))}
    out = []
    for p in profiles:
        d = normalize_qos(p)
        out.append({k: names[k][v] if k in names else v for k, v in d.items()})
    return out


def write_rosbag2(path: Path, topics: Sequence[RawTopic], metadata_version: int | None = 9,
                  custom_data: Mapping[str, str] | None = None) -> Path:
    """A bag directory ``path`` with ``path.name + '_0.mcap'`` written by ``mcap.writer.Writer`` (profile
    ros2, zstd chunks) and, unless ``metadata_version`` is None, a rosbag2 metadata.yaml of version 8
    (QoS as a YAML string) or 9 (QoS as a list, policies by name). Returns the .mcap path."""
    from mcap.writer import CompressionType, Writer

    path.mkdir(parents=True)
    mcap_path = path / f"{path.name}_0.mcap"
    events: list[tuple[int, int, int, int, bytes]] = []
    with open(mcap_path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="rbt_bag.testing (mcap library)")
        for k, t in enumerate(topics):
            sid = w.register_schema(t.msgtype, t.schema_encoding, t.schema.encode("utf-8"))
            qos_text = dump_offered_qos(list(t.qos)) if metadata_version != 9 else \
                yaml.safe_dump(_v9_qos(t.qos), sort_keys=False).strip() if t.qos else ""
            meta = {"offered_qos_profiles": qos_text}
            if t.type_hash:
                meta["topic_type_hash"] = t.type_hash
            cid = w.register_channel(t.name, "cdr", sid, meta)
            for m in t.messages:
                log, pub, data = (m[0], max(m[0] - 1, 0), m[1]) if len(m) == 2 else m
                events.append((log, k, cid, pub, data))
        events.sort(key=lambda e: (e[0], e[1]))
        for seq, (ns, _k, cid, pub, data) in enumerate(events):
            w.add_message(cid, ns, data, pub, seq)
        w.finish()  # type: ignore[no-untyped-call]
    if metadata_version is None:
        return mcap_path
    times = [e[0] for e in events]
    start = min(times) if times else 0
    duration = (max(times) - start) if times else 0
    info = {
        "version": metadata_version, "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration}, "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": len(events),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype, "serialization_format": "cdr",
                                "offered_qos_profiles": (_v9_qos(t.qos) if metadata_version == 9
                                                         else dump_offered_qos(list(t.qos))),
                                "type_description_hash": t.type_hash},
             "message_count": len(t.messages)} for t in topics],
        "compression_format": "", "compression_mode": "",
        "relative_file_paths": [mcap_path.name],
        "files": [{"path": mcap_path.name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": len(events)}],
        "custom_data": dict(custom_data or {}), "ros_distro": "jazzy",
    }
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
    return mcap_path
