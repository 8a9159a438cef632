"""Recorder against the REAL ``sim_plant`` (acceptance targets): bag content, SIGTERM, SIGKILL + recover.

One plant run serves the whole module (time): three recorders are started first (``main`` stops
with SIGINT after the plant, ``term`` gets SIGTERM and ``kill`` SIGKILL while the plant is still
publishing), then ``sim_plant`` in ``/rbt``. A probe in this process subscribes every sensor and
truth topic with the plant's own QoS (reliable, transient local, keep last 100) before the plant
starts: what it receives is "what was sent". The plant's own count of published blocks comes from
its shutdown line ``[sim_plant] block timing: N blocks``. The probe also publishes an
InertiaCalibration on ``/rbt/calibration`` (transient local), which the recorders must record and
store in ``custom_data["calibration"]``.
"""

from __future__ import annotations

import array
import contextlib
import itertools
import os
import re
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rbt_bag.reader import open_bag
from rbt_bag.recover import RecoveryReport, recover
from rosbags.highlevel import AnyReader

pytestmark = pytest.mark.graph

NS = "/rbt"
BLOCK_TOPICS = ("sensors/roller_speed", "sensors/idler_speed", "sensors/load_cell", "sim/truth")
SWITCH = "sensors/wheel_present"
CALIBRATION = f"{NS}/calibration"
#: sample period 1 ms, 10 samples a block (paper_tester.yaml): first_index steps by 10
BLOCK = 10
#: acceptance target: record >= 5 s; 5.5 s = 550 blocks a topic at 100 blocks/s
RECORD_BLOCKS = 550
#: acceptance target: metadata.yaml must exist within 5 s of SIGTERM
CLOSE_DEADLINE_S = 5.0
#: the plant's sensor and truth writers keep the last 100 blocks (reliable, transient local)
PLANT_HISTORY_BLOCKS = 100
#: Fast DDS 2.x (Jazzy) reads its default XML profile from this variable
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
DISCOVERY_XML = Path(__file__).resolve().parent / "fastdds_test_discovery.xml"
REPO = Path(__file__).resolve().parents[4]
_TIMING = re.compile(r"\[sim_plant\] block timing: (\d+) blocks")


def _full(topic: str) -> str:
    return f"{NS}/{topic}"


@dataclass
class PlantRun:
    bags: dict[str, Path]
    received: dict[str, list[Any]]        # full topic -> messages the probe received, in order
    plant_blocks: int                     # the plant's own count of published blocks
    sigterm_to_metadata_s: float
    kill_ns: int                          # wall clock (ROS time of the real-time plant) at SIGKILL
    recovered: Path
    report: RecoveryReport
    return_codes: dict[str, int | None]
    logs: dict[str, str]
    calibration_jc: float
    timings: dict[str, float] = field(default_factory=dict)


def _rec_args(bag: Path, node: str) -> list[str]:
    return ["--out", str(bag), "--regex", f"^{NS}/", "--test-id", f"simplant-{node}",
            "--ros-args", "-r", f"__node:={node}"]


