"""foxglove_bridge at the cell's full rate: its CPU and latency with a client, and its effect on the cell.

One graph, started like ``ros2 run``: the simulated plant (real time, 1 kHz in blocks of 10: the
cell's full rate), the estimator, the driver (IDLE: the rates do not depend on the motor), the
recorder (``--all``) and the bridge. Four phases of ``WINDOW_S`` each:

1. ``bridge idle``: the bridge runs, no client is connected;
2. ``client: sensors/load_cell only``: a Foxglove WebSocket client (rbt_tools.foxglove_client,
   what the app does) subscribes to one block topic (100 messages/s): the bridge's own latency;
3. ``client: layout channels``: the channels the test layout plots (estimate samples, speeds,
   load cell, cell state, test points: ~4000 messages/s);
4. ``client: all channels``: every advertised channel, the raw topics (~510 messages/s) and the
   four per-sample channels (4000 messages/s).

Per phase: CPU of the bridge and of the cell's nodes (plant, estimator, driver, recorder) from
/proc/<pid>/stat (utime + stime over the wall time; 100 % = one core); messages/s the client
received; latencies (client receive time - header stamp: the plant stamps a block with the time of
its first sample and publishes it then, so for a block this is DDS + bridge + WebSocket; for a
per-sample message it adds the sample's age inside its block, up to 9 ms); per-sample index gaps
seen by the client (the SDK drops a client's oldest messages when its queue of 1024 is full); the
CPU of this benchmark process, which is the client (a Python WebSocket client: at some thousand
frames/s it, not the bridge, limits what arrives). At the end the recorder's own counts
(``rbt_recorder_counts``: dropped) and index gaps of the recorded sensor streams inside the client
phases: both must be 0.

The machine is shared and has 2 cores: CPU figures are indicative, latencies are p50/p99 of every
message of the window.
"""

from __future__ import annotations

import itertools
import json
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[1]
for pkg in ("rbt_common", "rbt_bag", "rbt_tools"):
    sys.path.insert(0, str(REPO / "src" / pkg))

from rbt_tools.foxglove_client import FoxgloveClient  # noqa: E402
from rbt_tools.testing import NodeProcess, start_node  # noqa: E402

CELL = REPO / "src/rbt_common/config/cells/paper_tester.yaml"
PLANT = REPO / "src/rbt_sim_plant/config/plant/paper_plant.yaml"
DRIVER = REPO / "src/rbt_driver/config/driver.yaml"
NS = "/rbt"
WINDOW_S = 10.0
WARMUP_S = 3.0
SETTLE_S = 1.5
LAYOUT_TOPICS = [f"{NS}/samples/estimate", f"{NS}/samples/roller_speed", f"{NS}/samples/idler_speed",
                 f"{NS}/samples/load_cell", f"{NS}/cell/state", f"{NS}/test/points", f"{NS}/test/result"]
SAMPLE_TOPICS = [f"{NS}/samples/{s}" for s in ("roller_speed", "idler_speed", "load_cell", "estimate")]
SENSORS = [f"{NS}/sensors/{s}" for s in ("roller_speed", "idler_speed", "load_cell")]
_TICK = 100.0  # clock ticks per second of /proc/<pid>/stat (Linux USER_HZ)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICK  # utime, stime


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    v = sorted(values)
    return v[min(len(v) - 1, round(q * (len(v) - 1)))]


def _connect(url: str, bridge: NodeProcess, timeout_s: float = 60.0) -> FoxgloveClient:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return FoxgloveClient(url)
        except OSError:
            if not bridge.alive() or time.monotonic() > deadline:
                raise
            time.sleep(0.2)  # polling the bridge's start-up


