"""`estimate IN_BAG --out OUT_BAG [--calibration-bag BAG | --calibration FILE] [--causal]`.

Copies every message of IN_BAG into the new bag OUT_BAG and adds `estimate` (BrakeEstimate
blocks) and `calibration` (InertiaCalibration), computed by the estimator core: the live node's
causal filter, then (default) the zero-phase RTS smoother over the same model; `--causal` keeps
the causal outputs, i.e. exactly what the live node would have published. The motor on/off
commands of IN_BAG's `motor/command` topic (MotorCommand) are known inputs of the filter (the
drive torque steps there; the smoother does not smooth across them); without that topic the
output says that no motor events were used.

Jc: from `--calibration FILE` (a record saved by the node or by this tool with
`--save-calibration`), else identified on the no-wheel data of `--calibration-bag`, else on the
no-wheel data of IN_BAG. When Jc cannot be identified the reason is printed, the calibration
message says it (valid = false) and the corrected values are NaN (flag NOT_CALIBRATED).
The cell configuration (geometry, sensors, wheel load: rbt_common.cell) comes from `--cell FILE`,
else from the one IN_BAG records (custom metadata ``rbt.cell_yaml``, written by the simulator and
the recorder); without either the tool refuses: it never assumes the paper's tester. Nothing of
the plant (inertias, motor, noise) is read: the calibration run identifies Jc, the load-cell zero
and noise and the drive's free-acceleration line, and the braking data of IN_BAG (or of
`--drive-bag`) the drive inertia (docs/estimator.md). The output bag keeps IN_BAG's custom metadata.
OUT_BAG (and ``--save-calibration FILE``) are written next to themselves and moved into place when
complete; an existing one is refused unless ``--force``, which replaces it as a whole (a bag
directory only, never an input).
Exit codes: 0 done, 1 bad input (unreadable bag, missing sensor topics, no cell configuration,
an output that exists without ``--force`` or cannot be written), 2 usage.

A bag with several stations (namespaces with ``sensors/roller_speed``, e.g. an axle's ``/rbt/left``
and ``/rbt/right``) is estimated station by station: each with its own cell configuration (its
``rbt.cell_yaml[NAMESPACE]`` record, rbt_common.stations, else the shared one, else ``--cell``),
its own Jc (identified on its own no-wheel data, or on the same station of ``--calibration-bag``;
``--calibration FILE`` holds one station's record and is refused) and its drive inertia; the
output gets ``<namespace>/estimate`` and ``<namespace>/calibration`` for every station.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import gc
import math
import os
import sys
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rbt_common.errors import BlockError, ConfigError, OutputError
from rbt_common.outputs import check_output, staged_output
from rbt_common.stations import station_key, station_metadata

from rbt_estimator.core.calibration import calibrate_run, identify_drive, with_calibration
from rbt_estimator.core.config import EstimatorConfig, config_from_mapping, load_config
from rbt_estimator.core.errors import EstimatorError, InputError
from rbt_estimator.core.estimator import reestimate, run_batch, split_blocks
from rbt_estimator.core.store import load_calibration, save_calibration
from rbt_estimator.core.types import (
    IDLER,
    ROLLER,
    CalibrationRecord,
    EstimateBlock,
    ForceBlock,
    MotorEvent,
    PresenceSample,
    SpeedBlock,
)
from rbt_estimator.ros import convert

TOPIC_ROLLER = "sensors/roller_speed"
TOPIC_IDLER = "sensors/idler_speed"
TOPIC_FORCE = "sensors/load_cell"
TOPIC_PRESENCE = "sensors/wheel_present"
TOPIC_ESTIMATE = "estimate"
TOPIC_CALIBRATION = "calibration"
TOPIC_MOTOR = "motor/command"
_SENSOR_SUFFIXES = {TOPIC_ROLLER: ROLLER, TOPIC_IDLER: IDLER, TOPIC_FORCE: "force", TOPIC_PRESENCE: "presence",
                    TOPIC_MOTOR: "motor"}


#: custom-metadata key of the cell configuration a bag records (ROS parameter YAML)
CELL_YAML_KEY = "rbt.cell_yaml"


def bag_custom_data(path: str) -> dict[str, str]:
    """The bag's custom metadata (empty when it has none)."""
    return dict(_read_bag(path).custom_data)