@pytest.fixture(scope="module")
def run(workspace_built: Path, shm_guard: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[PlantRun]:
    from rbt_tools.testing import GraphProbe, start_node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from rbt_msgs.msg import ForceSamples, InertiaCalibration, PlantTruth, PresenceSwitch, SpeedSamples

    tmp = tmp_path_factory.mktemp("simplant")
    # for this module's processes and probe only (read at participant creation); see the XML's comment
    old_profiles = os.environ.get(PROFILES_ENV)
    os.environ[PROFILES_ENV] = str(DISCOVERY_XML)
    logs = tmp / "logs"
    t_begin = time.monotonic()
    types = {"sensors/roller_speed": SpeedSamples, "sensors/idler_speed": SpeedSamples,
             "sensors/load_cell": ForceSamples, "sim/truth": PlantTruth, SWITCH: PresenceSwitch}
    plant_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe = GraphProbe(name="simplant_probe")
    procs: list[Any] = []
    try:
        received = {_full(t): probe.collect(_full(t), cls, plant_qos) for t, cls in types.items()}
        cal_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        cal_pub = probe.node.create_publisher(InertiaCalibration, CALIBRATION, cal_qos)
        cal = InertiaCalibration(inertia_jc=142.25, inertia_jc_stddev=0.5, sample_count=4000,
                                 method="integral-ls", valid=True, message="graph test", data_source="live")
        cal.stamp.sec, cal.stamp.nanosec = 12, 34
        cal_pub.publish(cal)

        bags = {name: tmp / name for name in ("main", "term", "kill")}
        recs: dict[str, Any] = {}

        def start_rec(name: str) -> None:
            recs[name] = start_node("rbt_driver", "recorder", _rec_args(bags[name], f"rec_{name}"), log_dir=logs,
                                    name=f"rec_{name}")
            procs.append(recs[name])

        def subscribed(name: str, topic: str) -> None:
            probe.wait_for(lambda: f"subscribed {topic} " in recs[name].log(), 60,
                           f"recorder {name} subscribed to {topic}")

        start_rec("main")
        subscribed("main", CALIBRATION)  # up, and it has discovered the calibration publisher
        t_recorders = time.monotonic()
        plant = start_node("rbt_sim_plant", "sim_plant", log_dir=logs, namespace=NS,
                           params_file=REPO / "src/rbt_common/config/cells/paper_tester.yaml",
                           parameters={"plant_file": str(REPO / "src/rbt_sim_plant/config/plant/paper_plant.yaml"),
                                       "seed": 5, "duration_s": 0.0, "real_time_factor": 1.0,
                                       "motor_enabled_at_start": True})
        procs.append(plant)
        # the SIGTERM and SIGKILL recorders join the running plant (sharing its run keeps the module
        # short; their start-up overlaps the plant's and the probe's discovery)
        start_rec("term")
        start_rec("kill")
        first = received[_full("sim/truth")]
        probe.wait_for(lambda: len(first) > 0, 60, "first truth block")
        t_data = time.monotonic()
        for name in ("term", "kill"):
            for t in BLOCK_TOPICS:
                subscribed(name, _full(t))
        # >= 5.5 s of recording on every block topic by the late recorders (graph condition: the blocks
        # the plant published since, by index: the probe's count may still include its history replay)
        i0 = max(_last_index(received[_full(t)]) for t in BLOCK_TOPICS)
        probe.wait_for(lambda: all(_last_index(received[_full(t)]) >= i0 + RECORD_BLOCKS * BLOCK
                                   for t in BLOCK_TOPICS), 30, f"{RECORD_BLOCKS} more blocks on every topic")
        recs["kill"].send(signal.SIGKILL)
        kill_ns = time.time_ns()
        t_term = time.monotonic()
        recs["term"].send(signal.SIGTERM)
        meta = bags["term"] / "metadata.yaml"
        probe.wait_for(meta.exists, 2 * CLOSE_DEADLINE_S, "metadata.yaml after SIGTERM")  # probe keeps spinning
        sigterm_to_metadata_s = time.monotonic() - t_term
        probe.wait_for(lambda: not recs["term"].alive() and not recs["kill"].alive(), 10,
                       "killed and terminated recorders to exit")
        # stop the plant (SIGINT), keep the probe spinning while it shuts down
        plant.send(signal.SIGINT)
        probe.wait_for(lambda: not plant.alive(), 10, "sim_plant to exit on SIGINT")
        m = _TIMING.search(plant.log())
        assert m is not None, plant.log()
        plant_blocks = int(m.group(1))
        # messages still on their way (the probe stands in for the main recorder, which SIGINT stops
        # taking messages): wait for the last blocks by index, not by count (the probe may have joined
        # the plant late, discovery being slower in the shared test process). The last block of the
        # first published topic and the one before it on every topic (SIGINT may cut the last block)
        last = (plant_blocks - 1) * BLOCK
        with contextlib.suppress(Exception):  # asserted (and reported) by the tests
            probe.wait_for(lambda: _last_index(received[_full(BLOCK_TOPICS[0])]) >= last and all(
                _last_index(received[_full(t)]) >= last - BLOCK for t in BLOCK_TOPICS), 5,
                "the probe to receive the plant's last blocks")
        t_sigint = time.monotonic()
        recs["main"].send(signal.SIGINT)
        probe.wait_for(lambda: not recs["main"].alive(), CLOSE_DEADLINE_S * 2, "main recorder to exit")
        main_close_s = time.monotonic() - t_sigint
        report = recover(bags["kill"], tmp / "recovered")
        yield PlantRun(
            bags=bags, received=received, plant_blocks=plant_blocks, sigterm_to_metadata_s=sigterm_to_metadata_s,
            kill_ns=kill_ns, recovered=tmp / "recovered", report=report,
            return_codes={**{n: r.returncode for n, r in recs.items()}, "plant": plant.returncode},
            logs={**{n: r.log() for n, r in recs.items()}, "plant": plant.log()},
            calibration_jc=cal.inertia_jc,
            timings={"recorders_up_s": t_recorders - t_begin, "plant_first_block_s": t_data - t_recorders,
                     "main_sigint_close_s": main_close_s, "fixture_total_s": time.monotonic() - t_begin})
    finally:
        for p in procs:
            p.stop()
        probe.close()
        if old_profiles is None:
            os.environ.pop(PROFILES_ENV, None)
        else:
            os.environ[PROFILES_ENV] = old_profiles


# ------------------------------------------------------------------------------ helpers
def _same(live: Any, stored: Any, path: str) -> None:
    """Field-by-field equality of an rclpy message and a rosbags-decoded one (arrays exactly)."""
    if hasattr(live, "get_fields_and_field_types"):
        for name in live.get_fields_and_field_types():
            _same(getattr(live, name), getattr(stored, name), f"{path}.{name}")
    elif isinstance(live, array.array | list | tuple | np.ndarray):
        a, b = np.asarray(live), np.asarray(stored)
        assert a.shape == b.shape, (path, a.shape, b.shape)
        # exact: CDR carries IEEE doubles bit for bit; NaN never occurs in plant data but compare safely
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), path
    else:
        assert live == stored, (path, live, stored)