def _window(procs: dict[str, NodeProcess]) -> tuple[float, dict[str, float]]:
    """Sleep one window (a measurement interval, not synchronisation); CPU % per node over it."""
    t0 = time.monotonic()
    c0 = {k: _cpu_s(p.pid) for k, p in procs.items()}
    time.sleep(WINDOW_S)
    dt = time.monotonic() - t0
    return dt, {k: 100.0 * (_cpu_s(p.pid) - c0[k]) / dt for k, p in procs.items()}


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _client_figures(client: FoxgloveClient, topics: list[str], dt: float) -> dict[str, float]:
    out: dict[str, float] = {}
    total = 0
    block_lat: list[float] = []
    sample_lat: list[float] = []
    hop_lat: list[float] = []
    gaps = 0
    by_topic: dict[str, int] = {}
    for t in topics:
        got = client.received(t)
        total += len(got)
        if not got or not (t in SAMPLE_TOPICS or t in SENSORS or t.endswith("/estimate")):
            continue
        try:
            dec = client.decoder(t)
        except Exception:
            continue
        msgs = [(r, dec(r.payload)) for r in got]
        if not hasattr(msgs[0][1], "header"):
            continue
        lat = [(r.recv_wall_ns - _stamp(m)) * 1e-6 for r, m in msgs]
        if t in SAMPLE_TOPICS:
            sample_lat += lat
            idx = sorted(int(m.index) for _, m in msgs)
            missing = sum(b - a - 1 for a, b in itertools.pairwise(idx) if b > a + 1)
            gaps += missing
            by_topic[t.rsplit("/", 1)[1]] = missing
        elif t in SENSORS or t.endswith("/estimate"):
            block_lat += lat
            hop_lat += [(r.recv_wall_ns - r.log_time_ns) * 1e-6 for r, _ in msgs]
    out["msgs_per_s"] = total / dt
    out["block_latency_p50_ms"], out["block_latency_p99_ms"] = _pct(block_lat, 0.5), _pct(block_lat, 0.99)
    out["bridge_to_client_p50_ms"], out["bridge_to_client_p99_ms"] = _pct(hop_lat, 0.5), _pct(hop_lat, 0.99)
    out["sample_latency_p50_ms"], out["sample_latency_p99_ms"] = _pct(sample_lat, 0.5), _pct(sample_lat, 0.99)
    out["sample_index_gaps"] = float(gaps)
    out["gaps_by_topic"] = by_topic  # type: ignore[assignment]
    return out


def _bag_gaps(bag: Path, windows: list[tuple[int, int]], topics: list[str]) -> int:
    """Index jumps of the recorded block streams inside the windows (a lost or dropped block)."""
    from rbt_bag.reader import open_bag

    def n(msg: Any) -> int:
        for name in ("angular_velocity", "force", "slip"):
            if hasattr(msg, name):
                return len(getattr(msg, name))
        raise KeyError("not a block message")

    gaps = 0
    with open_bag(bag) as b:
        for t in topics:
            firsts = [(m.log_time_ns, int(msg.first_index), n(msg)) for m, msg in b.decoded([t])]
            for (t1, f1, n1), (_t2, f2, _n2) in itertools.pairwise(firsts):
                if any(a <= t1 <= e for a, e in windows) and f2 != f1 + n1:
                    gaps += 1
    return gaps


