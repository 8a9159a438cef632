"""Simulated plant speed: batch simulate() and the bag CLI in x real time; live node block timing.

The CLI is timed as main(argv) in-process (interpreter start-up excluded): warm (second and later
calls in one process) and cold (first call in a fresh interpreter, one-off type store included).
The live node runs in its own process (scripts/ros2run.sh); a subscriber here times the blocks.

Rows: median of >= 3 runs (the machine is shared; ratios to real time are what matter).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/rbt_sim_plant", "src/rbt_bag", "src/rbt_common"):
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
    from rbt_sim_plant.core.params import load_params, shipped_cell_file, shipped_plant_file
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    params = load_params(shipped_cell_file(), shipped_plant_file())
    sc = load_scenario("paper_100")
    rows: list[dict[str, object]] = []
    simulate(params, sc, 0)  # warm-up (imports, tire table)
    x = _median_x(lambda: simulate(params, sc, 0), sc.duration_s)
    rows.append({"name": "simulate(paper_100) with sensors", "value": round(x, 1), "unit": "x real time",
                 "note": f"batch SimResult in memory (tire table cached by the warm-up run), median of {RUNS}"})
    tmp = Path(tempfile.mkdtemp(prefix="bench_sim_"))
    rows.extend(_cli_rows(tmp, sc.duration_s))
    rows.extend(_live_node_rows())
    return rows


def _cli_rows(tmp: Path, duration_s: float) -> list[dict[str, object]]:
    """The simulate CLI end to end: main(argv) timed in-process (interpreter start-up excluded)."""
    from rbt_sim_plant.offline.simulate_cli import main

    k = iter(range(1000))

    def once() -> None:
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["--scenario", "paper_100", "--out", str(tmp / f"cli{next(k)}")]) == 0

    once()  # warm-up: first call builds the rosbags type store (~0.1 s), imports mcap/zstd
    x_warm = _median_x(once, duration_s)
    # cold: a fresh interpreter per run; time from before `import simulate_cli` to main()'s return
    code = ("import time; t0 = time.perf_counter(); from rbt_sim_plant.offline.simulate_cli import main; "
            "t1 = time.perf_counter(); import contextlib, io, sys\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    rc = main(['--scenario', 'paper_100', '--out', sys.argv[1]])\n"
            "t2 = time.perf_counter(); print(rc, t1 - t0, t2 - t1)")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src/rbt_sim_plant"), str(ROOT / "src/rbt_bag"),
                                         str(ROOT / "src/rbt_common"), env.get("PYTHONPATH", "")])
    imports, calls = [], []
    for i in range(RUNS):
        out = subprocess.run([sys.executable, "-c", code, str(tmp / f"cold{i}")], env=env, check=True,
                             capture_output=True, text=True).stdout.split()
        imports.append(float(out[1]))
        calls.append(float(out[2]))
    t_imp, t_call = statistics.median(imports), statistics.median(calls)
    return [
        {"name": "simulate CLI paper_100 end to end (warm)", "value": round(x_warm, 1), "unit": "x real time",
         "note": f"main(argv) in-process incl. params/scenario load, sim, CDR, MCAP+zstd, close; type store "
                 f"already built; median of {RUNS}; target >= 50"},
        {"name": "simulate CLI paper_100 first call (cold)", "value": round(duration_s / t_call, 1),
         "unit": "x real time",
         "note": f"fresh interpreter, main() {t_call:.3f} s incl. the one-off rosbags type store; "
                 f"module imports {t_imp:.3f} s more (excluded); median of {RUNS}"},
    ]


_SHUTDOWN = re.compile(r"block timing: (\d+) blocks, lateness p50 ([-\d.]+) ms, p99 ([-\d.]+) ms")


def _live_node_rows(seconds: float = 4.0) -> list[dict[str, object]]:
    """sim_plant in its own process (ros2run.sh); a subscriber in this process times sim/truth."""
    try:
        import numpy as np
        from rbt_tools.testing import GraphProbe, running, start_node

        from rbt_msgs.msg import PlantTruth
    except Exception as exc:
        return [{"name": "live node block timing", "value": "", "unit": "", "note": f"skipped: {exc}"}]
    ns = f"/bench_sim_{os.getpid()}"
    logs = Path(tempfile.mkdtemp(prefix="bench_sim_logs_"))
    recv: list[tuple[int, float]] = []
    probe = GraphProbe(name=f"bench_sim_{os.getpid()}")
    try:
        probe.node.create_subscription(PlantTruth, f"{ns}/sim/truth",
                                       lambda m: recv.append((int(m.first_index), time.monotonic())), 1000)
        plant = start_node("rbt_sim_plant", "sim_plant", log_dir=logs, namespace=ns,
                           params_file=ROOT / "src/rbt_common/config/cells/paper_tester.yaml",
                           parameters={"plant_file": str(ROOT / "src/rbt_sim_plant/config/plant/paper_plant.yaml"),
                                       "duration_s": 0.0, "use_scenario_brake": False})
        with running(plant):
            probe.wait_for(lambda: len(recv) >= 1, 30.0, "first sim/truth block")
            n = int(seconds * 100)
            probe.wait_for(lambda: len(recv) >= n + 1, seconds * 3 + 10.0, f"{n} sim/truth blocks")
            rc = plant.stop()
        m = _SHUTDOWN.search(plant.log())
    finally:
        probe.close()
    idx = np.array([i for i, _ in recv], dtype=float)
    t = np.array([t for _, t in recv])
    # lateness of each arrival against the ideal 10 ms grid anchored at the earliest arrival
    # (a line of slope T through the best-case point); receive-interval jitter = its spread
    ideal = idx * 1e-3
    late = (t - ideal) - np.min(t - ideal)
    span = (idx[-1] - idx[0]) * 1e-3
    rate = (idx[-1] - idx[0]) / (t[-1] - t[0])
    rows: list[dict[str, object]] = [
        {"name": "live node sample rate (receiver)", "value": round(rate, 1), "unit": "Hz",
         "note": f"sim/truth samples / receive wall time over {span:.1f} s; target 1000; node exit rc {rc}"},
        {"name": "live node arrival lateness p50", "value": round(float(np.percentile(late, 50)) * 1e3, 3),
         "unit": "ms", "note": "subscriber in another process: receive time vs ideal 10 ms grid (best = 0)"},
        {"name": "live node arrival lateness p99", "value": round(float(np.percentile(late, 99)) * 1e3, 3),
         "unit": "ms", "note": f"same, {len(recv)} blocks"},
    ]
    if m:
        rows.append({"name": "live node publish lateness p50 / p99 (node's own)",
                     "value": f"{float(m.group(2)):.3f} / {float(m.group(3)):.3f}", "unit": "ms",
                     "note": f"block computation vs ideal instant, monotonic clock, {m.group(1)} blocks"})
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