def _last_index(msgs: list[Any]) -> int:
    return int(msgs[-1].first_index) if msgs else -1


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _decoded(bag: Path) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def _check_crc_and_counts(bag: Path) -> dict[str, int]:
    """CRC validation over every chunk and message; metadata.yaml v8 counts = messages in the file."""
    files = sorted(bag.glob("*.mcap"))
    per_topic: dict[str, int] = {}
    for path in files:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            for _schema, chan, _msg in reader.iter_messages():
                per_topic[chan.topic] = per_topic.get(chan.topic, 0) + 1
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 8
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == per_topic
    assert info["message_count"] == sum(per_topic.values())
    return per_topic


def _check_continuous(decoded: dict[str, list[Any]], *, from_zero: bool = True) -> dict[str, int]:
    """first_index runs 0, +10, +20, ... without a gap on every block topic; returns blocks per topic.

    ``from_zero=False`` (a recorder that joined the running plant): its first blocks are the
    writer's transient-local history (at most PLANT_HISTORY_BLOCKS, all published before the
    match), replayed while the plant keeps publishing. A keep-last writer overwrites its oldest
    samples meanwhile, and Fast DDS then sends a GAP for them, so on a loaded machine the replay can
    lack a block (seen: 1490, 1510 at the start of a late bag). That part must only be increasing
    block starts; from its first block + PLANT_HISTORY_BLOCKS on (published after the match, so
    never overwritten unacknowledged while the recorder keeps up) the bag must be gap-free.
    """
    n = {}
    for t in BLOCK_TOPICS:
        idx = [int(m.first_index) for m in decoded[_full(t)]]
        gaps = [(a, b) for a, b in itertools.pairwise(idx) if b - a != BLOCK]
        if from_zero:
            assert idx == list(range(0, BLOCK * len(idx), BLOCK)), (t, idx[:3], gaps[:5])
        else:
            cut = idx[0] + PLANT_HISTORY_BLOCKS * BLOCK
            history, live = [i for i in idx if i < cut], [i for i in idx if i >= cut]
            assert all(b > a and (b - a) % BLOCK == 0 for a, b in itertools.pairwise(history)), (t, gaps[:5])
            assert live == list(range(cut, cut + BLOCK * len(live), BLOCK)), (t, idx[:3], gaps[:5])
        n[t] = len(idx)
    return n


def _live_since_ns(decoded: dict[str, list[Any]]) -> dict[str, int]:
    """Per topic: stamp of the late recorder's first block past the history replay (see above).

    The wheel switch (a separate writer, ~10 messages/s) uses the latest of the block topics' stamps.
    """
    since = {}
    for t in BLOCK_TOPICS:
        msgs = decoded[_full(t)]
        cut = int(msgs[0].first_index) + PLANT_HISTORY_BLOCKS * BLOCK
        since[t] = next(_stamp_ns(m) for m in msgs if int(m.first_index) >= cut)
    since[SWITCH] = max(since.values())
    return since


