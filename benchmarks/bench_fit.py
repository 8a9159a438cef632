"""Tire fitting: one 4 s test (issue 7: < 2 s) and a batch of 20 bags at 1 and 2 workers.

Rows (medians of >= 3 runs):
* fit_one_test_s: the four models (corrected and uncorrected points) of paper_100's test, i.e.
  least_squares only, from extracted points;
* process_one_bag_s: one paper_100 bag end to end (read, estimator offline, detection, fits, no plots);
* batch_20_bags_workers_1_s / _2_s and their ratio (ideal 2.0 on 2 free cores; the machine is shared).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/rbt_sim_plant", "src/rbt_bag", "src/rbt_estimator"):
    if str(ROOT / sub) not in sys.path:
        sys.path.insert(0, str(ROOT / sub))

PARAMS = ROOT / "src/rbt_sim_plant/config/paper_table1.yaml"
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
        params = load_params(PARAMS)
        scen = load_scenario("paper_100")
        bags = []
        for i in range(N_BAGS):
            write_bag(params, scen, d / f"b{i:02d}", seed=i)
            bags.append(str(d / f"b{i:02d}"))
        opts = FitOptions(params_file=PARAMS, inertia_jc_kg_m2=JC, calibration_from="bench")
        runs = process_bag(bags[0], opts)
        pts = runs[0].points[runs[0].tests[0]["id"]]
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
        t1 = _median(lambda: run_batch_bags(bags, opts, out, workers=1, make_plots=False))
        t2 = _median(lambda: run_batch_bags(bags, opts, out, workers=2, make_plots=False))
        rows.append({"name": "batch_20_bags_workers_1_s", "value": round(t1, 2), "unit": "s", "note": "no plots"})
        rows.append({"name": "batch_20_bags_workers_2_s", "value": round(t2, 2), "unit": "s", "note": "no plots"})
        rows.append({"name": "batch_speedup_2_workers", "value": round(t1 / t2, 2), "unit": "x",
                     "note": "ideal 2.0 on 2 idle cores (machine shared)"})
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
