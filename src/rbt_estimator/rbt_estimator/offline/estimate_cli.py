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
Exit codes: 0 done, 1 bad input (unreadable bag, missing sensor topics), 2 usage.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rbt_estimator.core.config import EstimatorConfig, load_config
from rbt_estimator.core.errors import EstimatorError, InputError
from rbt_estimator.core.estimator import inertia_samples, reestimate, run_batch, split_blocks
from rbt_estimator.core.inertia import calibrate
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


def default_params_file() -> Path | None:
    """The shipped paper_table1.yaml (installed share/ of rbt_sim_plant, else the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("rbt_sim_plant")) / "config/paper_table1.yaml"
        if p.exists():
            return p
    except Exception:
        pass
    p = Path(__file__).resolve().parents[3] / "rbt_sim_plant/config/paper_table1.yaml"
    return p if p.exists() else None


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
                yield convert.presence(msg)
        except InputError as exc:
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
    return calibrate(inertia_samples(blocks, config), config, stamp, source)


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
        writer = BagWriter(out_path)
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
            for m in bag.messages():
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
    p.add_argument("--params", metavar="FILE", help="ROS parameter YAML of the tester (default: paper_table1.yaml)")
    p.add_argument("--save-calibration", metavar="FILE", help="also write the calibration record used (JSON)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params = args.params or default_params_file()
        config = load_config(params) if params else EstimatorConfig()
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
        if not record.valid:
            print(f"estimate: Jc not identified, corrected values are NaN: {record.message}", file=sys.stderr)
        out_blocks = split_blocks(reestimate(config, blocks, jc, zero_phase=not args.causal), block_size)
        n = write_output(args.in_bag, args.out, out_blocks, record)
        if args.save_calibration:
            save_calibration(record, args.save_calibration)
    except (EstimatorError, OSError) as exc:
        print(f"estimate: error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        # rbt_bag errors (unreadable/damaged bag, existing output) are reported, not dumped
        if type(exc).__module__.startswith("rbt_bag"):
            print(f"estimate: error: {exc}", file=sys.stderr)
            return 1
        raise
    mode = "causal" if args.causal else "zero-phase"
    jc_txt = f"Jc = {record.inertia_jc_kg_m2:.5f} +- {record.inertia_jc_stddev_kg_m2:.5f} kg m^2" if record.valid \
        else "Jc not identified"
    motor_txt = "no motor events (no motor/command topic)" if n_motor is None else f"{n_motor} motor commands"
    print(f"estimate: {sum(len(b) for b in out_blocks)} samples in {n} estimate messages ({mode}); {jc_txt}; "
          f"{motor_txt}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