def _check_equal_to_probe(decoded: dict[str, list[Any]], received: dict[str, list[Any]],
                          *, late: bool = False) -> int:
    """Every probe message is in the bag and decodes equal; returns how many were compared.

    ``late``: only the probe messages from the end of the bag's history replay (``_live_since_ns``)
    to its last stamp of each topic (a recorder that joined late, or was stopped or killed while
    the plant ran).
    """
    compared = 0
    since = _live_since_ns(decoded) if late else {}
    for t in (*BLOCK_TOPICS, SWITCH):
        stored = {_stamp_ns(m): m for m in decoded.get(_full(t), [])}
        assert len(stored) == len(decoded.get(_full(t), [])), f"{t}: duplicate stamps in the bag"
        lo, hi = (since[t], max(stored)) if late and stored else (None, None)
        for live in received[_full(t)]:
            ns = _stamp_ns(live)
            if lo is not None and hi is not None and not lo <= ns <= hi:
                continue
            assert ns in stored, f"{t}: message stamped {ns} received live but not in the bag"
            _same(live, stored[ns], t)
            compared += 1
    return compared


# ------------------------------------------------------------------------------ tests
def _plant_stopped_by_sigint(rc: int | None, log: str) -> bool:
    """sim_plant exited 0 on SIGINT, or hit its known shutdown race (exit 1, nothing else wrong).

    sim_plant's 100 Hz timer can be inside ``publish`` when SIGINT shuts the context down: the
    RCLError "publisher's context is invalid" escapes ``rclpy.spin`` (exit 1 in 3 of 7 runs of this module
    on a loaded machine). A sim_plant bug, reported to its owner; the plant's block count is printed
    in ``main``'s ``finally`` and stays valid. Remove this tolerance once sim_plant catches it.
    """
    race = ("in _on_tick" in log and "RCLError: Failed to publish: publisher's context is invalid" in log
            and log.count("Traceback (most recent call last)") == 1)
    return rc == 0 or (rc == 1 and race)


def test_sigint_bag_holds_every_published_block(run: PlantRun) -> None:
    assert run.return_codes["main"] == 0, run.logs["main"][-2000:]
    assert _plant_stopped_by_sigint(run.return_codes["plant"], run.logs["plant"]), run.logs["plant"][-3000:]
    bag = run.bags["main"]
    decoded = _decoded(bag)  # AnyReader opens it
    blocks = _check_continuous(decoded)
    # the plant's own count: every block it published is in the bag, nothing more. The plant counts
    # a block before publishing its messages (in BLOCK_TOPICS order), so SIGINT can land inside the
    # last block: the topics that got it are then a prefix of the publish order, the rest lack it
    counts = [blocks[t] for t in BLOCK_TOPICS]
    assert all(n in (run.plant_blocks, run.plant_blocks - 1) for n in counts), (blocks, run.plant_blocks)
    assert counts == sorted(counts, reverse=True), (blocks, run.plant_blocks)
    # ... and a block the bag lacks was never sent: the live probe lacks it as well
    for t, n in blocks.items():
        assert _last_index(run.received[_full(t)]) <= (n - 1) * BLOCK, (t, n, run.plant_blocks)
    assert run.plant_blocks >= RECORD_BLOCKS
    # every message the live probe received is in the bag and decodes equal (the probe shares this
    # loaded test process, so it may itself miss the odd late-discovery block: subset, not equality)
    assert len(decoded[_full(SWITCH)]) >= len(run.received[_full(SWITCH)]) > 0
    assert _check_equal_to_probe(decoded, run.received) >= 4 * RECORD_BLOCKS
    per_topic = _check_crc_and_counts(bag)
    assert per_topic[CALIBRATION] == 1
    with open_bag(bag) as b:
        custom = b.custom_data
    counts = yaml.safe_load(custom["rbt_recorder_counts"])
    assert all(c["dropped"] == 0 and c["received"] == c["written"] for c in counts.values()), counts
    cal = yaml.safe_load(custom["calibration"])
    assert cal["topic"] == CALIBRATION and cal["message"]["inertia_jc"] == run.calibration_jc
    assert cal["message"]["stamp"] == {"sec": 12, "nanosec": 34}


def test_sigterm_writes_metadata_within_5_s(run: PlantRun) -> None:
    assert run.sigterm_to_metadata_s < CLOSE_DEADLINE_S
    assert run.return_codes["term"] == 0, run.logs["term"][-2000:]
    bag = run.bags["term"]
    decoded = _decoded(bag)
    # joined the running plant: gap-free after the transient-local history replay (<= 1 s back)
    blocks = _check_continuous(decoded, from_zero=False)
    assert min(blocks.values()) >= RECORD_BLOCKS
    # compared from the end of the history replay on: the history (<= PLANT_HISTORY_BLOCKS) is not
    assert _check_equal_to_probe(decoded, run.received, late=True) >= 4 * (RECORD_BLOCKS - PLANT_HISTORY_BLOCKS)
    _check_crc_and_counts(bag)
    with open_bag(bag) as b:
        assert yaml.safe_load(b.custom_data["calibration"])["message"]["inertia_jc"] == run.calibration_jc


