"""Estimator benchmarks: accuracy against the simulator's truth (issue-4 targets), the design
comparison that justifies the acceleration estimator, batch == streaming, and throughput.

Rows: name / value / unit / note; timings are medians of RUNS runs.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src/rbt_estimator/test"))  # sim_util: simulator runs + scoring

RUNS = 3
CASES = ("paper_100", "paper_25", "paper_2p5")
JC_SEEDS = range(6)


def _median(f: Any) -> float:
    ts = []
    for _ in range(RUNS):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _accuracy_rows() -> list[dict[str, object]]:
    import sim_util

    rows: list[dict[str, object]] = []
    for coarse in (False, True):
        suite = "coarse (1024 cpr, 10 N)" if coarse else "default (4096 cpr, 5 N)"
        for case in CASES:
            causal, offline = sim_util.estimate_case(case, coarse=coarse)
            for mode, s, (t_rms, t_max) in (("offline", offline, (0.004, 0.03)), ("causal", causal, (0.006, 0.04))):
                tgt = (f"target <= {t_rms} / {t_max}" if not coarse else "target: corrected < uncorrected")
                rows.append({"name": f"{case} {mode} mu_corrected RMS / max", "unit": "-",
                             "value": f"{s.rms_corrected:.4f} / {s.max_corrected:.4f}",
                             "note": f"{suite}; {tgt}; true Jc; {s.samples} braking samples"})
                rows.append({"name": f"{case} {mode} mu uncorrected RMS / max", "unit": "-",
                             "value": f"{s.rms_uncorrected:.4f} / {s.max_uncorrected:.4f}", "note": suite})
    errs = []
    for seed in JC_SEEDS:
        jc, sigma, truth = sim_util.jc_of_spinup(seed)
        errs.append(abs(jc - truth) / truth)
        rows.append({"name": f"Jc paper_spinup_no_wheel seed {seed}", "unit": "kg m^2",
                     "value": f"{jc:.5f} +- {sigma:.5f}",
                     "note": f"error {100 * (jc - truth) / truth:+.3f} % = {(jc - truth) / sigma:+.2f} sigma; "
                             "target |err| <= 0.3 % and <= 3 sigma"})
    rows.append({"name": "Jc max |error| over seeds", "value": round(100 * max(errs), 3), "unit": "%",
                 "note": f"{len(errs)} seeds; target <= 0.3"})
    return rows


def _design_rows() -> list[dict[str, object]]:
    """Acceleration estimators against sim truth on paper_25 (the design justification)."""
    import scipy.signal as sig
    import sim_util
    from rbt_estimator.core.estimator import run_batch, smooth

    r = sim_util.run_sim("paper_25", 0)
    mask = sim_util.braking_mask(r)
    truth = r.roller_alpha_rad_s2
    dt = r.sample_period_s
    q = 2 * math.pi / r.roller_counts_per_rev
    theta = (r.roller_count - r.roller_count[0]) * q
    rows: list[dict[str, object]] = []

    def add(name: str, alpha: np.ndarray, note: str) -> None:
        e = (alpha - truth)[mask]
        rows.append({"name": f"alpha {name}", "value": f"{np.sqrt(np.mean(e**2)):.3f} / {np.max(np.abs(e)):.2f}",
                     "unit": "rad/s^2 RMS / max", "note": note})

    add("central 2nd difference of counts", np.gradient(np.gradient(theta, dt), dt), "naive")
    speed = np.gradient(theta, dt)
    add("Savitzky-Golay (51, 3) on encoder speed", sig.savgol_filter(speed, 51, 3, deriv=1, delta=dt),
        "zero-phase, model-notes' naive method")
    cfg = sim_util.estimator_config()
    for label, c in (("kinematic Kalman", cfg.replace(drive_inertia_kg_m2=0.0)), ("drive-model Kalman", cfg)):
        est = run_batch(c, sim_util.blocks_of(r), r.inertia_jc_kg_m2)
        add(f"{label} causal", np.concatenate([b.roller_alpha_rad_s2 for b in est]), "live path")
        add(f"{label} RTS smoothed", np.concatenate([b.roller_alpha_rad_s2 for b in smooth(c, est)]),
            "offline path")
    # Jc * alpha error in mu units: 3.825 / (0.12 * 4675) = 0.0068 per rad/s^2
    return rows


def _split_rows() -> list[dict[str, object]]:
    import sim_util
    from rbt_estimator.core.estimator import run_batch

    r = sim_util.run_sim("paper_25", 0)
    cfg = sim_util.estimator_config()
    ref = run_batch(cfg, sim_util.blocks_of(r, len(r.t_s)), 3.825)  # batch: one block per stream
    worst = 0.0
    for block in (1, 7, 10, 33):
        got = run_batch(cfg, sim_util.blocks_of(r, block), 3.825, streaming=True)
        a = np.concatenate([b.mu_corrected for b in got])
        b = np.concatenate([b.mu_corrected for b in ref])
        worst = max(worst, float(np.nanmax(np.abs(a - b))))
    return [{"name": "batch vs streaming max |diff| mu_corrected", "value": worst, "unit": "-",
             "note": "streaming in blocks of 1, 7, 10, 33 vs batch; target <= 1e-12"}]


def _throughput_rows() -> list[dict[str, object]]:
    import sim_util
    from rbt_estimator.core.estimator import Estimator, merge_contiguous, run_batch, smooth

    r = sim_util.run_sim("paper_session", 0)
    cfg = sim_util.estimator_config()
    n = len(r.t_s)
    rows: list[dict[str, object]] = []
    live = sim_util.blocks_of(r, 10)

    def live_run() -> None:
        e = Estimator(cfg, 3.825)
        for b in live:
            e.step(b)

    live_run()  # warm-up

    t = _median(live_run)
    per_s = n / t
    rows.append({"name": "live path (blocks of 10, 3 streams) core step", "value": round(per_s / 1000.0, 1),
                 "unit": "x real time", "note": f"median of {RUNS}; needs >= 3 (3 sensors x 1 kHz)"})
    long_blocks, n_long = _long_record(r, repeats=20)

    def offline() -> None:
        smooth(cfg, run_batch(cfg, long_blocks, 3.825))

    offline()  # warm-up (filter design cache)
    t = _median(offline)
    rows.append({"name": "offline core (batch causal + RTS smoother)", "value": round(n_long / t / 1e6, 2),
                 "unit": "M samples/s",
                 "note": f"median of {RUNS}; {n_long} samples x 3 streams in blocks of 10 (bag layout), "
                         "excluding bag decoding; target >= 1"})
    merged = merge_contiguous(long_blocks)

    def offline_arrays() -> None:
        smooth(cfg, run_batch(cfg, merged, 3.825))

    t = _median(offline_arrays)
    rows.append({"name": "offline core from whole-record arrays", "value": round(n_long / t / 1e6, 2),
                 "unit": "M samples/s", "note": f"median of {RUNS}; {n_long} samples, one block per stream "
                                                "(DAQ-file layout); target >= 1"})
    # the live node's per-message work: convert + step + build the output message
    try:
        from rbt_estimator.ros import convert, estimator_node

        from rbt_msgs.msg import BrakeEstimate, ForceSamples, SpeedSamples
    except ImportError:
        rows.append({"name": "node message path", "value": "", "unit": "", "note": "needs the ROS environment"})
        return rows
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    classes = {"BrakeEstimate": BrakeEstimate, "Header": Header, "Time": Time,
               "array": estimator_node._float_array, "uarray": estimator_node._uint_array}
    msgs: list[tuple[str, Any]] = []
    for blk in live:
        if hasattr(blk, "sensor"):
            m = SpeedSamples()
            m.first_index, m.sample_period = blk.first_index, blk.sample_period_s
            m.header.stamp.sec, m.header.stamp.nanosec = blk.stamp_ns // 10**9, blk.stamp_ns % 10**9
            m.angular_velocity = estimator_node._float_array(blk.omega_rad_s)
            m.count = blk.count.tolist()
            m.counts_per_revolution = blk.counts_per_rev
            msgs.append((blk.sensor, m))
        else:
            f = ForceSamples()
            f.first_index, f.sample_period = blk.first_index, blk.sample_period_s
            f.header.stamp.sec, f.header.stamp.nanosec = blk.stamp_ns // 10**9, blk.stamp_ns % 10**9
            f.force = estimator_node._float_array(blk.force_n)
            msgs.append(("force", f))

    def node_path() -> None:
        e = Estimator(cfg, 3.825)
        for kind, m in msgs:
            blk = convert.force_block(m) if kind == "force" else convert.speed_block(m, kind)
            for est in e.step(blk):
                convert.estimate_msg(est, classes)

    t = _median(node_path)
    rows.append({"name": "node callback path (convert + step + BrakeEstimate)", "value": round(n / t / 1000.0, 1),
                 "unit": "x real time", "note": f"median of {RUNS}; without DDS; needs >= 3"})
    return rows


def _long_record(r: Any, repeats: int) -> tuple[list[Any], int]:
    """`repeats` copies of a run back to back (indices, stamps and counts continued), blocks of 10."""
    import sim_util
    from rbt_estimator.core.types import ForceBlock, SpeedBlock

    n = len(r.t_s)
    out: list[Any] = []
    period_ns = round(r.sample_period_s * 1e9)
    for k in range(repeats):
        for b in sim_util.blocks_of(r, 10):
            di, dt_ns = k * n, k * n * period_ns
            if isinstance(b, SpeedBlock):
                dc = k * int(r.roller_count[-1] if b.sensor == "roller" else r.idler_count[-1])
                out.append(SpeedBlock(b.sensor, b.stamp_ns + dt_ns, b.first_index + di, b.sample_period_s,
                                      b.omega_rad_s, b.count + dc, b.counts_per_rev))
            else:
                out.append(ForceBlock(b.stamp_ns + dt_ns, b.first_index + di, b.sample_period_s, b.force_n))
    return out, n * repeats


def run() -> list[dict[str, object]]:
    return [*_accuracy_rows(), *_design_rows(), *_split_rows(), *_throughput_rows()]


if __name__ == "__main__":
    for row in run():
        print(row)