def resolve_cell(cell_file: str | None, bag_path: str, namespace: str | None = None) -> tuple[EstimatorConfig, str]:
    """The estimator configuration from ``--cell`` or the bag's recorded cell configuration (of the
    station ``namespace`` when given: its own record, else the shared one)."""
    if cell_file:
        return load_config(cell_file), cell_file
    custom = bag_custom_data(bag_path)
    key = CELL_YAML_KEY
    if namespace is not None:
        if station_key(CELL_YAML_KEY, namespace) in custom:
            key = station_key(CELL_YAML_KEY, namespace)
        custom = station_metadata(custom, namespace)
    text = custom.get(CELL_YAML_KEY)
    if not text:
        raise InputError(f"{bag_path} records no cell configuration ({CELL_YAML_KEY}) and no --cell FILE was "
                         "given: the tester's geometry and sensors are needed (see docs/interfaces.md, "
                         "cell configuration); the paper's tester is never assumed")
    tree = yaml.safe_load(text)
    if not isinstance(tree, dict):
        raise InputError(f"{bag_path}: {CELL_YAML_KEY} does not hold a mapping")
    return config_from_mapping(tree), f"{bag_path} ({key})"


def _topic_kind(name: str, namespace: str | None = None) -> str | None:
    """Match sensor topics with or without a namespace prefix (/rbt/sensors/...); with ``namespace``,
    only that station's (``<namespace>/sensors/...``)."""
    for suffix, kind in _SENSOR_SUFFIXES.items():
        if namespace is not None:
            if name == f"{namespace.rstrip('/')}/{suffix}":
                return kind
        elif name == suffix or name.endswith("/" + suffix):
            return kind
    return None


def stations_of(bag: Any) -> list[str]:
    """The station namespaces of a bag: every prefix with a ``sensors/roller_speed`` topic, sorted."""
    return sorted(name[: -len(TOPIC_ROLLER)].rstrip("/") for name in bag.topics()
                  if name == TOPIC_ROLLER or name.endswith("/" + TOPIC_ROLLER))


def _blocks(bag: Any, namespace: str | None = None) -> list[Any]:
    """The estimator inputs of a bag in log-time order (speed and force blocks, presence samples,
    motor events): the sensor topics read in one pass and decoded column-wise (rbt_bag.cdr, numpy
    views on the CDR arrays). A topic whose stored schema cannot decode it is skipped, said on stderr.
    ``namespace``: only that station's topics."""
    from rbt_bag.errors import SchemaWarning

    kinds = {name: _topic_kind(name, namespace) for name in bag.topics()}
    wanted = [n for n, k in kinds.items() if k is not None]
    for name, info in bag.unreadable_topics().items():
        if name in wanted:
            print(f"estimate: skipped topic {name} ({info.msgtype}): {info.problem}", file=sys.stderr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SchemaWarning)  # said above
        data = bag.read_columns(wanted)
    its = [iter(_topic_blocks(kinds[t], t, data.columns[t])) for t in data.topics]
    return [b for b in (next(its[k]) for k in data.order.tolist()) if b is not None]


def _topic_blocks(kind: str | None, topic: str, cols: dict[str, Any]) -> list[Any]:
    """The blocks of one topic's columns (the fields rbt_tools.sensor_blocks converts, row by row);
    None for a malformed message (said on stderr)."""
    n = len(cols["header.stamp.sec"])
    stamps = (np.asarray(cols["header.stamp.sec"], dtype=np.int64) * 1_000_000_000
              + np.asarray(cols["header.stamp.nanosec"], dtype=np.int64)).tolist()

    def col(name: str, default: float = math.nan) -> list[Any]:
        c = cols.get(name)
        return [default] * n if c is None else (c.tolist() if isinstance(c, np.ndarray) else list(c))

    rows: Any
    if kind in (ROLLER, IDLER):
        make: Any = functools.partial(SpeedBlock, kind)
        rows = zip(stamps, col("first_index"), col("sample_period"), cols["angular_velocity"], cols["count"],
                   col("counts_per_revolution"), strict=True)
    elif kind == "force":
        make = ForceBlock
        rows = zip(stamps, col("first_index"), col("sample_period"), cols["force"], col("range_min"),
                   col("range_max"), strict=True)
    elif kind == "motor":
        make = MotorEvent
        rows = zip(stamps, [bool(v) for v in col("enable")], strict=True)
    else:
        make = PresenceSample
        rows = zip(stamps, [bool(v) for v in col("present")], strict=True)
    out: list[Any] = []
    for row in rows:
        try:
            out.append(make(*row))
        except BlockError as exc:
            print(f"estimate: skipped a malformed {topic} message: {exc}", file=sys.stderr)
            out.append(None)
    return out