def _messages_per_chunk(mcap_path: Path) -> list[int]:
    sizes = []
    with open(mcap_path, "rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    sizes.append(sum(isinstance(r, Message) for r in breakup_chunk(rec)))
        except Exception:  # the killed file ends inside a record: what came before counts
            pass
    return sizes


def _sent_to_recorder_before(run: PlantRun, decoded: dict[str, list[Any]], kill_ns: int) -> int:
    """Plant messages from the end of the recorder's history replay that were published before the kill.

    Stamps are the block's first sample time on the wall clock (real-time plant) and a block is
    published when complete (+10 ms); another 50 ms covers DDS transit and the recorder's queue.
    """
    since = _live_since_ns(decoded)
    return sum(1 for t in (*BLOCK_TOPICS, SWITCH) for m in run.received[_full(t)]
               if since[t] <= _stamp_ns(m) <= kill_ns - 60_000_000)


def _recovered_since(decoded: dict[str, list[Any]]) -> int:
    since = _live_since_ns(decoded)
    return sum(1 for t in (*BLOCK_TOPICS, SWITCH) for m in decoded.get(_full(t), []) if _stamp_ns(m) >= since[t])


def test_sigkill_then_recover_loses_at_most_the_last_chunk(run: PlantRun) -> None:
    assert run.return_codes["kill"] == -signal.SIGKILL
    assert not (run.bags["kill"] / "metadata.yaml").exists()
    decoded = _decoded(run.recovered)
    blocks = _check_continuous(decoded, from_zero=False)  # gap-free after the history replay, every topic
    _check_crc_and_counts(run.recovered)
    sent_before_kill = _sent_to_recorder_before(run, decoded, run.kill_ns)
    recovered_plant = _recovered_since(decoded)
    _check_equal_to_probe(decoded, run.received, late=True)
    chunks = _messages_per_chunk(run.bags["kill"] / "kill_0.mcap")
    assert chunks and max(chunks) > 0
    lost = sent_before_kill - recovered_plant
    # at most the open (last) chunk: the recorder closes a chunk at least every second under load, so
    # it holds no more than the largest closed chunk (+1 calibration message counted in the chunks)
    assert lost <= max(chunks), (lost, chunks, run.report.summary())
    assert min(blocks.values()) >= RECORD_BLOCKS - 110  # >= 4.4 s of the 5.5 s: at most ~1 s lost
    assert all(_stamp_ns(decoded[_full(t)][-1]) <= run.kill_ns for t in BLOCK_TOPICS)


def test_report_numbers(run: PlantRun, capsys: pytest.CaptureFixture[str]) -> None:
    """Not a check: prints the measured numbers (run with -s) for the record."""
    with capsys.disabled():
        term = _decoded(run.bags["term"])
        rec = _decoded(run.recovered)
        chunks = _messages_per_chunk(run.bags["kill"] / "kill_0.mcap")
        sent_before_kill = _sent_to_recorder_before(run, rec, run.kill_ns)
        print(f"\n[simplant] plant published {run.plant_blocks} blocks a topic; probe received "
              f"{ {t: len(run.received[_full(t)]) for t in (*BLOCK_TOPICS, SWITCH)} }")
        print(f"[simplant] main bag: { {t: n for t, n in _check_crc_and_counts(run.bags['main']).items()} }")
        print(f"[simplant] SIGTERM -> metadata.yaml {run.sigterm_to_metadata_s:.3f} s; term bag blocks "
              f"{ {t: len(term[_full(t)]) for t in BLOCK_TOPICS} }")
        rec_n = _recovered_since(rec)
        print(f"[simplant] SIGKILL: sent before kill {sent_before_kill}, recovered {rec_n}, lost "
              f"{sent_before_kill - rec_n}; closed chunks {len(chunks)}, messages/chunk max {max(chunks)} "
              f"last {chunks[-1]}")
        print(f"[simplant] timings {run.timings}")
        for name, dec in (("probe", run.received), ("main", _decoded(run.bags["main"])), ("term", term),
                          ("recovered", rec)):
            for t in BLOCK_TOPICS:
                idx = np.array([int(m.first_index) for m in dec[_full(t)]])
                gaps = [(int(idx[i]), int(idx[i + 1])) for i in np.flatnonzero(np.diff(idx) != BLOCK)]
                print(f"[simplant] {name} {t}: first {idx[0]} last {idx[-1]} n {idx.size} gaps {gaps[:6]}")
