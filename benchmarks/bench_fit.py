"""Tire fitting: one 4 s test (acceptance target < 2 s) and a batch of 20 bags at 1 and 2 workers.

Rows (medians of >= 3 runs):
* fit_one_test_s: the four models (corrected and uncorrected points) of paper_100's test, i.e.
  least_squares only, from extracted points;
* process_one_bag_s: one paper_100 bag end to end (read, estimator offline, detection, fits, no plots);
* batch_20_bags_workers_1_s / _2_s and their ratio (ideal 2.0 on 2 free cores; the machine is shared),
  runs interleaved; batch_cpu_overhead_2_workers (CPU time at 2 / at 1 worker: the pool's own cost)
  and batch_parallelism_2_workers (CPU / wall at 2 workers: what the other users left us).
"""

from __future__ import annotations

import os
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/rbt_sim_plant", "src/rbt_bag", "src/rbt_estimator", "src/rbt_common", "src/rbt_tools"):
    if str(ROOT / sub) not in sys.path:
        sys.path.insert(0, str(ROOT / sub))

CELL = ROOT / "src/rbt_common/config/cells/paper_tester.yaml"
PLANT = ROOT / "src/rbt_sim_plant/config/plant/paper_plant.yaml"
RUNS = 3
N_BAGS = 20
JC = 3.825


def _median(fn: Callable[[], object]) -> float:
    times = []
    for _ in range(RUNS):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _cpu_s() -> float:
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def run() -> list[dict[str, object]]:
    from rbt_estimator.fit import models as M  # noqa: N812
    from rbt_estimator.fit.pipeline import FitOptions, process_bag
    from rbt_estimator.fit.report import run_batch_bags
    from rbt_sim_plant.core.params import load_params
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.offline.simulate_cli import write_bag

    rows: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        params = load_params(CELL, PLANT)
        scen = load_scenario("paper_100")
        bags = []
        for i in range(N_BAGS):
            write_bag(params, scen, d / f"b{i:02d}", seed=i)
            bags.append(str(d / f"b{i:02d}"))
        opts = FitOptions(inertia_jc_kg_m2=JC, calibration_from="bench")  # the bags record their cell
        runs = process_bag(bags[0], opts)
        pts = runs[0].points[runs[0].tests[0]["key"]]
        n_force = runs[0].series.normal_force_n

        def fit_one() -> None:
            M.fit_all(M.make_data(pts.slip, pts.mu_tire), n_force)
            M.fit_all(M.make_data(pts.slip, pts.mu_tire_uncorrected), n_force)

        t_fit = _median(fit_one)
        rows.append({"name": "fit_one_test_s", "value": round(t_fit, 3), "unit": "s",
                     "note": f"4 models x (corrected + uncorrected), {len(pts)} points, 4 s paper_100; target < 2 s"})
        t_bag = _median(lambda: process_bag(bags[0], opts))
        rows.append({"name": "process_one_bag_s", "value": round(t_bag, 3), "unit": "s",
                     "note": "read + estimator (causal + zero-phase) + detection + fits, no plots"})
        out = d / "out"
        # 1 and 2 workers interleaved (drift in the machine's load hits both alike); CPU time of this
        # process and its workers separates our overhead (extra CPU at 2 workers) from contention
        # (the same CPU but less wall-clock parallelism because other users hold the cores)
        walls: dict[int, list[float]] = {1: [], 2: []}
        cpus: dict[int, list[float]] = {1: [], 2: []}
        loads: list[float] = []
        for _ in range(RUNS):
            for w in (1, 2):
                c0, t0 = _cpu_s(), time.perf_counter()
                run_batch_bags(bags, opts, out, workers=w, make_plots=False)
                walls[w].append(time.perf_counter() - t0)
                cpus[w].append(_cpu_s() - c0)
                loads.append(os.getloadavg()[0])
        t1, t2 = statistics.median(walls[1]), statistics.median(walls[2])
        c1, c2 = statistics.median(cpus[1]), statistics.median(cpus[2])
        load = f"1-min load average {min(loads):.1f}-{max(loads):.1f} on {os.cpu_count()} cores"
        rows.append({"name": "batch_20_bags_workers_1_s", "value": round(t1, 2), "unit": "s",
                     "note": f"no plots; runs {[round(x, 2) for x in walls[1]]}"})
        rows.append({"name": "batch_20_bags_workers_2_s", "value": round(t2, 2), "unit": "s",
                     "note": f"no plots; runs {[round(x, 2) for x in walls[2]]}"})
        rows.append({"name": "batch_speedup_2_workers", "value": round(t1 / t2, 2), "unit": "x",
                     "note": f"ideal 2.0 on 2 idle cores; {load}"})
        rows.append({"name": "batch_cpu_overhead_2_workers", "value": round(c2 / c1, 2), "unit": "x",
                     "note": f"CPU s (self + workers) at 2 / at 1 worker ({c2:.2f} / {c1:.2f}): 1.0 = no overhead"})
        rows.append({"name": "batch_parallelism_2_workers", "value": round(c2 / t2, 2), "unit": "cores",
                     "note": "CPU s / wall s at 2 workers: below 2 when other users hold the cores"})
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