@dataclass
class _BagInputs:
    """What a run needs of an input bag, read once: custom metadata, estimator inputs, motor topic,
    and the open bag (the output copies it: opening parses the metadata, rosbags' YAML is slow)."""

    bag: Any
    custom_data: dict[str, str]
    blocks: list[Any] | None = None
    has_motor: bool = False
    #: one station's inputs of a several-station bag: namespace -> (blocks, has a motor/command topic)
    station_blocks: dict[str, tuple[list[Any], bool]] = field(default_factory=dict)


#: input bags read in this process: path -> (file signature, inputs); a rewritten bag is read again
_INPUTS: dict[str, tuple[tuple[Any, ...], _BagInputs]] = {}
_MAX_INPUTS = 4


def _signature(path: str) -> tuple[Any, ...]:
    p = Path(path)
    files = sorted(p.iterdir()) if p.is_dir() else [p]
    stats = [(f.name, f.stat()) for f in files]
    return tuple((name, st.st_size, st.st_mtime_ns) for name, st in stats)


def _read_bag(path: str, with_blocks: bool = False, namespace: str | None = None) -> _BagInputs:
    """The inputs of the bag at ``path``, each part read at most once per process and bag state
    (``namespace``: one station's blocks, in ``station_blocks``)."""
    from rbt_bag.reader import open_bag

    key = os.path.realpath(path)
    try:
        sig = _signature(path)
    except OSError:
        sig = ()
    cached = _INPUTS.get(key)
    if cached is not None and cached[0] == sig and sig:
        inputs = cached[1]
    else:
        if cached is not None:
            _drop_input(key)
        inputs = _BagInputs(open_bag(path), {})
        inputs.custom_data = dict(inputs.bag.custom_data)
        _INPUTS[key] = (sig, inputs)
        while len(_INPUTS) > _MAX_INPUTS:
            _drop_input(next(iter(_INPUTS)))
    if with_blocks and namespace is not None:
        if namespace not in inputs.station_blocks:
            _check_topics(inputs.bag, path, namespace)
            with _gc_paused():
                inputs.station_blocks[namespace] = (
                    _blocks(inputs.bag, namespace),
                    any(_topic_kind(n, namespace) == "motor" for n in inputs.bag.topics()))
    elif with_blocks and inputs.blocks is None:
        _check_topics(inputs.bag, path)
        inputs.has_motor = any(_topic_kind(n) == "motor" for n in inputs.bag.topics())
        with _gc_paused():
            inputs.blocks = _blocks(inputs.bag)
    return inputs


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """No cyclic garbage collection while a bag is read or written: it allocates ~10^5 objects
    that live until the end of the run (blocks, message bytes), which the collector would scan
    over and over for nothing."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _drop_input(key: str) -> None:
    _sig, inputs = _INPUTS.pop(key)
    inputs.bag.close()


def _open_input(path: str) -> Any:
    """The input bag for the copy: the one read before (taken out of the cache), else opened; the
    caller closes it."""
    from rbt_bag.reader import open_bag

    key = os.path.realpath(path)
    cached = _INPUTS.pop(key, None)
    try:
        sig = _signature(path)
    except OSError:
        sig = ()
    if cached is not None and cached[0] == sig and sig:
        return cached[1].bag
    if cached is not None:
        cached[1].bag.close()
    return open_bag(path)


def _check_topics(bag: Any, path: str, namespace: str | None = None) -> None:
    kinds = {_topic_kind(n, namespace) for n in bag.topics()}
    missing = [t for t, k in ((TOPIC_ROLLER, ROLLER), (TOPIC_FORCE, "force")) if k not in kinds]
    if missing:
        where = f" for the station {namespace}" if namespace is not None else ""
        raise InputError(f"{path} has no {', '.join(missing)} topic{where} (it has {sorted(bag.topics())})")


def _inputs_of(path: str, namespace: str | None) -> tuple[list[Any], bool]:
    inputs = _read_bag(path, with_blocks=True, namespace=namespace)
    if namespace is not None:
        return inputs.station_blocks[namespace]
    return inputs.blocks or [], inputs.has_motor


def run_bag(path: str, config: EstimatorConfig, namespace: str | None = None
            ) -> tuple[list[EstimateBlock], int, int | None]:
    """The causal core over a bag's sensor topics and motor commands (Jc unknown); also the roller
    block size and the number of motor commands (None: the bag has no motor/command topic).
    ``namespace``: one station of a several-station bag."""
    blocks, has_motor = _inputs_of(path, namespace)
    sizes = [len(b) for b in blocks if getattr(b, "sensor", None) == ROLLER]
    n_motor = sum(isinstance(b, MotorEvent) for b in blocks) if has_motor else None
    return run_batch(config, blocks), (max(set(sizes), key=sizes.count) if sizes else 10), n_motor


def identify(blocks: list[EstimateBlock], config: EstimatorConfig, source: str) -> CalibrationRecord:
    stamp = blocks[0].stamp_ns if blocks else 0
    return calibrate_run(blocks, config, stamp, source)


def read_inputs(path: str, namespace: str | None = None) -> list[Any]:
    """The input blocks of a bag (sensor blocks, motor events, presence); ``namespace``: one station's."""
    return list(_inputs_of(path, namespace)[0])


