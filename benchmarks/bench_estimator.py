"""Estimator benchmarks: accuracy against the simulator's truth (acceptance targets), the design
comparison that justifies the acceleration estimator, batch == streaming, and throughput.

Rows: name / value / unit / note; timings are medians of RUNS runs.
"""

from __future__ import annotations

import itertools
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
        "zero-phase, the naive method of docs/model.md (sensors)")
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


LONG_S = 60.0  # length of the throughput record: a long run, 60 s of paper_100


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
    from rbt_tools.stamps import set_stamp
    from std_msgs.msg import Header

    classes = {"BrakeEstimate": BrakeEstimate, "Header": Header, "Time": Time,
               "array": estimator_node._float_array, "uarray": estimator_node._uint_array}
    msgs: list[tuple[str, Any]] = []
    for blk in live:
        if hasattr(blk, "sensor"):
            m = SpeedSamples()
            m.first_index, m.sample_period = blk.first_index, blk.sample_period_s
            set_stamp(m.header.stamp, blk.stamp_ns)
            m.angular_velocity = estimator_node._float_array(blk.omega_rad_s)
            m.count = blk.count.tolist()
            m.counts_per_revolution = blk.counts_per_rev
            msgs.append((blk.sensor, m))
        else:
            f = ForceSamples()
            f.first_index, f.sample_period = blk.first_index, blk.sample_period_s
            set_stamp(f.header.stamp, blk.stamp_ns)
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


# ------------------------------------------------------------------------------------ live graph
_BAD_INPUT = 2 | 4 | 8 | 128 | 1024  # GAP | DUPLICATE | OUT_OF_ORDER | SENSOR_TIMEOUT | STREAM_MISSING
LIVE_S = 10.0  # seconds of data through the graph
REPLAY_RATE = 5.0
REPLAY_S = 20.0


def _cpu_s(pid: int) -> float:
    """utime + stime of a process [s] (/proc/<pid>/stat fields 14 and 15)."""
    import os

    fields_ = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields_[11]) + int(fields_[12])) / os.sysconf("SC_CLK_TCK")


