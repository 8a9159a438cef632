"""Simulated plant speed: batch simulate() and the bag CLI in x real time; live node block timing.

Rows: median of >= 3 runs (the machine is shared; ratios to real time are what matter).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/rbt_sim_plant", "src/rbt_bag"):
    if str(ROOT / sub) not in sys.path:
        sys.path.insert(0, str(ROOT / sub))

RUNS = 3


def _median_x(fn, duration_s: float) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(RUNS):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return duration_s / statistics.median(times)


def run() -> list[dict[str, object]]:
    from rbt_sim_plant.core.params import load_params
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate
    from rbt_sim_plant.offline.simulate_cli import default_params_file, write_bag

    params = load_params(default_params_file())
    sc = load_scenario("paper_100")
    rows: list[dict[str, object]] = []
    simulate(params, sc, 0)  # warm-up (imports, tire table)
    x = _median_x(lambda: simulate(params, sc, 0), sc.duration_s)
    rows.append({"name": "simulate(paper_100) with sensors", "value": round(x, 1), "unit": "x real time",
                 "note": f"batch SimResult in memory, median of {RUNS}; target >= 50"})
    tmp = Path(tempfile.mkdtemp(prefix="bench_sim_"))
    write_bag(params, sc, tmp / "warm", 0)  # warm-up: type store, schemas
    k = iter(range(100))
    x = _median_x(lambda: write_bag(params, sc, tmp / f"b{next(k)}", 0), sc.duration_s)
    rows.append({"name": "simulate CLI paper_100 -> MCAP bag", "value": round(x, 1), "unit": "x real time",
                 "note": f"write_bag incl. CDR + zstd, warm type store, median of {RUNS}"})
    rows.extend(_live_node_rows())
    return rows


def _live_node_rows(seconds: float = 3.0) -> list[dict[str, object]]:
    try:
        import rclpy
        from rbt_sim_plant.ros.sim_plant_node import SimPlantNode
        from rclpy.parameter import Parameter
    except Exception as exc:
        return [{"name": "live node block timing", "value": "", "unit": "", "note": f"skipped: {exc}"}]
    rclpy.init()
    try:
        node = SimPlantNode(parameter_overrides=[Parameter("duration_s", value=seconds + 1.0)])
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            rclpy.spin_once(node, timeout_sec=0.05)
        st = node.timing_stats()
        node.destroy_node()
    finally:
        rclpy.shutdown()
    rate = (st["blocks"] - 1) * 10 / seconds  # the first block is produced at t = 0
    return [
        {"name": "live node sample rate", "value": round(rate, 1), "unit": "Hz",
         "note": f"in-process, {seconds:g} s, target 1000"},
        {"name": "live node block lateness p50", "value": round(st["p50_s"] * 1e3, 3), "unit": "ms",
         "note": "tick vs ideal block instant (monotonic clock)"},
        {"name": "live node block lateness p99", "value": round(st["p99_s"] * 1e3, 3), "unit": "ms", "note": ""},
    ]


if __name__ == "__main__":
    for r in run():
        print(r)