def _namespace_of(bag: Any) -> str:
    for name in bag.topics():
        if _topic_kind(name) == ROLLER:
            return name[: -len(TOPIC_ROLLER)]
    return ""


_ESTIMATE_TYPE = "rbt_msgs/msg/BrakeEstimate"
#: BrakeEstimate sequence field <- EstimateBlock array, as convert.estimate_msg maps them (checked below)
_ESTIMATE_ARRAYS = {"roller_angular_acceleration": "roller_alpha_rad_s2", "slip": "slip",
                    "brake_force": "brake_force_n", "brake_force_corrected": "brake_force_corrected_n", "mu": "mu",
                    "mu_corrected": "mu_corrected", "mu_tire": "mu_tire",
                    "roller_angular_velocity": "roller_omega_rad_s", "idler_angular_velocity": "idler_omega_rad_s"}


def _classes(store: Any) -> dict[str, Any]:
    return {"BrakeEstimate": store.types[_ESTIMATE_TYPE],
            "InertiaCalibration": store.types["rbt_msgs/msg/InertiaCalibration"],
            "Header": store.types["std_msgs/msg/Header"], "Time": store.types["builtin_interfaces/msg/Time"]}


def _last_sample_ns(stamp_ns: Any, n: Any, period_s: float) -> Any:
    """Stamp of the last sample of a message (its log and publish time)."""
    return stamp_ns + np.rint((n - 1) * period_s * 1e9).astype(np.int64)


def _rows_of(a: Any, starts: Any, length: int) -> Any:
    """The slices a[s:s + length] for s in starts as the rows of a 2-D array (one reshape when consecutive)."""
    a = np.asarray(a)
    if len(starts) == 1 or bool(np.all(np.diff(starts) == length)):
        first = int(starts[0])
        return a[first:first + len(starts) * length].reshape(len(starts), length)
    return np.stack([a[s:s + length] for s in starts.tolist()])