def _gaps(first_indices: list[int], block: int) -> int:
    """Missing blocks in a first_index sequence of blocks of `block` samples (duplicates ignored)."""
    idx = sorted(set(first_indices))
    return sum((b - a) // block - 1 for a, b in itertools.pairwise(idx) if b - a > block)


def _graph_run(source: str, seconds: float, tmp: Path) -> dict[str, Any]:
    """estimator + a sensor source (sim_plant live, or replay of a bag) as separate processes; a probe
    in this process counts sensor blocks and estimate blocks and samples the estimator's CPU time."""
    import os

    from rbt_tools.testing import GraphProbe, running, start_node

    from rbt_msgs.msg import BrakeEstimate, ForceSamples, SpeedSamples

    ns = f"/bench_est_{source}_{os.getpid()}"
    logs = tmp / f"logs_{source}"
    est: list[tuple[int, int, float]] = []
    sensors: dict[str, list[int]] = {"roller_speed": [], "idler_speed": [], "load_cell": []}
    with GraphProbe(name=f"bench_est_{source}_{os.getpid()}") as probe:
        probe.node.create_subscription(BrakeEstimate, f"{ns}/estimate",
                                       lambda m: est.append((int(m.first_index), int(m.status), time.monotonic())),
                                       1000)
        for topic, cls in (("roller_speed", SpeedSamples), ("idler_speed", SpeedSamples),
                           ("load_cell", ForceSamples)):
            probe.node.create_subscription(cls, f"{ns}/sensors/{topic}",
                                           lambda m, t=topic: sensors[t].append(int(m.first_index)), 1000)
        node = start_node("rbt_estimator", "estimator", namespace=ns, log_dir=logs)
        with running(node):
            probe.wait_for_subscriber(f"{ns}/sensors/load_cell", 30.0)
            probe.wait_for_publisher(f"{ns}/estimate", 30.0)
            cpu_idle0, t_idle0 = _cpu_s(node.pid), time.monotonic()
            if source == "live":
                src = start_node("rbt_sim_plant", "sim_plant", log_dir=logs, namespace=ns,
                                 params_file=ROOT / "src/rbt_common/config/cells/paper_tester.yaml",
                                 parameters={"duration_s": 0.0, "plant_file": str(
                                     ROOT / "src/rbt_sim_plant/config/plant/paper_plant.yaml")})
            else:
                bag = tmp / "replay_bag"
                if not bag.exists():
                    _write_bag(bag, ns, REPLAY_S)
                src = start_node("rbt_estimator", "replay", [str(bag), "--rate", str(REPLAY_RATE),
                                                             "--wait-for-subscribers-s", "20"], log_dir=logs)
            with running(src):
                probe.wait_for(lambda: len(est) >= 1, 60.0, "first estimate")
                cpu0, t0 = _cpu_s(node.pid), time.monotonic()
                idle_load = (cpu0 - cpu_idle0) / max(t0 - t_idle0, 1e-9)  # includes start-up spin: upper bound
                n_blocks = round(seconds * 100)
                probe.wait_for(lambda: len(est) >= n_blocks or not src.alive(), seconds / (
                    1.0 if source == "live" else REPLAY_RATE) * 3 + 30.0, f"{n_blocks} estimates")
                cpu1, t1 = _cpu_s(node.pid), time.monotonic()
                n_est_window = len(est)
                src.stop()
            # let the estimator drain what it has received
            last = max(sensors["roller_speed"], default=0)
            probe.wait_for(lambda: any(e[0] >= last for e in est), 10.0, "estimates up to the last roller block")
            for _ in range(20):
                probe.spin_once(0.02)
    roller = sensors["roller_speed"]
    first_e = [e[0] for e in est]
    span = [i for i in roller if i <= max(first_e)] if first_e else []
    status = 0
    for e in est[50:]:  # after the filter's warm-up
        status |= e[1]
    lo, hi = (min(first_e), max(first_e)) if first_e else (0, -10)
    return {"published_roller": len(span), "range": (lo, hi), "expected": (hi - lo) // 10 + 1,
            "sensor_blocks": sum(len(v) for v in sensors.values()),
            "estimates": len(est), "estimate_gaps": _gaps(first_e, 10),
            "input_gaps": {k: _gaps(v, 10) for k, v in sensors.items()},
            "input_flags": status & _BAD_INPUT, "load": (cpu1 - cpu0) / (t1 - t0), "window_s": t1 - t0,
            "window_blocks": n_est_window, "idle_load": idle_load}


def _write_bag(bag: Path, ns: str, seconds: float) -> None:
    import contextlib
    import io

    import yaml
    from rbt_sim_plant.offline import simulate_cli

    doc = yaml.safe_load((ROOT / "src/rbt_sim_plant/scenarios/paper_100.yaml").read_text())
    doc["scenario"]["duration_s"] = seconds
    scen = bag.parent / "replay_scenario.yaml"
    scen.write_text(yaml.safe_dump(doc))
    with contextlib.redirect_stdout(io.StringIO()):
        rc = simulate_cli.main(["--scenario", str(scen), "--out", str(bag), "--namespace", ns, "--no-truth"])
    if rc != 0:
        raise RuntimeError(f"simulate exited {rc}")


def _live_graph_rows() -> list[dict[str, object]]:
    import tempfile

    try:
        import rclpy  # noqa: F401

        from rbt_msgs.msg import BrakeEstimate  # noqa: F401
    except ImportError as exc:
        return [{"name": "estimator node through the graph", "value": "", "unit": "", "note": f"skipped: {exc}"}]
    rows: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for source, seconds in (("live", LIVE_S), ("replay", REPLAY_S)):
            try:
                r = _graph_run(source, seconds, tmp)
            except Exception as exc:
                rows.append({"name": f"estimator node, {source}", "value": "", "unit": "", "note": f"failed: {exc}"})
                continue
            what = ("sim_plant real time (1 kHz, blocks of 10: 3 x 100 blocks/s + sim/truth)" if source == "live"
                    else f"replay --rate {REPLAY_RATE:g} of a {REPLAY_S:g} s simulate bag (3 x "
                         f"{100 * REPLAY_RATE:g} blocks/s)")
            dropped = r["estimate_gaps"]
            rows.append({"name": f"estimator node {source}: dropped estimate blocks", "value": dropped,
                         "unit": "blocks",
                         "note": f"{what}; {r['estimates']} estimates, first_index {r['range'][0]}.."
                                 f"{r['range'][1]} = {r['expected']} blocks expected (the probe's own roller "
                                 f"subscription saw {r['published_roller']}: it may match late); first_index gaps in"
                                 f" the input seen by the probe "
                                 f"{r['input_gaps']}; node's input flags (gap/dup/order/timeout/missing) after "
                                 f"warm-up: {r['input_flags']}; target 0"})
            load = r["load"]
            rows.append({"name": f"estimator node {source}: CPU load", "value": round(100 * load, 1), "unit": "%",
                         "note": f"(utime+stime)/wall of the estimator process over {r['window_s']:.1f} s "
                                 f"({r['window_blocks']} estimate blocks); idle/start-up load "
                                 f"{100 * r['idle_load']:.1f} %; one core = 100 %"})
            if source == "live":
                rows.append({"name": "estimator node live: headroom (1 / load)", "value": round(1.0 / load, 1)
                             if load > 0 else math.inf, "unit": "x", "note": "target >= 3"})
            else:
                rows.append({"name": f"estimator node at {REPLAY_RATE:g}x real time: headroom (1 / load)",
                             "value": round(1.0 / load, 2) if load > 0 else math.inf, "unit": "x",
                             "note": "> 1 with 0 dropped = the node keeps up at this rate"})
    return rows


def run() -> list[dict[str, object]]:
    return [*_accuracy_rows(), *_design_rows(), *_split_rows(), *_throughput_rows(), *_live_graph_rows()]


if __name__ == "__main__":
    for row in run():
        print(row)
