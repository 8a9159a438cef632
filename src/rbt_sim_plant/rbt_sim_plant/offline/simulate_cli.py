"""``simulate``: run a scenario offline and write the plant's topics into a rosbag2 MCAP bag.

    simulate --params FILE --scenario NAME|FILE --out BAG [--seed N] [--namespace /rbt]
             [--time-offset-ns NS] [--no-truth]

The bag holds exactly the live node's topics (``<namespace>/sensors/*``, ``<namespace>/sim/truth``)
with the same content; message stamps and log times are ``time offset + sample time`` (see
rbt_sim_plant/topics.py). Deterministic: the same parameters, scenario and seed give the same
messages. Exit codes: 0 done, 2 bad parameters/scenario/arguments, 1 any other failure.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from rbt_sim_plant.core.errors import PlantError
from rbt_sim_plant.core.params import PlantParams, load_params
from rbt_sim_plant.core.scenario import Scenario, load_scenario
from rbt_sim_plant.core.simulator import PlantSimulator
from rbt_sim_plant.topics import MSGTYPES, SENSOR_QOS_DEPTH, SwitchState, block_messages

DEFAULT_PARAMS = "paper_table1.yaml"


def default_params_file() -> Path:
    """The shipped Table 1 file (share dir when installed, else the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("rbt_sim_plant")) / "config" / DEFAULT_PARAMS
        if p.is_file():
            return p
    except Exception:
        pass
    return Path(__file__).resolve().parents[2] / "config" / DEFAULT_PARAMS


def _to_msg(ts: Any, msgtype: str, fields: dict[str, Any]) -> Any:
    """Build a rosbags message dataclass from a field dict (nested dicts for sub-messages)."""
    cls = ts.types[msgtype]
    kwargs: dict[str, Any] = {}
    for name, value in fields.items():
        if name == "header":
            kwargs[name] = ts.types["std_msgs/msg/Header"](
                stamp=ts.types["builtin_interfaces/msg/Time"](sec=value["stamp"]["sec"],
                                                              nanosec=value["stamp"]["nanosec"]),
                frame_id=value["frame_id"])
        else:
            kwargs[name] = value
    return cls(**kwargs)


def write_bag(params: PlantParams, scenario: Scenario, out: Path, seed: int = 0, *, namespace: str = "/rbt",
              time_offset_ns: int | None = None, with_truth: bool = True) -> dict[str, int]:
    """Simulate ``scenario`` and write the bag; returns message counts per topic."""
    from rbt_bag.types import typestore
    from rbt_bag.writer import BagWriter

    ts = typestore()
    ns = namespace.rstrip("/")
    offset = scenario.time_offset_ns if time_offset_ns is None else time_offset_ns
    qos = [{"history": "keep_last", "depth": SENSOR_QOS_DEPTH, "reliability": "reliable",
            "durability": "transient_local"}]
    writer = BagWriter(out, custom_metadata={
        "rbt.source": "rbt_sim_plant simulate", "rbt.scenario": scenario.name, "rbt.seed": str(seed),
        "rbt.time_offset_ns": str(offset)})
    counts: dict[str, int] = {}
    try:
        for rel, msgtype in MSGTYPES.items():
            if rel == "sim/truth" and not with_truth:
                continue
            writer.add_topic(f"{ns}/{rel}", msgtype, qos=qos)
        sim = PlantSimulator(params, scenario, seed)
        switch = SwitchState(period_ns=round(params.sensors.wheel_switch.publish_period_s * 1e9))
        while not sim.done:
            block = sim.advance_block()
            for rel, stamp_ns, fields in block_messages(block, params, offset, switch, with_truth):
                msgtype = MSGTYPES[rel]
                data = ts.serialize_cdr(_to_msg(ts, msgtype, fields), msgtype)
                writer.write(f"{ns}/{rel}", data, stamp_ns, stamp_ns)
                counts[rel] = counts.get(rel, 0) + 1
    finally:
        writer.close()
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="simulate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", type=Path, default=None,
                    help="ROS parameter YAML (default: the shipped config/paper_table1.yaml)")
    ap.add_argument("--scenario", required=True, help="scenario name (share dir) or path to a YAML file")
    ap.add_argument("--out", type=Path, required=True, help="bag directory to create (must not exist)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    ap.add_argument("--namespace", default="/rbt", help="topic prefix (default /rbt)")
    ap.add_argument("--time-offset-ns", type=int, default=None,
                    help="stamp of the scenario start in integer ns (default: the scenario's, 0)")
    ap.add_argument("--no-truth", action="store_true", help="leave out sim/truth")
    args = ap.parse_args(argv)
    try:
        params = load_params(args.params or default_params_file())
        scenario = load_scenario(args.scenario)
        if scenario.duration_s <= 0.0:
            print(f"simulate: scenario {scenario.name!r} is open-ended (duration_s = 0)", file=sys.stderr)
            return 2
        t0 = time.perf_counter()
        counts = write_bag(params, scenario, args.out, args.seed, namespace=args.namespace,
                           time_offset_ns=args.time_offset_ns, with_truth=not args.no_truth)
        dt = time.perf_counter() - t0
    except PlantError as exc:
        print(f"simulate: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        print(f"simulate: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    total = sum(counts.values())
    print(f"simulate: {scenario.name} ({scenario.duration_s:g} s, seed {args.seed}) -> {args.out}: "
          f"{total} messages in {dt:.2f} s ({scenario.duration_s / dt:.0f}x real time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