def _estimate_columns(store: Any, blocks: list[EstimateBlock], size: int | None) -> tuple[list[bytes], list[int]]:
    """BrakeEstimate CDR and last-sample stamps of ``blocks`` cut into messages of ``size`` samples
    aligned on first_index % size == 0 (core.split_blocks' cut; None: one message per block), encoded
    column-wise (rbt_bag.cdr) from slices of the blocks' arrays."""
    from rbt_bag.cdr import encode_columns

    datas: list[bytes] = []
    ends: list[int] = []
    for b in blocks:
        n = len(b)
        if not n:
            continue
        if size is None:
            starts = np.zeros(1, dtype=np.int64)
        else:
            c0 = min(n, size - b.first_index % size)
            starts = np.concatenate([[0], np.arange(c0, n, size)]).astype(np.int64)
        lengths = np.diff(np.append(starts, n))
        stamps = b.stamp_ns + np.rint(starts * (b.sample_period_s * 1e9)).astype(np.int64)
        part_datas: list[bytes] = [b""] * len(starts)
        for length in np.unique(lengths).tolist():
            rows = np.flatnonzero(lengths == length)
            cut = functools.partial(_rows_of, starts=starts[rows], length=length)
            status = cut(np.asarray(b.sample_status, dtype=np.uint32))
            st = stamps[rows]
            cols: dict[str, Any] = {
                "header.stamp.sec": st // 1_000_000_000, "header.stamp.nanosec": st % 1_000_000_000,
                "header.frame_id": "roller", "first_index": b.first_index + starts[rows],
                "sample_period": float(b.sample_period_s), "inertia_jc": float(b.inertia_jc_kg_m2),
                "status": np.bitwise_or.reduce(status, axis=1) if length else np.zeros(len(rows), np.uint32),
                "sample_status": status, "load_cell_zero": float(b.load_cell_zero_n),
                **{f: cut(getattr(b, attr)) for f, attr in _ESTIMATE_ARRAYS.items()}}
            for r, d in zip(rows.tolist(), encode_columns(store, _ESTIMATE_TYPE, len(rows), cols), strict=True):
                part_datas[r] = d
        datas.extend(part_datas)
        ends.extend(_last_sample_ns(stamps, lengths, b.sample_period_s).tolist())
    return datas, ends


def _estimate_messages(store: Any, blocks: list[EstimateBlock], size: int | None) -> tuple[list[bytes], list[int]]:
    """(CDR, last-sample stamp) of every BrakeEstimate to write: column-wise when its first message is
    byte-identical to convert.estimate_msg + rosbags' serialize_cdr of core.split_blocks' first piece
    (the field mapping above is checked, not trusted), else message by message that way."""
    nonempty = [b for b in blocks if len(b)]
    if not nonempty:
        return [], []
    b0 = nonempty[0]
    arrays = [f.name for f in dataclasses.fields(b0) if isinstance(getattr(b0, f.name), np.ndarray)]
    head = dataclasses.replace(b0, **{f: getattr(b0, f)[:len(b0) if size is None else
                                                        min(len(b0), size - b0.first_index % size)] for f in arrays})
    piece = head if size is None else split_blocks([head], size)[0]
    reference = bytes(store.serialize_cdr(convert.estimate_msg(piece, _classes(store)), _ESTIMATE_TYPE))
    try:
        datas, ends = _estimate_columns(store, nonempty, size)
        if datas[0] == reference:
            return datas, ends
    except (AttributeError, KeyError, ValueError, TypeError, NotImplementedError):
        pass  # a field the column mapping does not know: the per-message path below
    pieces = split_blocks(nonempty, size) if size is not None else nonempty
    classes = _classes(store)
    return ([bytes(store.serialize_cdr(convert.estimate_msg(p, classes), _ESTIMATE_TYPE)) for p in pieces],
            [int(_last_sample_ns(p.stamp_ns, len(p), p.sample_period_s)) for p in pieces])


