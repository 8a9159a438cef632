"""The bag side of `estimate`: a simulated bag re-written by the mcap library (metadata.yaml version 9)
with extra channels whose stored schema is an IDL, empty, or a service's .srv text is processed like
the plain bag; the output copies every stored record (odd channels with their schema as stored,
publish times), and its estimate messages are exactly what the per-message path gives
(core.split_blocks + convert.estimate_msg + rosbags' serialize_cdr), written column-wise."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sim_util
from bag_util import write_sensor_bag
from rbt_estimator.core.store import save_calibration
from rbt_estimator.core.types import CalibrationRecord
from rbt_estimator.offline import estimate_cli
from rbt_estimator.offline.estimate_cli import main

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="simulator not available")

CELL = Path(__file__).resolve().parents[4] / "src/rbt_common/config/cells/paper_tester.yaml"
SEP = "=" * 80 + "\n"
ODD = {  # topic -> (type, schema encoding, schema text)
    "/vendor/broken": ("vendor_idl/msg/Broken", "ros2idl", f"{SEP}IDL: vendor_idl/msg/Broken\nmodule vendor_idl {{"),
    "/vendor/blob": ("vendor_msgs/msg/Blob", "", ""),
    "/add_two_ints/_service_event": ("example_interfaces/srv/AddTwoInts_Event", "ros2msg",
                                     "int64 a\nint64 b\n---\nint64 sum\n"),
}


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from rbt_bag.reader import open_bag
    from rbt_bag.testing import RawTopic, write_rosbag2

    r = sim_util.run_sim("paper_25", 0)
    tmp = tmp_path_factory.mktemp("io")
    plain = tmp / "plain"
    write_sensor_bag(r, plain, motor_commands=True)
    topics = []
    with open_bag(plain) as bag:
        custom = bag.custom_data
        by_topic: dict[str, list[tuple[int, int, bytes]]] = {}
        for m in bag.records():
            by_topic.setdefault(m.topic, []).append((m.log_time_ns, m.publish_time_ns or 0, m.data))
        for name, info in bag.topics().items():
            topics.append(RawTopic(name, info.msgtype, info.schema_encoding, info.msgdef, by_topic[name], info.qos))
    t0 = min(m[0] for v in by_topic.values() for m in v)
    for k, (name, (typ, enc, text)) in enumerate(ODD.items()):
        topics.append(RawTopic(name, typ, enc, text, [(t0 + 1000 * i + k, bytes([k, i]) * 7) for i in range(50)]))
    odd = tmp / "odd"
    write_rosbag2(odd, topics, metadata_version=9, custom_data=custom)
    cal = tmp / "true_jc.json"  # the true Jc: paper_25 has no no-wheel data to identify it on
    save_calibration(CalibrationRecord(float(r.inertia_jc_kg_m2), 0.0, 1, 0.0, "truth", True, "sim truth", 0,
                                       "test", ""), cal)
    return {"plain": plain, "odd": odd, "cal": cal}


def _records(path: Path) -> dict[str, list[tuple[int, int | None, bytes]]]:
    from rbt_bag.reader import open_bag

    out: dict[str, list[tuple[int, int | None, bytes]]] = {}
    with open_bag(path) as bag:
        for m in bag.records():
            out.setdefault(m.topic, []).append((m.log_time_ns, m.publish_time_ns, m.data))
    return out


def test_odd_channels_are_copied_and_change_nothing(bags: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    from rbt_bag.reader import open_bag

    outs = {}
    for kind in ("plain", "odd"):
        outs[kind] = tmp_path / kind
        rc = main([str(bags[kind]), "--out", str(outs[kind]), "--cell", str(CELL), "--calibration", str(bags["cal"])])
        printed = capsys.readouterr()
        assert rc == 0, printed.err
        assert "Traceback" not in printed.err
    plain, odd = _records(outs["plain"]), _records(outs["odd"])
    assert set(odd) == set(plain) | set(ODD)
    for topic in plain:  # the estimates and the copied sensor records are the same with the odd channels
        assert odd[topic] == plain[topic], topic
    src = _records(bags["odd"])
    for topic in ODD:  # copied as stored: bytes, log and publish times
        assert odd[topic] == src[topic]
    with open_bag(outs["odd"]) as out, open_bag(bags["odd"]) as inp:
        for topic, (typ, enc, text) in ODD.items():
            info = out.topics()[topic]
            assert (info.msgtype, info.schema_encoding, info.msgdef) == (typ, enc, text)
        assert set(out.unreadable_topics()) == set(ODD)
        assert out.custom_data["rbt.recorded_by"] == "offline estimate"
        assert out.ros_distro == os.environ.get("ROS_DISTRO", "")
        # the input's custom metadata is carried over (cell configuration, plant record, ...)
        assert {k: v for k, v in out.custom_data.items() if k != "rbt.recorded_by"} == \
            {k: v for k, v in inp.custom_data.items() if k != "rbt.recorded_by"}
        est = [msg for _m, msg in out.decoded([t for t in out.topics() if t.endswith("/estimate")])]
    assert est and all(len(e.mu) == 10 for e in est)  # shaped like the live node's blocks
    assert all(e.first_index % 10 == 0 for e in est)


def test_plain_output_reads_with_rosbags_and_the_mcap_library(bags: dict[str, Path], tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    out = tmp_path / "o"
    assert main([str(bags["plain"]), "--out", str(out), "--cell", str(CELL), "--calibration", str(bags["cal"])]) == 0
    with AnyReader([out]) as reader:
        n_any = sum(1 for c, _t, raw in reader.messages() if reader.deserialize(raw, c.msgtype) is not None)
    with open(out / "o_0.mcap", "rb") as f:
        n_mcap = sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
    recs = _records(out)
    assert n_any == n_mcap == sum(len(v) for v in recs.values())


def _reference(store: Any, blocks: list[Any], size: int) -> list[bytes]:
    """What the per-message path writes: core.split_blocks, convert.estimate_msg, rosbags serialize_cdr."""
    from rbt_estimator.core.estimator import split_blocks
    from rbt_estimator.ros import convert

    classes = {"BrakeEstimate": store.types["rbt_msgs/msg/BrakeEstimate"], "Header": store.types["std_msgs/msg/Header"],
               "Time": store.types["builtin_interfaces/msg/Time"]}
    return [bytes(store.serialize_cdr(convert.estimate_msg(p, classes), "rbt_msgs/msg/BrakeEstimate"))
            for p in split_blocks(blocks, size)]


def test_column_encoding_equals_the_per_message_path() -> None:
    """Cuts at first_index % size == 0 across blocks that start unaligned, short blocks, a gap
    (several blocks), NaN values and status flags: byte for byte what the per-message path writes."""
    import dataclasses

    from rbt_bag.types import typestore
    from rbt_estimator.core.estimator import run_batch

    r = sim_util.run_sim("paper_25", 0)
    cfg = sim_util.estimator_config()
    blocks = sim_util.blocks_of(r, 10)
    # drop 7 samples' worth of blocks in the middle: the output restarts (a second estimate block)
    cut = [b for b in blocks if not 1500 <= b.first_index < 1570]
    est = run_batch(cfg, cut, math.nan)  # Jc unknown: corrected values NaN, NOT_CALIBRATED flags
    assert len(est) >= 2
    pieces = [dataclasses.replace(est[0], **{f.name: getattr(est[0], f.name)[3:] for f in dataclasses.fields(est[0])
                                             if isinstance(getattr(est[0], f.name), np.ndarray)},
                                  first_index=est[0].first_index + 3, stamp_ns=est[0].stamp_ns + 3_000_000),
              *est[1:]]
    store = typestore()
    for size in (10, 7, 1):
        reference = _reference(store, pieces, size)
        # the column path itself (not its per-message fallback), and the checked entry point
        datas, ends = estimate_cli._estimate_columns(store, pieces, size)
        assert datas == reference, size
        assert estimate_cli._estimate_messages(store, pieces, size) == (datas, ends)
        # log/publish time of a message: the stamp of its last sample (what the old path wrote)
        starts = [int.from_bytes(d[4:8], "little") * 10**9 + int.from_bytes(d[8:12], "little") for d in datas]
        n = [len(p.mu) for p in _split(pieces, size)]
        assert ends == [s + round((k - 1) * pieces[0].sample_period_s * 1e9) for s, k in zip(starts, n, strict=True)]
    assert estimate_cli._estimate_columns(store, pieces, None)[0] == _reference(store, pieces, 10**9)  # 1 per block


def _split(blocks: list[Any], size: int) -> list[Any]:
    from rbt_estimator.core.estimator import split_blocks

    return split_blocks(blocks, size)
