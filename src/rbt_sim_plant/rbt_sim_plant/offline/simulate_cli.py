"""``simulate``: run a scenario offline and write the plant's topics into a rosbag2 MCAP bag.

    simulate [--cell FILE] [--plant FILE] --scenario NAME|FILE --out BAG [--force] [--seed N]
             [--namespace /rbt] [--time-offset-ns NS] [--no-truth]

``--cell``: the cell configuration (default: rbt_common's ``config/cells/paper_tester.yaml``);
``--plant``: the plant model (default: this package's ``config/plant/paper_plant.yaml``).
The bag holds exactly the live node's topics (``<namespace>/sensors/*``, ``<namespace>/sim/truth``)
with the same content; message stamps and log times are ``time offset + sample time`` (see
rbt_sim_plant/topics.py). Its custom metadata records both configurations as resolved ROS
parameter files, ``rbt.cell_yaml`` (section ``cell:``) and ``rbt.plant_yaml`` (section
``plant:``; :func:`rbt_sim_plant.core.params.params_from_records` reads them back), plus
``rbt.source``, ``rbt.scenario``, ``rbt.seed`` and ``rbt.time_offset_ns``. Time base: the stamp of
the scenario start is ``--time-offset-ns``, else the scenario's ``time_offset_ns`` when it sets one,
else the wall clock when the command starts, so Foxglove, PlotJuggler and ``ros2 bag info`` show
real dates (``--time-offset-ns 0`` gives the old 1970 stamps). Deterministic: the same
parameters, scenario, seed and time offset give the same messages. The bag is written next to
``--out`` and moved into place when complete; an existing ``--out`` is refused unless ``--force``
(which replaces a previous bag as a whole, never another directory). Exit codes: 0 done, 2 bad
parameters/scenario/arguments, 1 any other failure (``--out`` exists without ``--force``, cannot
be written, ...).

An axle scenario (a scenario file with an ``axle:`` section, rbt_sim_plant/core/axle.py) writes
one bag holding both stations, ``<namespace>/left/...`` and ``<namespace>/right/...``, each with its
own sensor topics and ``sim/truth`` (``--left-cell``/``--right-cell`` and ``--left-plant``/
``--right-plant`` replace ``--cell``/``--plant`` for one side; the scenario's per-side overrides
apply on top). Its custom metadata records each station's configuration under the station's key
(``rbt.cell_yaml[/rbt/left]``, ``rbt.plant_yaml[/rbt/left]``, rbt_common.stations), the shared
``rbt.cell_yaml``/``rbt.plant_yaml`` only when both stations have the same, and the axle as
simulated (``rbt.axle_yaml``: per-side brake gain, delay, ovality, binding; the brakes' truth).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rbt_common.cell import cell_to_yaml
from rbt_common.errors import OutputError
from rbt_common.outputs import check_output, staged_output
from rbt_common.stamps import s_to_ns
from rbt_common.stations import station_key
from rbt_tools.stamps import time_msg

from rbt_sim_plant.core.axle import (
    SIDES,
    AxleScenario,
    AxleSimulator,
    axle_record,
    load_axle_scenario,
    side_params,
    station_namespaces,
)
from rbt_sim_plant.core.errors import ConfigError, PlantError, SimulationError
from rbt_sim_plant.core.params import PlantParams, load_params, plant_to_yaml, shipped_cell_file, shipped_plant_file
from rbt_sim_plant.core.scenario import Scenario, load_scenario
from rbt_sim_plant.core.simulator import PlantSimulator, SampleBlock
from rbt_sim_plant.topics import (
    IDLER_SPEED,
    LOAD_CELL,
    MSGTYPES,
    ROLLER_SPEED,
    SENSOR_QOS_DEPTH,
    TRUTH,
    WHEEL_PRESENT,
    SwitchState,
)

#: samples simulated per PlantSimulator.advance() call of the bag writer (whole blocks; the
#: samples do not depend on the split, test_simulator checks it). Larger chunks amortise the
#: per-call numpy work of the sensor models; 10 000 samples keep memory at ~2 MB.
CHUNK_SAMPLES = 10_000


class _MsgFactory:
    """rosbags message objects for the plant's topics, built from numpy slices of a chunk.

    The same fields as :func:`rbt_sim_plant.topics.block_messages` (test_simulate_cli checks the
    decoded messages against that mapping); sequences stay numpy arrays (views), which rosbags'
    serializer copies with one buffer copy per field instead of a per-element loop.
    """

    def __init__(self, ts: Any, params: PlantParams) -> None:
        t = ts.types
        self.Time = t["builtin_interfaces/msg/Time"]
        self.Header = t["std_msgs/msg/Header"]
        self.Speed = t[MSGTYPES[ROLLER_SPEED]]
        self.Force = t[MSGTYPES[LOAD_CELL]]
        self.Switch = t[MSGTYPES[WHEEL_PRESENT]]
        self.Truth = t[MSGTYPES[TRUTH]]
        c = params.cell
        self.T = params.sample_period_s
        self.cpr_r = c.roller_encoder_counts_per_rev
        self.cpr_i = c.idler_encoder_counts_per_rev
        self.lc_min, self.lc_max = c.load_cell_range_min_n, c.load_cell_range_max_n
        self.wheel_load = params.vehicle.wheel_load_n
        self.normal_force = params.normal_force_n
        self.jc = params.inertia_jc_kg_m2

    def header(self, ns: int, frame_id: str) -> Any:
        return self.Header(stamp=time_msg(ns, self.Time), frame_id=frame_id)

    def block(self, c: SampleBlock, a: int, b: int, ns: int, with_truth: bool) -> list[tuple[str, Any]]:
        """Messages of samples [a, b) of chunk ``c`` (one block) stamped ``ns``, in publish order."""
        first = c.first_index + a
        T = self.T
        out = [
            (ROLLER_SPEED, self.Speed(header=self.header(ns, "roller"), first_index=first, sample_period=T,
                                      angular_velocity=c.roller_omega_meas_rad_s[a:b], count=c.roller_count[a:b],
                                      counts_per_revolution=self.cpr_r)),
            (IDLER_SPEED, self.Speed(header=self.header(ns, "idler"), first_index=first, sample_period=T,
                                     angular_velocity=c.idler_omega_meas_rad_s[a:b], count=c.idler_count[a:b],
                                     counts_per_revolution=self.cpr_i)),
            (LOAD_CELL, self.Force(header=self.header(ns, "load_cell"), first_index=first, sample_period=T,
                                   force=c.load_cell_force_meas_n[a:b], range_min=self.lc_min,
                                   range_max=self.lc_max)),
        ]
        if with_truth:
            out.append((TRUTH, self.Truth(
                header=self.header(ns, "truth"), first_index=first, sample_period=T,
                roller_angular_velocity=c.roller_omega_rad_s[a:b],
                roller_angular_acceleration=c.roller_alpha_rad_s2[a:b],
                wheel_angular_velocity=c.wheel_omega_rad_s[a:b],
                slip=c.slip[a:b],
                friction_force=c.friction_force_n[a:b],
                brake_torque=c.brake_torque_nm[a:b],
                load_cell_force=c.load_cell_force_n[a:b],
                wheel_load=self.wheel_load,
                normal_force=self.normal_force,
                inertia_jc=self.jc,
                idler_angular_velocity=c.idler_omega_rad_s[a:b],
                motor_torque=c.motor_torque_nm[a:b],
                wheel_present=c.wheel_present[a:b])))
        return out

    def switch(self, ns: int, present: bool) -> Any:
        return self.Switch(header=self.header(ns, "wheel_switch"), present=present)


#: custom-metadata key of the cell configuration (a ROS parameter file with section ``cell:``)
CELL_YAML_KEY = "rbt.cell_yaml"
#: custom-metadata key of the plant model (a ROS parameter file with section ``plant:``)
PLANT_YAML_KEY = "rbt.plant_yaml"
#: custom-metadata key of the axle as simulated (core/axle.py axle_record)
AXLE_YAML_KEY = "rbt.axle_yaml"


def parameter_records(params: PlantParams) -> dict[str, str]:
    """The two configuration records of a bag: ``{rbt.cell_yaml: ..., rbt.plant_yaml: ...}``.

    Every key, floats exact; ``params_from_records(cell_yaml, plant_yaml)`` gives ``params`` back.
    """
    return {CELL_YAML_KEY: cell_to_yaml(params.cell), PLANT_YAML_KEY: plant_to_yaml(params)}


class _StationWriter:
    """The topics of one station in a bag being written: chunks of samples -> messages per block."""

    def __init__(self, ts: Any, writer: Any, params: PlantParams, namespace: str, *, offset_ns: int,
                 with_truth: bool) -> None:
        qos = [{"history": "keep_last", "depth": SENSOR_QOS_DEPTH, "reliability": "reliable",
                "durability": "transient_local"}]
        self.names: dict[str, str] = {}
        for rel, msgtype in MSGTYPES.items():
            if rel == TRUTH and not with_truth:
                continue
            self.names[rel] = f"{namespace.rstrip('/')}/{rel}"
            writer.add_topic(self.names[rel], msgtype, qos=qos)
        self.switch = SwitchState(period_ns=s_to_ns(params.sensors.wheel_switch.publish_period_s))
        self.fac = _MsgFactory(ts, params)
        self.serialize = ts.serialize_cdr
        self.write = writer.write
        self.bs = params.cell.block_size
        self.offset = offset_ns
        self.with_truth = with_truth
        self.counts: dict[str, int] = {}

    def blocks(self, chunk: SampleBlock) -> list[Callable[[], None]]:
        """One writer per block of ``chunk`` (call them in order; another station's may go between)."""
        n = len(chunk)
        bs, offset = self.bs, self.offset
        # block stamps exactly as topics.block_messages: offset + round(t of first sample * 1e9)
        starts = list(range(0, n, bs))
        stamps = [offset + s_to_ns(t) for t in chunk.t_s[::bs].tolist()]
        events = self.switch.events(chunk, offset)  # sample by sample: the same as block by block
        nb = len(starts)
        for rel in (ROLLER_SPEED, IDLER_SPEED, LOAD_CELL, *((TRUTH,) if self.with_truth else ())):
            self.counts[rel] = self.counts.get(rel, 0) + nb
        self.counts[WHEEL_PRESENT] = self.counts.get(WHEEL_PRESENT, 0) + len(events)
        cursor = [0]

        def one(i: int) -> None:
            a, ns = starts[i], stamps[i]
            end_ns = stamps[i + 1] if i + 1 < len(stamps) else None
            names, write, serialize, fac = self.names, self.write, self.serialize, self.fac
            msgs = fac.block(chunk, a, min(a + bs, n), ns, self.with_truth)
            for rel, msg in msgs[:3]:
                write(names[rel], serialize(msg, MSGTYPES[rel]), ns, ns)
            ev = cursor[0]
            while ev < len(events) and (end_ns is None or events[ev][0] < end_ns):
                sns, present = events[ev]
                write(names[WHEEL_PRESENT], serialize(fac.switch(sns, present), MSGTYPES[WHEEL_PRESENT]), sns, sns)
                ev += 1
            cursor[0] = ev
            if self.with_truth:
                write(names[TRUTH], serialize(msgs[3][1], MSGTYPES[TRUTH]), ns, ns)

        return [functools.partial(one, i) for i in range(nb)]


def write_bag(params: PlantParams, scenario: Scenario, out: Path, seed: int = 0, *, namespace: str = "/rbt",
              time_offset_ns: int | None = None, with_truth: bool = True) -> dict[str, int]:
    """Simulate ``scenario`` and write the bag; returns message counts per topic.

    Same messages, stamps and order as the live node publishes them block by block (roller,
    idler, load cell, switch events of the block, truth); the simulation runs in chunks of
    :data:`CHUNK_SAMPLES` samples that are then cut into blocks.
    """
    from rbt_bag.types import typestore
    from rbt_bag.writer import BagWriter

    if scenario.duration_s <= 0.0:
        raise SimulationError(f"scenario {scenario.name!r} is open-ended (duration_s = 0): nothing to write")
    ts = typestore()
    offset = scenario.time_offset_ns if time_offset_ns is None else time_offset_ns
    writer = BagWriter(out, custom_metadata={
        "rbt.source": "rbt_sim_plant simulate", "rbt.scenario": scenario.name, "rbt.seed": str(seed),
        "rbt.time_offset_ns": str(offset), **parameter_records(params)})
    try:
        station = _StationWriter(ts, writer, params, namespace, offset_ns=offset, with_truth=with_truth)
        sim = PlantSimulator(params, scenario, seed)
        bs = params.cell.block_size
        chunk_n = max(bs, CHUNK_SAMPLES // bs * bs)
        total = sim.n_samples_total
        while not sim.done:
            for write_block in station.blocks(sim.advance(min(chunk_n, total - sim.sample_index))):
                write_block()
    finally:
        writer.close()
    return station.counts


def axle_records(params: dict[str, PlantParams], axle: AxleScenario, namespaces: dict[str, str]) -> dict[str, str]:
    """The custom metadata of an axle bag: each station's two records under its station key, the
    shared ``rbt.cell_yaml``/``rbt.plant_yaml`` when both stations have the same, and ``rbt.axle_yaml``."""
    per = {side: parameter_records(params[side]) for side in SIDES}
    out = {station_key(k, namespaces[side]): v for side in SIDES for k, v in per[side].items()}
    for k in (CELL_YAML_KEY, PLANT_YAML_KEY):
        if per["left"][k] == per["right"][k]:
            out[k] = per["left"][k]
    out[AXLE_YAML_KEY] = axle_record(axle, namespaces)
    return out


def write_axle_bag(params: dict[str, PlantParams], axle: AxleScenario, out: Path, seed: int = 0, *,
                   namespace: str = "/rbt", time_offset_ns: int | None = None,
                   with_truth: bool = True) -> dict[str, int]:
    """Simulate an axle and write one bag with both stations (``<namespace>/left``, ``/right``);
    returns message counts per (absolute) topic. Block by block: the left station's messages,
    then the right's, all stamped with the block's time."""
    from rbt_bag.types import typestore
    from rbt_bag.writer import BagWriter

    scenario = axle.scenario
    if scenario.duration_s <= 0.0:
        raise SimulationError(f"scenario {scenario.name!r} is open-ended (duration_s = 0): nothing to write")
    ts = typestore()
    offset = scenario.time_offset_ns if time_offset_ns is None else time_offset_ns
    namespaces = station_namespaces(namespace)
    sim = AxleSimulator(params, axle, seed)  # checks the common time grid before the bag exists
    writer = BagWriter(out, custom_metadata={
        "rbt.source": "rbt_sim_plant simulate", "rbt.scenario": scenario.name, "rbt.seed": str(seed),
        "rbt.time_offset_ns": str(offset), **axle_records(sim.params, axle, namespaces)})
    try:
        stations = {s: _StationWriter(ts, writer, sim.params[s], namespaces[s], offset_ns=offset, with_truth=with_truth)
                    for s in SIDES}
        bs = sim.params["left"].cell.block_size
        chunk_n = max(bs, CHUNK_SAMPLES // bs * bs)
        total = sim.n_samples_total
        while not sim.done:
            chunks = sim.advance(min(chunk_n, total - sim.sample_index))
            per = [stations[s].blocks(chunks[s]) for s in SIDES]
            for pair in zip(*per, strict=True):
                for write_block in pair:
                    write_block()
    finally:
        writer.close()
    return {f"{namespaces[s].rstrip('/')}/{rel}": n for s in SIDES for rel, n in stations[s].counts.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="simulate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--cell", type=Path, default=None, metavar="FILE",
                    help="cell configuration, section cell: (default: rbt_common config/cells/paper_tester.yaml)")
    ap.add_argument("--plant", type=Path, default=None, metavar="FILE",
                    help="plant model, section plant: (default: rbt_sim_plant config/plant/paper_plant.yaml)")
    ap.add_argument("--params", help=argparse.SUPPRESS)  # the old combined file: refused with a hint
    ap.add_argument("--scenario", required=True, help="scenario name (share dir) or path to a YAML file")
    ap.add_argument("--out", type=Path, required=True,
                    help="bag directory to create (an existing one is refused unless --force)")
    ap.add_argument("--force", action="store_true", help="replace an existing bag --out as a whole")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    ap.add_argument("--namespace", default="/rbt", help="topic prefix (default /rbt)")
    ap.add_argument("--time-offset-ns", type=int, default=None,
                    help="stamp of the scenario start in integer ns (default: the scenario's time_offset_ns if it "
                         "sets one, else the wall clock at start; a fixed value makes bags identical run to run)")
    ap.add_argument("--no-truth", action="store_true", help="leave out sim/truth")
    for side in SIDES:
        ap.add_argument(f"--{side}-cell", type=Path, default=None, metavar="FILE",
                        help=f"axle scenarios: the {side} station's cell configuration (default: --cell)")
        ap.add_argument(f"--{side}-plant", type=Path, default=None, metavar="FILE",
                        help=f"axle scenarios: the {side} station's plant model (default: --plant)")
    args = ap.parse_args(argv)
    if args.params is not None:
        print("simulate: --params was split into --cell FILE (cell configuration) and --plant FILE "
              "(plant model)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        check_output(args.out, force=args.force, kind="bag")
    except OutputError as exc:
        print(f"simulate: {exc}", file=sys.stderr)
        return 1
    try:
        cell_file, plant_file = args.cell or shipped_cell_file(), args.plant or shipped_plant_file()
        axle = load_axle_scenario(args.scenario)
        scenario = axle.scenario if axle is not None else load_scenario(args.scenario)
        if scenario.duration_s <= 0.0:
            print(f"simulate: scenario {scenario.name!r} is open-ended (duration_s = 0)", file=sys.stderr)
            return 2
        sided = [f"--{s}-{k}" for s in SIDES for k in ("cell", "plant") if getattr(args, f"{s}_{k}") is not None]
        if axle is None and sided:
            print(f"simulate: {', '.join(sided)} only apply to an axle scenario (an axle: section)", file=sys.stderr)
            return 2
        offset = args.time_offset_ns
        if offset is None:  # a real time base: the wall clock at start (unless the scenario fixes one)
            offset = scenario.time_offset_ns or time.time_ns()
        if axle is None:
            plant = load_params(cell_file, plant_file)
            with staged_output(args.out, force=args.force, kind="bag") as out:
                counts = write_bag(plant, scenario, out, args.seed, namespace=args.namespace, time_offset_ns=offset,
                                   with_truth=not args.no_truth)
        else:  # both stations in one bag (core/axle.py); the scenario's per-side overrides on top
            params = {s: side_params(load_params(getattr(args, f"{s}_cell") or cell_file,
                                                 getattr(args, f"{s}_plant") or plant_file), axle.side(s))
                      for s in SIDES}
            with staged_output(args.out, force=args.force, kind="bag") as out:
                counts = write_axle_bag(params, axle, out, args.seed, namespace=args.namespace,
                                        time_offset_ns=offset, with_truth=not args.no_truth)
    except (PlantError, ConfigError) as exc:
        print(f"simulate: {exc}", file=sys.stderr)
        return 2
    except OutputError as exc:
        print(f"simulate: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        print(f"simulate: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    dt = time.perf_counter() - t0
    total = sum(counts.values())
    # wall time of the whole command after interpreter start-up and module imports: parameters,
    # scenario, message type store, simulation with sensors, CDR, MCAP writing, closing the bag
    print(f"simulate: {scenario.name} ({scenario.duration_s:g} s simulated, seed {args.seed}) -> {args.out}: "
          f"{total} messages in {dt:.3f} s wall = {scenario.duration_s / dt:.0f}x real time "
          "(whole command excl. interpreter start-up)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