def write_output(in_path: str, out_path: str, blocks: list[EstimateBlock], record: CalibrationRecord,
                 block_size: int | None = None, *, namespace: str | None = None) -> int:
    """Copy IN_BAG (its stored records as they are, every topic with its stored schema) and add
    estimate + calibration, the estimates cut into messages of ``block_size`` samples (None: one per
    block); returns the number of estimate messages. ``namespace``: the station they belong to
    (default: the bag's first roller topic's)."""
    from rbt_bag.qos import qos_profile
    from rbt_bag.types import typestore
    from rbt_bag.writer import BagWriter

    store = typestore()
    bag = _open_input(in_path)
    try:
        ns = _namespace_of(bag) if namespace is None else namespace.rstrip("/") + "/"
        est_topic, cal_topic = ns + TOPIC_ESTIMATE, ns + TOPIC_CALIBRATION
        if est_topic in bag.topics() or cal_topic in bag.topics():
            raise InputError(f"{in_path} already holds {est_topic} or {cal_topic}: give a bag without them")
        with _gc_paused():
            datas, ends = _estimate_messages(store, blocks, block_size)
        # the input's custom metadata (cell configuration, plant record of a simulation, ...) is carried over
        writer = BagWriter(out_path, custom_metadata=dict(bag.custom_data), recorded_by="offline estimate",
                           chunk_size_bytes=1 << 20, chunk_interval_s=None)  # no crash window to bound offline
        try:
            for name, info in bag.topics().items():
                writer.add_topic(name, info.msgtype, qos=info.offered_qos_profiles or None, msgdef=info.msgdef,
                                 schema_encoding=info.schema_encoding,
                                 type_description_hash=info.type_description_hash)
            writer.add_topic(est_topic, _ESTIMATE_TYPE, qos=[qos_profile("reliable", "volatile", "keep_last", 100)])
            writer.add_topic(cal_topic, "rbt_msgs/msg/InertiaCalibration",
                             qos=[qos_profile("reliable", "transient_local", "keep_last", 1)])
            cal = bytes(store.serialize_cdr(convert.calibration_msg(record, _classes(store)),
                                            "rbt_msgs/msg/InertiaCalibration"))
            with _gc_paused():
                n = _copy_with_estimates(bag, writer, est_topic=est_topic, cal_topic=cal_topic, cal=cal,
                                         datas=datas, ends=ends)
        finally:
            writer.close()
    finally:
        bag.close()
    return n


def _copy_with_estimates(bag: Any, writer: Any, *, est_topic: str, cal_topic: str, cal: bytes, datas: list[bytes],
                         ends: list[int]) -> int:
    """Every stored record of ``bag`` in log-time order (publish times too), the calibration at the
    first one's log time and each estimate just before the first record at or after its last
    sample (log time = that record's; after the last record: its own stamp), written a batch at a
    time (BagWriter.write_batch)."""
    ends_arr = np.asarray(ends, dtype=np.int64)
    n = len(datas)
    if n and bool((np.diff(ends_arr) < 0).any()):
        raise ValueError("estimate messages out of order")  # blocks come in stamp order
    k = 0
    first_ns: int | None = None
    for batch in bag.record_batches():
        logs = batch.log_time_ns
        if first_ns is None:
            first_ns = int(logs[0])
            writer.write(cal_topic, cal, first_ns, first_ns)
        hi = int(np.searchsorted(ends_arr, logs[-1], side="right"))  # estimates due within this batch
        if hi == k:
            writer.write_batch(batch.topics, batch.data, logs, batch.publish_time_ns)
            continue
        pos = np.searchsorted(logs, ends_arr[k:hi], side="left")  # the record each one goes before
        key = np.concatenate([2 * pos, 2 * np.arange(len(logs)) + 1])
        order = np.argsort(key, kind="stable").tolist()
        topics = [est_topic] * (hi - k) + batch.topics
        payload = datas[k:hi] + batch.data
        all_logs = np.concatenate([logs[pos], logs])[order]
        all_pubs = np.concatenate([ends_arr[k:hi], batch.publish_time_ns])[order]
        writer.write_batch([topics[j] for j in order], [payload[j] for j in order], all_logs, all_pubs)
        k = hi
    if k < n:  # after the last record (or none): at their own stamps, never before the first record
        tail = ends_arr[k:]
        writer.write_batch([est_topic] * (n - k), datas[k:], np.maximum.accumulate(np.maximum(tail, first_ns or 0)),
                           tail)
    return n


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="estimate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("in_bag", metavar="IN_BAG", help="input bag directory (sensor topics)")
    p.add_argument("--out", required=True, metavar="OUT_BAG",
                   help="new bag directory to write (an existing one is refused unless --force)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing OUT_BAG / --save-calibration FILE as a whole")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--calibration-bag", metavar="BAG", help="identify Jc on the no-wheel spin-up in this bag")
    g.add_argument("--calibration", metavar="FILE", help="use this calibration record (JSON)")
    p.add_argument("--causal", action="store_true", help="the live node's causal outputs (default: zero-phase)")
    p.add_argument("--cell", metavar="FILE", help="cell configuration (parameter YAML with a `cell` section; "
                   "default: the one IN_BAG records)")
    p.add_argument("--drive-bag", metavar="BAG", help="identify the drive inertia on the braking data of this bag "
                   "(default: IN_BAG's own)")
    p.add_argument("--save-calibration", metavar="FILE", help="also write the calibration record used (JSON)")
    return p