def run() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "logs"
        bag = Path(tmp) / "bag"
        port = _free_port()
        plant = start_node("rbt_sim_plant", "sim_plant", log_dir=logs, namespace=NS, params_file=CELL,
                           parameters={"plant_file": str(PLANT), "scenario": "paper_100", "duration_s": 0.0,
                                       "seed": 1})
        est = start_node("rbt_estimator", "estimator", log_dir=logs, namespace=NS, params_file=CELL)
        drv = start_node("rbt_driver", "driver", ["--ros-args", "--params-file", str(CELL), "--params-file",
                                                  str(DRIVER)], log_dir=logs, namespace=NS)
        rec = start_node("rbt_driver", "recorder", ["--out", str(bag), "--all"], log_dir=logs, namespace=NS)
        bridge = start_node("rbt_tools", "foxglove_bridge", log_dir=logs, namespace=NS, parameters={"port": port})
        procs = {"bridge": bridge, "sim_plant": plant, "estimator": est, "driver": drv, "recorder": rec}
        client: FoxgloveClient | None = None
        try:
            client = _connect(f"ws://127.0.0.1:{port}", bridge)
            client.wait_for_topics([*SENSORS, f"{NS}/estimate", f"{NS}/cell/state", *SAMPLE_TOPICS], 60.0)
            client.close()
            client = None
            time.sleep(WARMUP_S)  # let the graph settle (measurement set-up, not synchronisation)
            phases: list[tuple[str, list[str] | None]] = [("bridge idle, no client", None),
                                                          ("client: sensors/load_cell only", [SENSORS[2]]),
                                                          ("client: layout channels", LAYOUT_TOPICS),
                                                          ("client: all channels", [])]
            windows: list[tuple[int, int]] = []
            for label, topics in phases:
                if topics is not None:
                    client = _connect(f"ws://127.0.0.1:{port}", bridge)
                    client.wait_for_topics([*SENSORS, *SAMPLE_TOPICS], 30.0)
                    chosen = [t for t in topics if t in client.topics()] or sorted(client.topics())
                    client.subscribe(*chosen)
                    client.wait_for_messages(chosen[0] if topics else f"{NS}/samples/estimate", 1, 20.0)
                    # a new subscription to a transient-local topic first gets the publisher's history
                    # (sim_plant: the last 100 blocks, up to 1 s old): measure after it
                    time.sleep(SETTLE_S)
                    client.clear()
                w0 = time.time_ns()
                p0 = time.process_time()
                dt, cpu = _window(procs)
                cpu["benchmark client"] = 100.0 * (time.process_time() - p0) / dt
                if client is not None:
                    windows.append((w0, time.time_ns()))
                    figs = _client_figures(client, chosen, dt)
                    client.close()
                    client = None
                    for key, unit in (("msgs_per_s", "msgs/s"), ("block_latency_p50_ms", "ms"),
                                      ("block_latency_p99_ms", "ms"), ("bridge_to_client_p50_ms", "ms"),
                                      ("bridge_to_client_p99_ms", "ms"), ("sample_latency_p50_ms", "ms"),
                                      ("sample_latency_p99_ms", "ms"), ("sample_index_gaps", "samples")):
                        note = f"{len(chosen)} channels, {dt:.1f} s window"
                        if key == "sample_index_gaps":
                            note += f"; by channel {figs['gaps_by_topic']}"
                        rows.append({"name": f"{label}: {key}", "value": figs[key], "unit": unit, "note": note})
                for node, pct in cpu.items():
                    if node == "benchmark client" and client is None and topics is None:
                        continue
                    rows.append({"name": f"{label}: CPU {node}", "value": pct, "unit": "% of a core",
                                 "note": f"{dt:.1f} s window; 2-core shared machine"})
        finally:
            if client is not None:
                client.close()
            for p in (bridge, rec, drv, est, plant):
                p.stop()
        counts = yaml.safe_load(_custom(bag).get("rbt_recorder_counts", "{}")) or {}
        dropped = sum(int(c.get("dropped", 0)) for c in counts.values())
        rows.append({"name": "recorder dropped (whole run, all topics)", "value": float(dropped), "unit": "messages",
                     "note": f"rbt_recorder_counts over {len(counts)} topics; target 0"})
        rows.append({"name": "recorded sensor index gaps during the client phases", "value": float(
            _bag_gaps(bag, windows, SENSORS)), "unit": "gaps",
            "note": "roller, idler, load cell first_index continuity"})
        rows.append({"name": "recorded estimate index gaps during the client phases", "value": float(
            _bag_gaps(bag, windows, [f"{NS}/estimate"])), "unit": "gaps",
            "note": "the estimator's own output (a client-side estimate gap with one here is the source's)"})
        rows.append({"name": "bridge exit code", "value": float(bridge.returncode or 0), "unit": "",
                     "note": "SIGINT: 0 expected"})
    return rows


def _custom(bag: Path) -> dict[str, str]:
    from rbt_bag.reader import open_bag

    with open_bag(bag) as b:
        return dict(b.custom_data)


if __name__ == "__main__":
    for r in run():
        print(json.dumps(r))
