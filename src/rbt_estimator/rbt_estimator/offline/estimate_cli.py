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
Exit codes: 0 done, 1 bad input (unreadable bag, missing sensor topics, no cell configuration), 2 usage.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator
from typing import Any

import yaml
from rbt_common.errors import BlockError, ConfigError

from rbt_estimator.core.calibration import calibrate_run, identify_drive, with_calibration
from rbt_estimator.core.config import EstimatorConfig, config_from_mapping, load_config
from rbt_estimator.core.errors import EstimatorError, InputError
from rbt_estimator.core.estimator import reestimate, run_batch, split_blocks
from rbt_estimator.core.store import load_calibration, save_calibration
from rbt_estimator.core.types import IDLER, ROLLER, CalibrationRecord, EstimateBlock, MotorEvent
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
    from rbt_bag.reader import open_bag

    with open_bag(path) as bag:
        return dict(bag.custom_data)


def resolve_cell(cell_file: str | None, bag_path: str) -> tuple[EstimatorConfig, str]:
    """The estimator configuration from ``--cell`` or the bag's recorded cell configuration."""
    if cell_file:
        return load_config(cell_file), cell_file
    text = bag_custom_data(bag_path).get(CELL_YAML_KEY)
    if not text:
        raise InputError(f"{bag_path} records no cell configuration ({CELL_YAML_KEY}) and no --cell FILE was "
                         "given: the tester's geometry and sensors are needed (see docs/interfaces.md, "
                         "cell configuration); the paper's tester is never assumed")
    tree = yaml.safe_load(text)
    if not isinstance(tree, dict):
        raise InputError(f"{bag_path}: {CELL_YAML_KEY} does not hold a mapping")
    return config_from_mapping(tree), f"{bag_path} ({CELL_YAML_KEY})"


def _topic_kind(name: str) -> str | None:
    """Match sensor topics with or without a namespace prefix (/rbt/sensors/...)."""
    for suffix, kind in _SENSOR_SUFFIXES.items():
        if name == suffix or name.endswith("/" + suffix):
            return kind
    return None


def _blocks(bag: Any) -> Iterator[Any]:
    kinds = {name: _topic_kind(name) for name in bag.topics()}
    wanted = [n for n, k in kinds.items() if k is not None]
    for m in bag.messages(topics=wanted):
        kind = kinds[m.topic]
        msg = bag.deserialize(m.data, m.msgtype)
        try:
            if kind in (ROLLER, IDLER):
                yield convert.speed_block(msg, kind)
            elif kind == "force":
                yield convert.force_block(msg)
            elif kind == "motor":
                yield convert.motor_event(msg)
            else:
                yield convert.presence_sample(msg)
        except BlockError as exc:
            print(f"estimate: skipped a malformed {m.topic} message: {exc}", file=sys.stderr)


def _check_topics(bag: Any, path: str) -> None:
    kinds = {_topic_kind(n) for n in bag.topics()}
    missing = [t for t, k in ((TOPIC_ROLLER, ROLLER), (TOPIC_FORCE, "force")) if k not in kinds]
    if missing:
        raise InputError(f"{path} has no {', '.join(missing)} topic (it has {sorted(bag.topics())})")


def run_bag(path: str, config: EstimatorConfig) -> tuple[list[EstimateBlock], int, int | None]:
    """The causal core over a bag's sensor topics and motor commands (Jc unknown); also the roller
    block size and the number of motor commands (None: the bag has no motor/command topic)."""
    from rbt_bag.reader import open_bag

    with open_bag(path) as bag:
        _check_topics(bag, path)
        has_motor = any(_topic_kind(n) == "motor" for n in bag.topics())
        blocks = list(_blocks(bag))
    sizes = [len(b) for b in blocks if getattr(b, "sensor", None) == ROLLER]
    n_motor = sum(isinstance(b, MotorEvent) for b in blocks) if has_motor else None
    return run_batch(config, blocks), (max(set(sizes), key=sizes.count) if sizes else 10), n_motor


def identify(blocks: list[EstimateBlock], config: EstimatorConfig, source: str) -> CalibrationRecord:
    stamp = blocks[0].stamp_ns if blocks else 0
    return calibrate_run(blocks, config, stamp, source)