@dataclass
class _StationResult:
    """One station of a several-station bag, estimated."""

    namespace: str
    blocks: list[EstimateBlock]
    record: CalibrationRecord
    block_size: int
    n_motor: int | None
    note: str


def _estimate_station(args: argparse.Namespace, ns: str) -> _StationResult:
    """The single-station pipeline of :func:`main` for the station ``ns`` of IN_BAG."""
    config, cell_source = resolve_cell(args.cell, args.in_bag, ns)
    blocks, block_size, n_motor = run_bag(args.in_bag, config, ns)
    if not blocks:
        raise InputError(f"{args.in_bag} {ns}: no roller samples to estimate from")
    if args.calibration_bag:
        if ns not in stations_of(_read_bag(args.calibration_bag).bag):
            raise InputError(f"--calibration-bag {args.calibration_bag} has no station {ns}: each station's Jc is "
                             "identified on the same station's no-wheel data")
        record = identify(run_bag(args.calibration_bag, config, ns)[0], config, f"{args.calibration_bag} {ns}")
    else:
        record = identify(blocks, config, f"{args.in_bag} {ns}")
    jc = record.inertia_jc_kg_m2 if record.valid else math.nan
    note = f"{ns}: cell configuration from {cell_source}"
    if not record.valid:
        print(f"estimate: {ns}: Jc not identified, corrected values are NaN: {record.message}", file=sys.stderr)
    elif not math.isfinite(record.drive_inertia_kg_m2):
        drive_src = args.drive_bag or args.in_bag
        try:
            record = identify_drive(record, config, read_inputs(drive_src, ns), f"{drive_src} {ns}")
        except EstimatorError as exc:
            note += f"; drive inertia not identified ({exc}): kinematic filter"
    filt = with_calibration(config, record)
    if filt is not config:
        blocks, _, _ = run_bag(args.in_bag, filt, ns)
    if filt.use_drive_model:
        note += f"; drive J_d = {record.drive_inertia_kg_m2:.4g} +- {record.drive_inertia_stddev_kg_m2:.2g} kg m^2"
    return _StationResult(ns, reestimate(filt, blocks, jc, zero_phase=not args.causal), record, block_size, n_motor,
                          note)


def _main_stations(args: argparse.Namespace, stations: list[str]) -> int:
    """Several stations: each estimated on its own, written one after the other into the copy."""
    import shutil
    import tempfile

    if args.calibration:
        raise InputError(f"{args.in_bag} holds {len(stations)} stations ({', '.join(stations)}) and a calibration "
                         "record is one station's: identify each station's Jc on its own no-wheel data (the default) "
                         "or on --calibration-bag BAG")
    if args.save_calibration:
        raise InputError("--save-calibration writes one record: not for a bag with several stations")
    results = [_estimate_station(args, ns) for ns in stations]
    with tempfile.TemporaryDirectory(prefix="estimate_") as tmp, \
            staged_output(args.out, force=args.force, kind="bag", inputs=_inputs(args)) as out:
        src = args.in_bag
        n = 0
        for i, r in enumerate(results):
            dst = str(out) if i == len(results) - 1 else str(Path(tmp) / f"step{i}")
            n += write_output(src, dst, r.blocks, r.record, r.block_size, namespace=r.namespace)
            if src != args.in_bag:
                shutil.rmtree(src, ignore_errors=True)
            src = dst
    mode = "causal" if args.causal else "zero-phase"
    for r in results:
        jc_txt = (f"Jc = {r.record.inertia_jc_kg_m2:.5f} +- {r.record.inertia_jc_stddev_kg_m2:.5f} kg m^2"
                  if r.record.valid else "Jc not identified")
        motor_txt = "no motor events (no motor/command topic)" if r.n_motor is None else f"{r.n_motor} motor commands"
        print(f"estimate: {r.note}", file=sys.stderr)
        print(f"estimate: {r.namespace}: {sum(len(b) for b in r.blocks)} samples ({mode}); {jc_txt}; {motor_txt}")
    print(f"estimate: {len(results)} stations, {n} estimate messages; wrote {args.out}")
    return 0


