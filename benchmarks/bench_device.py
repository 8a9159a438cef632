"""The device path at the nominal rate: the PLC emulator and the device node ``daq`` as processes.

The emulator (1 kHz, the paper's cell, its default 4096-slot ring) serves Modbus TCP on localhost;
``daq`` polls it (every 10 ms, up to 15 slots a read) and publishes the sensor blocks; this process
subscribes ``sensors/roller_speed`` and takes the arrival time of every block. The motor runs for
the whole measurement (a spin-up, then steady speed), so the PLC's command block, heartbeat and
the contactor are exercised as in a test.

Figures:

* sample -> topic latency: arrival of a block minus the instant of a sample on the emulator's
  clock (host time of sample 0 + k T), for the block's last sample (the one that completes it) and
  its first; median and p99. The emulator writes its samples in chunks of a block (the last one at
  its instant, as a PLC would; the first 9 ms late, which a PLC would not); the figure includes
  this subscriber's own scheduling;
* poll jitter: lateness of the node's poll cycles against their 10 ms schedule (p50, p99, max),
  from ``daq/status``;
* CPU of the node (and of the emulator) over the measurement [% of one core];
* lost samples: index gaps in the received stream, and what the node says it lost (target 0).

Duration: ``RBT_BENCH_DEVICE_S`` (default 45 s; the 10-minute run: 600).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for pkg in ("rbt_tools", "rbt_sim_plant", "rbt_common", "rbt_bag"):
    sys.path.insert(0, str(REPO / "src" / pkg))

from rbt_tools.testing import ROS2RUN, GraphProbe, NodeProcess  # noqa: E402

CELL = REPO / "src/rbt_common/config/cells/paper_tester.yaml"
DEVICE = REPO / "src/rbt_driver/config/daq_emulator.yaml"
NS = "/rbt_bench_device"
DURATION_S = float(os.environ.get("RBT_BENCH_DEVICE_S", "45"))
WARMUP_S = float(os.environ.get("RBT_BENCH_WARMUP_S", "3"))


def _cpu_s(pid: int) -> float:
    """CPU time [s] of a process and of its live child processes (the device node's I/O worker)."""
    def own(p: int) -> tuple[float, int]:
        f = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK"), int(f[1])

    total = own(pid)[0]
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != pid:
            try:
                t, ppid = own(int(d.name))
            except (OSError, ValueError, IndexError):
                continue
            if ppid == pid:
                total += t
    return total


def _start(pkg: str, exe: str, args: list[str], log_dir: Path, name: str) -> NodeProcess:
    """Like rbt_tools.testing.start_node, at nice -10 as scripts/launch_cell.sh starts the emulator and
    the device node (when allowed; else at normal priority)."""
    prio = ["nice", "-n", "-10"] if subprocess.run(["nice", "-n", "-10", "true"], check=False).returncode == 0 else []
    log_path = log_dir / f"{name}.log"
    with log_path.open("ab") as log:
        popen = subprocess.Popen([*prio, str(ROS2RUN), pkg, exe, *args], stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                 start_new_session=True)
    return NodeProcess(pkg, exe, args, log_path, popen)


def measure(duration_s: float = DURATION_S) -> dict[str, Any]:
    from rbt_sim_plant.emulator.bench import BenchClient
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_srvs.srv import Trigger

    from rbt_msgs.msg import MotorCommand, SpeedSamples

    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp)
        ready = logs / "emulator.json"
        cpu = str((os.cpu_count() or 1) - 1)  # the emulator and the node's I/O worker on one CPU, as launch_cell.sh
        emu = _start("rbt_sim_plant", "plc_emulator", ["--ready-file", str(ready), "--cpu", cpu], logs, "emulator")
        probe = GraphProbe(name=f"bench_device_{os.getpid()}")
        daq = None
        try:
            probe.wait_for(lambda: ready.is_file() or not emu.alive(), 30.0, "the emulator's ports")
            ports = json.loads(ready.read_text())
            bench = BenchClient("127.0.0.1", ports["bench_port"])
            hello = bench.request("hello")
            t0_ns, period_ns = int(hello["t0_wall_ns"]), float(hello["sample_period_s"]) * 1e9
            daq = _start("rbt_driver", "daq", ["--ros-args", "-r", f"__ns:={NS}", "--params-file", str(CELL),
                                               "--params-file", str(DEVICE), "-p", f"daq.port:={ports['modbus_port']}",
                                               "-p", f"daq.io_cpu:={cpu}",
                                               # the benchmark is no controller: no controller heartbeat
                                               "-p", "motor_heartbeat_timeout_s:=3600.0"], logs, "daq")
            arrivals: list[tuple[int, int, int]] = []  # (arrival ns, first index, samples)

            def on_block(m: Any) -> None:
                arrivals.append((time.time_ns(), int(m.first_index), len(m.angular_velocity)))

            probe.node.create_subscription(SpeedSamples, f"{NS}/sensors/roller_speed", on_block, QoSProfile(
                depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
            pub = probe.node.create_publisher(MotorCommand, f"{NS}/motor/command", QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL))
            probe.wait_for(lambda: len(arrivals) > 20, 30.0, "blocks from daq")
            settle = time.monotonic() + float(os.environ.get("RBT_BENCH_SETTLE_S", "0"))
            probe.wait_for(lambda: time.monotonic() >= settle, 60.0, "the node settling")
            from rbt_common.motor_auth import Kind, MotorSigner

            c = MotorSigner(None).next(Kind.COMMAND, True)  # an (unsigned) controller session
            cmd = MotorCommand()
            cmd.enable, cmd.reason, cmd.session, cmd.sequence = True, "bench_device", c.session, c.sequence
            pub.publish(cmd)
            end_warm = time.monotonic() + WARMUP_S
            probe.wait_for(lambda: time.monotonic() >= end_warm, WARMUP_S + 5, "warm-up")
            n0 = len(arrivals)
            cpu0 = (_cpu_s(daq.pid), _cpu_s(emu.pid))
            w0 = time.monotonic()
            end = w0 + duration_s
            probe.wait_for(lambda: time.monotonic() >= end, duration_s + 10, "the measurement")
            wall = time.monotonic() - w0
            cpu1 = (_cpu_s(daq.pid), _cpu_s(emu.pid))
            status = json.loads(probe.call(Trigger, f"{NS}/daq/status", Trigger.Request()).message)
            emu_status = bench.request("status")
            bench.close()
        finally:
            if daq is not None:
                daq.stop()
            probe.close()
            emu.stop()
    a = np.asarray(arrivals[n0:], dtype=np.int64)
    first, n = a[:, 1], a[:, 2]
    lat_last = (a[:, 0] - (t0_ns + np.round((first + n - 1) * period_ns))) * 1e-6
    lat_first = (a[:, 0] - (t0_ns + np.round(first * period_ns))) * 1e-6
    allidx = np.asarray(arrivals, dtype=np.int64)
    gaps = int(np.sum(np.maximum(allidx[1:, 1] - (allidx[:-1, 1] + allidx[:-1, 2]), 0)))
    poll = status["poll"]
    return {
        "duration_s": wall, "blocks": int(a.shape[0]), "samples": int(np.sum(n)),
        "latency_last_median_ms": float(np.median(lat_last)), "latency_last_p99_ms": float(np.percentile(lat_last, 99)),
        "latency_first_median_ms": float(np.median(lat_first)),
        "latency_first_p99_ms": float(np.percentile(lat_first, 99)),
        "poll_lateness_p50_ms": poll["lateness_p50_s"] * 1e3, "poll_lateness_p99_ms": poll["lateness_p99_s"] * 1e3,
        "poll_lateness_max_ms": poll["lateness_max_s"] * 1e3,
        "node_cpu_pct": 100.0 * (cpu1[0] - cpu0[0]) / wall, "emulator_cpu_pct": 100.0 * (cpu1[1] - cpu0[1]) / wall,
        "lost_received": gaps, "lost_node": int(status["lost_samples"]), "requests": status["requests"],
        "emulator_stalled_s": float(emu_status["stalled_s"]), "trips": emu_status["trips"],
    }


def run() -> list[dict[str, object]]:
    m = measure()
    note = f"{m['duration_s']:.0f} s at 1 kHz, motor on; {m['blocks']} blocks"
    rows: list[dict[str, object]] = [
        {"name": "sample->topic latency, block's last sample: median", "value": m["latency_last_median_ms"],
         "unit": "ms", "note": note},
        {"name": "sample->topic latency, block's last sample: p99", "value": m["latency_last_p99_ms"], "unit": "ms",
         "note": note},
        {"name": "sample->topic latency, block's first sample: median", "value": m["latency_first_median_ms"],
         "unit": "ms", "note": "the first of 10 samples waits for the block to fill (9 ms)"},
        {"name": "sample->topic latency, block's first sample: p99", "value": m["latency_first_p99_ms"],
         "unit": "ms", "note": ""},
        {"name": "poll lateness p50", "value": m["poll_lateness_p50_ms"], "unit": "ms", "note": "10 ms schedule"},
        {"name": "poll lateness p99", "value": m["poll_lateness_p99_ms"], "unit": "ms", "note": ""},
        {"name": "poll lateness max", "value": m["poll_lateness_max_ms"], "unit": "ms", "note": ""},
        {"name": "daq node CPU", "value": m["node_cpu_pct"], "unit": "% of a core",
         "note": "the ROS process (publishing) and its I/O worker (Modbus)"},
        {"name": "emulator CPU", "value": m["emulator_cpu_pct"], "unit": "% of a core",
         "note": f"simulator + Modbus server; its own stalls {m['emulator_stalled_s']:.2f} s"},
        {"name": "lost samples (received index gaps)", "value": m["lost_received"], "unit": "samples",
         "note": f"node reports {m['lost_node']} lost; target 0; {m['samples']} samples"},
        {"name": "Modbus requests", "value": m["requests"], "unit": "requests",
         "note": f"{m['requests'] / max(m['duration_s'], 1e-9):.0f}/s incl. warm-up; PLC trips {len(m['trips'])}"},
    ]
    return rows


if __name__ == "__main__":
    out = measure(float(sys.argv[1]) if len(sys.argv) > 1 else DURATION_S)
    print(json.dumps(out, indent=1, default=str))
