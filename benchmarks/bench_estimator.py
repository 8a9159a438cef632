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
    for case in CASES:  # the causal target over seeds of the sensor noise (the live path)
        per = [sim_util.estimate_case(case, seed=seed)[0] for seed in JC_SEEDS]
        rows.append({"name": f"{case} causal mu_corrected RMS / max, seeds 0-{len(per) - 1}", "unit": "-",
                     "value": " ".join(f"{p.rms_corrected:.4f}/{p.max_corrected:.3f}" for p in per),
                     "note": f"worst {max(p.rms_corrected for p in per):.4f} / "
                             f"{max(p.max_corrected for p in per):.4f}; target <= 0.006 / 0.04; true Jc"})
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


LONG_S = 60.0  # length of the throughput record (issue 4: "a long run")


def _long_run(tmp: Path) -> tuple[Any, Path]:
    """60 s of paper_100 (the scenario with a longer duration; the wheel stays locked) in memory and
    as a bag written by the simulator's `simulate` CLI."""
    import sim_util
    import yaml
    from rbt_sim_plant.core.params import params_from_dict
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    doc = yaml.safe_load((ROOT / "src/rbt_sim_plant/scenarios/paper_100.yaml").read_text())
    doc["scenario"]["duration_s"] = LONG_S
    doc["scenario"]["name"] = "paper_100_long"
    scen = tmp / "paper_100_long.yaml"
    scen.write_text(yaml.safe_dump(doc))
    r = simulate(params_from_dict(sim_util.param_tree()), load_scenario(str(scen)), 0)
    bag = tmp / "long_bag"
    import contextlib
    import io

    from rbt_sim_plant.offline import simulate_cli

    with contextlib.redirect_stdout(io.StringIO()):
        rc = simulate_cli.main(["--scenario", str(scen), "--out", str(bag), "--no-truth"])
    if rc != 0:
        raise RuntimeError(f"simulate exited {rc}")
    return r, bag


def _throughput_rows() -> list[dict[str, object]]:
    import tempfile

    import sim_util
    from rbt_estimator.core.estimator import Estimator, merge_contiguous, run_batch, smooth

    rows: list[dict[str, object]] = []
    cfg = sim_util.estimator_config()
    # live path: the core step on the node's block layout (paper_session, 7.2 s)
    rs = sim_util.run_sim("paper_session", 0)
    n_s = len(rs.t_s)
    live = sim_util.blocks_of(rs, 10)

    def live_run() -> None:
        e = Estimator(cfg, 3.825)
        for b in live:
            e.step(b)

    live_run()  # warm-up
    t = _median(live_run)
    rows.append({"name": "live path (blocks of 10, 3 streams) core step", "value": round(n_s / t / 1000.0, 1),
                 "unit": "x real time", "note": f"median of {RUNS}; needs >= 3 (3 sensors x 1 kHz)"})
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        r, bag = _long_run(tmp)
        n = len(r.t_s)
        blocks = sim_util.blocks_of(r, 10)
        what = (f"{n} estimator samples = {LONG_S:g} s of paper_100 (1 sample = roller + idler + load-cell "
                "sample aligned, filtered, smoothed, outputs)")

        def offline_blocks() -> None:
            smooth(cfg, run_batch(cfg, blocks, 3.825))

        offline_blocks()  # warm-up (filter design cache)
        t = _median(offline_blocks)
        rows.append({"name": "offline core, bag layout (3 x 6000 blocks of 10)", "value": round(n / t / 1e6, 2),
                     "unit": "M samples/s",
                     "note": f"median of {RUNS}; core only: merge_contiguous + batch causal filter + RTS "
                             f"smoother + outputs; {what}; no bag I/O; target >= 1"})
        merged = merge_contiguous(blocks)

        def offline_arrays() -> None:
            smooth(cfg, run_batch(cfg, merged, 3.825))

        t = _median(offline_arrays)
        rows.append({"name": "offline core, whole-record arrays", "value": round(n / t / 1e6, 2),
                     "unit": "M samples/s", "note": f"median of {RUNS}; core only, one block per stream "
                                                    f"(DAQ-file layout); {what}; target >= 1"})
        rows.extend(_cli_rows(tmp, bag, n))
    rows.extend(_node_path_rows(cfg, live, n_s))
    return rows


def _cli_rows(tmp: Path, bag: Path, n: int) -> list[dict[str, object]]:
    """`estimate IN_BAG --out OUT_BAG --calibration F` end to end, in process (no interpreter start-up)."""
    import contextlib
    import io
    import shutil

    from rbt_estimator.core.store import save_calibration
    from rbt_estimator.core.types import CalibrationRecord
    from rbt_estimator.offline import estimate_cli

    cal = tmp / "cal.json"
    save_calibration(CalibrationRecord(3.825, 0.002, 1000, 0.1, "integral-ls", True, "bench", 0, "bench", ""), cal)
    out = tmp / "out_bag"

    def cli() -> None:
        shutil.rmtree(out, ignore_errors=True)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            rc = estimate_cli.main([str(bag), "--out", str(out), "--calibration", str(cal)])
        if rc != 0:
            raise RuntimeError(f"estimate exited {rc}")

    try:
        cli()
    except ImportError as exc:  # rbt_bag / rosbags missing
        return [{"name": "estimate CLI end to end", "value": "", "unit": "", "note": f"not run: {exc}"}]
    t = _median(cli)
    return [{"name": "estimate CLI end to end on a 60 s bag", "value": round(n / t / 1e6, 3), "unit": "M samples/s",
             "note": f"median of {RUNS}: {t:.2f} s wall for {n} samples ({LONG_S:g} s, 24600 messages): bag read + "
                     "CDR decode + core + CDR encode + copy into a new MCAP bag; mostly rbt_bag/mcap I/O "
                     "(the core is ~0.05 s of it); no target"}]


def _node_path_rows(cfg: Any, live: list[Any], n: int) -> list[dict[str, object]]:
    """The live node's per-message work: convert + step + build the output message."""
    from rbt_estimator.core.estimator import Estimator

    try:
        from rbt_estimator.ros import convert, estimator_node

        from rbt_msgs.msg import BrakeEstimate, ForceSamples, SpeedSamples
    except ImportError:
        return [{"name": "node message path", "value": "", "unit": "", "note": "needs the ROS environment"}]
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
    return [{"name": "node callback path (convert + step + BrakeEstimate)", "value": round(n / t / 1000.0, 1),
             "unit": "x real time", "note": f"median of {RUNS}; without DDS; needs >= 3"}]


def run() -> list[dict[str, object]]:
    return [*_accuracy_rows(), *_design_rows(), *_split_rows(), *_throughput_rows()]


if __name__ == "__main__":
    for row in run():
        print(row)