def read_inputs(path: str) -> list[Any]:
    """The input blocks of a bag (sensor blocks, motor events, presence)."""
    from rbt_bag.reader import open_bag

    with open_bag(path) as bag:
        _check_topics(bag, path)
        return list(_blocks(bag))


def _namespace_of(bag: Any) -> str:
    for name in bag.topics():
        if _topic_kind(name) == ROLLER:
            return name[: -len(TOPIC_ROLLER)]
    return ""


def write_output(in_path: str, out_path: str, blocks: list[EstimateBlock], record: CalibrationRecord) -> int:
    """Copy IN_BAG and add estimate + calibration; returns the number of estimate messages."""
    from rbt_bag.qos import qos_profile
    from rbt_bag.reader import open_bag
    from rbt_bag.types import typestore
    from rbt_bag.writer import BagWriter

    store = typestore()
    classes = {"BrakeEstimate": store.types["rbt_msgs/msg/BrakeEstimate"],
               "InertiaCalibration": store.types["rbt_msgs/msg/InertiaCalibration"],
               "Header": store.types["std_msgs/msg/Header"],
               "Time": store.types["builtin_interfaces/msg/Time"]}
    with open_bag(in_path) as bag:
        ns = _namespace_of(bag)
        est_topic, cal_topic = ns + TOPIC_ESTIMATE, ns + TOPIC_CALIBRATION
        if est_topic in bag.topics() or cal_topic in bag.topics():
            raise InputError(f"{in_path} already holds {est_topic} or {cal_topic}: give a bag without them")
        # the input's custom metadata (cell configuration, plant record of a simulation, ...) is carried over
        writer = BagWriter(out_path, custom_metadata=dict(bag.custom_data))
        try:
            for name, info in bag.topics().items():
                writer.add_topic(name, info.msgtype, qos=info.offered_qos_profiles or None, msgdef=info.msgdef)
            writer.add_topic(est_topic, "rbt_msgs/msg/BrakeEstimate",
                             qos=[qos_profile("reliable", "volatile", "keep_last", 100)])
            writer.add_topic(cal_topic, "rbt_msgs/msg/InertiaCalibration",
                             qos=[qos_profile("reliable", "transient_local", "keep_last", 1)])
            first_ns = None
            pending = iter(blocks)
            nxt = next(pending, None)

            def log_ns(b: EstimateBlock) -> int:
                return b.stamp_ns + round((len(b) - 1) * b.sample_period_s * 1e9)

            count = 0
            for m in bag.records():  # the stored records as they are (publish times too), file order
                if first_ns is None:
                    first_ns = m.log_time_ns
                    cal = store.serialize_cdr(convert.calibration_msg(record, classes),
                                              "rbt_msgs/msg/InertiaCalibration")
                    writer.write(cal_topic, cal, first_ns, first_ns)
                while nxt is not None and log_ns(nxt) <= m.log_time_ns:
                    data = store.serialize_cdr(convert.estimate_msg(nxt, classes), "rbt_msgs/msg/BrakeEstimate")
                    writer.write(est_topic, data, m.log_time_ns, log_ns(nxt))
                    count += 1
                    nxt = next(pending, None)
                writer.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
            last = first_ns or 0
            while nxt is not None:
                last = max(last, log_ns(nxt))
                data = store.serialize_cdr(convert.estimate_msg(nxt, classes), "rbt_msgs/msg/BrakeEstimate")
                writer.write(est_topic, data, last, log_ns(nxt))
                count += 1
                nxt = next(pending, None)
        finally:
            writer.close()
    return count


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="estimate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("in_bag", metavar="IN_BAG", help="input bag directory (sensor topics)")
    p.add_argument("--out", required=True, metavar="OUT_BAG", help="new bag directory to write (must not exist)")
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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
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
        out_blocks = split_blocks(reestimate(filt, blocks, jc, zero_phase=not args.causal), block_size)
        n = write_output(args.in_bag, args.out, out_blocks, record)
        if args.save_calibration:
            save_calibration(record, args.save_calibration)
    except (EstimatorError, ConfigError, OSError) as exc:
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