def _inputs(args: argparse.Namespace) -> list[str]:
    """The input paths an output must not replace."""
    return [p for p in (args.in_bag, args.calibration_bag, args.calibration, args.drive_bag, args.cell) if p]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        check_output(args.out, force=args.force, kind="bag", inputs=_inputs(args))
        if args.save_calibration:
            check_output(args.save_calibration, force=args.force, kind="file", option="--save-calibration",
                         inputs=_inputs(args))
            if Path(args.save_calibration).resolve() == Path(args.out).resolve():
                raise OutputError("--save-calibration and --out name the same path")
    except OutputError as exc:
        print(f"estimate: error: {exc}", file=sys.stderr)
        return 1
    try:
        stations = stations_of(_read_bag(args.in_bag).bag)
        if len(stations) > 1:
            return _main_stations(args, stations)
        config, cell_source = resolve_cell(args.cell, args.in_bag)
        blocks, block_size, n_motor = run_bag(args.in_bag, config)
        if not blocks:
            raise InputError(f"{args.in_bag}: no roller samples to estimate from")
        if n_motor is None:
            print(f"estimate: {args.in_bag} has no {TOPIC_MOTOR} topic: no motor events used (a motor switch "
                  "inside the data is smoothed over)", file=sys.stderr)
        if args.calibration:
            record = load_calibration(args.calibration)
        elif args.calibration_bag:
            record = identify(run_bag(args.calibration_bag, config)[0], config, str(args.calibration_bag))
        else:
            record = identify(blocks, config, str(args.in_bag))
        jc = record.inertia_jc_kg_m2 if record.valid else math.nan
        drive_note = ""
        if not record.valid:
            print(f"estimate: Jc not identified, corrected values are NaN: {record.message}", file=sys.stderr)
        elif not math.isfinite(record.drive_inertia_kg_m2):
            drive_src = args.drive_bag or args.in_bag
            try:
                record = identify_drive(record, config, read_inputs(drive_src), str(drive_src))
            except EstimatorError as exc:
                drive_note = f"; drive inertia not identified ({exc}): kinematic filter"
        filt = with_calibration(config, record)
        if filt is not config:
            blocks, _, _ = run_bag(args.in_bag, filt)
        out_blocks = reestimate(filt, blocks, jc, zero_phase=not args.causal)
        with contextlib.ExitStack() as stack:  # both outputs complete, or neither replaced
            out = stack.enter_context(staged_output(args.out, force=args.force, kind="bag", inputs=_inputs(args)))
            if args.save_calibration:
                cal_out = stack.enter_context(staged_output(args.save_calibration, force=args.force, kind="file",
                                                            option="--save-calibration", inputs=_inputs(args)))
                save_calibration(record, cal_out)
            n = write_output(args.in_bag, str(out), out_blocks, record, block_size)  # cut like the node's blocks
    except (EstimatorError, ConfigError, OSError, OutputError) as exc:
        print(f"estimate: error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        # rbt_bag errors (unreadable/damaged bag, existing output) are reported, not dumped
        if type(exc).__module__.startswith("rbt_bag"):
            print(f"estimate: error: {exc}", file=sys.stderr)
            return 1
        raise
    if filt.use_drive_model:
        drive_note = (f"; drive J_d = {record.drive_inertia_kg_m2:.4g} +- {record.drive_inertia_stddev_kg_m2:.2g} "
                      f"kg m^2, slope {filt.drive_damping_nm_s_rad:.4g} N m s/rad")
    print(f"estimate: cell configuration from {cell_source}{drive_note}", file=sys.stderr)
    mode = "causal" if args.causal else "zero-phase"
    jc_txt = f"Jc = {record.inertia_jc_kg_m2:.5f} +- {record.inertia_jc_stddev_kg_m2:.5f} kg m^2" if record.valid \
        else "Jc not identified"
    motor_txt = "no motor events (no motor/command topic)" if n_motor is None else f"{n_motor} motor commands"
    print(f"estimate: {sum(len(b) for b in out_blocks)} samples in {n} estimate messages ({mode}); {jc_txt}; "
          f"{motor_txt}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
