"""The fit's acceptance targets (CONTRIBUTING.md) on simulated bags of the paper's tire (default sensors).

True curve: Julien, K = 40953 N, mu_p 0.7, mu_s 0.5, slip at peak 9.145 % (docs/model.md reference values).
Targets: best fit within 0.01 RMS of the true mu_tire curve over slip 0..1, its peak
within 1 % of 0.7, its slip at the peak within 10 % of 9.145 %; the same fit on uncorrected points
reported and worse.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rbt_estimator.fit import models as M  # noqa: N812
from rbt_estimator.fit.pipeline import FitOptions, process_bag
from rbt_estimator.fit.report import build_report, run_batch_bags

JC_TRUE = 3.825  # docs/model.md: J_ring + 2 J_r
MU_P, SLIP_PEAK = 0.7, 0.09145


@pytest.fixture(scope="module")
def batch(demo_bags: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("report")
    opts = FitOptions()
    bags = [str(demo_bags[c]) for c in ("paper_spinup_no_wheel", "paper_100", "paper_25", "paper_2p5")]
    outcomes = run_batch_bags(bags, opts, out, workers=2)
    return build_report(outcomes, opts, out), out


def _check(block: dict, truth: dict) -> dict:
    best = block["best_fit"]
    return truth["fits"][best] if "fits" in truth else truth[best]


def test_combined_best_fit_meets_the_targets(batch: tuple[dict, Path]) -> None:
    report, _ = batch
    assert len(report["combined"]) == 1
    c = report["combined"][0]
    # one simulated tire (the bags' recorded plant tire), vehicle not given
    assert len(c["tests"]) == 3 and c["basis"].startswith("same cell, side, vehicle (unknown) and known tire "
                                                          "(recorded plant tire JulienParams")
    e = c["truth"]["fits"][c["best_fit"]]
    assert e["rms_vs_true_curve"] < 0.01
    assert abs(e["peak_mu_tire"] / MU_P - 1.0) < 0.01
    assert abs(e["slip_at_peak"] / SLIP_PEAK - 1.0) < 0.10
    # the same fit on uncorrected points: reported, and worse on every measure
    u = c["truth"]["fits_uncorrected"][c["best_fit"]]
    assert u["rms_vs_true_curve"] > 2 * e["rms_vs_true_curve"]
    assert abs(u["peak_rel_error"]) > abs(e["peak_rel_error"])


def test_paper_100_alone_meets_the_targets(batch: tuple[dict, Path]) -> None:
    report, _ = batch
    t = next(t for t in report["tests"] if t["id"] == "paper_100-1")
    assert t["status"] == "complete" and "locked" in t["status_reason"]
    e = t["truth"]["fits"][t["best_fit"]]
    assert e["rms_vs_true_curve"] < 0.01
    assert abs(e["peak_rel_error"]) < 0.01 and abs(e["slip_at_peak_rel_error"]) < 0.10
    u = t["truth"]["fits_uncorrected"][t["best_fit"]]
    assert u["rms_vs_true_curve"] > e["rms_vs_true_curve"]
    # detected onset: the brake ramp starts at 2.0 s; 3-sigma crossing of a 10 kN/s force ramp < 20 ms later
    assert 2.0 <= t["window"]["start_s"] < 2.02 and t["window"]["source"] == "detected"
    # braking efficiency peaks at mu_p / cos(beta/2) = 0.801 (docs/model.md E9); noise 0.003 -> 1 %
    assert t["peak_mu_corrected"] == pytest.approx(0.801, rel=0.01)
    assert t["peak_mu"] < 0.75  # uncorrected: the roller inertia hides ~0.1 (the paper's point)
    assert t["mu_tire_peak"] == pytest.approx(0.7, rel=0.01)
    assert t["mu_tire_sliding"] == pytest.approx(0.5, abs=0.005)  # locked wheel: mu_s
    # the headline is the best identified fit's peak, with its interval; the raw maximum is secondary
    assert t["peak"]["model"] == t["best_fit"] and t["peak"]["source"] == "fit"
    assert t["slip_at_peak"] == pytest.approx(t["fits"][t["best_fit"]]["slip_at_peak"], rel=1e-12)
    assert t["slip_at_peak"] == pytest.approx(SLIP_PEAK, rel=0.10)
    lo, hi = t["peak"]["mu_tire_ci95"]
    assert lo < t["mu_tire_peak"] < hi and hi - lo < 0.01  # a locked-wheel sweep pins mu_p to < 1 %
    assert t["raw_maximum"]["mu_tire"] is not None and "secondary" in t["raw_maximum"]["note"]
    assert t["verdict"]["severity"] == "pass" and t["verdict"]["value_source"].startswith("fitted peak")


def test_calibration_from_the_spinup_bag(batch: tuple[dict, Path], demo_bags: dict[str, Path]) -> None:
    report, _ = batch
    cal = report["calibration"]
    for k in ("inertia_jc", "inertia_jc_stddev", "sample_count", "method"):
        assert k in cal
    # the estimator's acceptance target: the error within 3 sigma of its own uncertainty, which is
    # below 0.3 % (checked below); a single run is a draw (hold-out suite: max 0.1-0.3 % over 12 seeds)
    assert abs(cal["inertia_jc"] - JC_TRUE) <= 3.0 * cal["inertia_jc_stddev"]
    # the Jc is lent to the test bags: the block is the identification's own record, not "batch"
    spin_bag = str(demo_bags["paper_spinup_no_wheel"])
    own = next(c for c in report["calibrations"] if c["bag"] == spin_bag)
    assert own["source_kind"] == "spin-up"
    for k in ("inertia_jc", "inertia_jc_stddev", "sample_count", "method", "residual_rms_nm"):
        assert cal[k] == own[k], k
    assert cal["source_bag"] == spin_bag and cal["method"] == "integral-ls"
    # a 3 s no-wheel spin-up at 1 kHz: thousands of usable samples, a sigma well below the 0.3 % target
    assert cal["sample_count"] > 1000
    assert 0.0 < cal["inertia_jc_stddev"] < 3e-3 * JC_TRUE
    assert sorted(cal["used_by_tests"]) == ["paper_100/rbt/paper_100-1", "paper_25/rbt/paper_25-1",
                                            "paper_2p5/rbt/paper_2p5-1"]
    for tid in cal["used_by_tests"]:
        t = next(t for t in report["tests"] if t["key"] == tid)
        tc = t["calibration"]
        assert tc["source"].startswith("batch") and tc["source_kind"] == "batch"
        assert tc["source_bag"] == spin_bag
        for k in ("inertia_jc", "inertia_jc_stddev", "sample_count", "method"):
            assert tc[k] == own[k], k


def test_report_files(batch: tuple[dict, Path]) -> None:
    _report, out = batch
    doc = json.loads((out / "report.json").read_text())
    for t in doc["tests"]:
        for k in ("id", "key", "wheel_load_n", "normal_force_n", "peak_mu", "peak_mu_corrected", "slip_at_peak",
                  "mu_tire_peak", "mu_tire_sliding", "fits", "truth", "status", "peak", "raw_maximum", "climb_out",
                  "verdict", "tir"):
            assert k in t, k
        assert t["truth"]["true_curve_source"].startswith("bag metadata rbt.plant_yaml")
        for f in t["fits"].values():
            assert {"params", "rms", "curve"} <= set(f) and len(f["curve"]["slip"]) == len(f["curve"]["mu_tire"])
    for names in doc["plots"].values():
        for n in names:
            assert (out / n).stat().st_size > 10_000, n  # a rendered 880x500 plot, not an empty canvas
    assert (out / "points.csv").read_text().count("\n") > 5000
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 10
    assert (out / "combined-1_magic_formula.tir").is_file()
    # the 2.5 % hold never passes the peak: no .tir of its own, and the report says why
    t = next(t for t in doc["tests"] if t["id"] == "paper_2p5-1")
    assert t["tir"]["file"] is None and "peak" in t["tir"]["reason"]
    assert t["mu_tire_peak"] is None and t["slip_at_peak"] is None and t["peak"]["reason"]


def test_bad_bag_is_skipped(demo_bags: dict[str, Path], tmp_path: Path) -> None:
    from rbt_estimator.offline.fit_cli import main

    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x.mcap").write_bytes(b"not an mcap file")
    rc = main([str(bad), str(demo_bags["paper_100"]), "--out", str(tmp_path / "r"), "--workers", "1",
               "--no-plots", "--no-progress", "--jc", str(JC_TRUE)])
    assert rc == 3
    doc = json.loads((tmp_path / "r/report.json").read_text())
    assert len(doc["errors"]) == 1 and doc["errors"][0]["bag"] == str(bad)
    assert [t["id"] for t in doc["tests"]] == ["paper_100-1"]


def test_nothing_judged_is_no_verdict_and_a_nonzero_exit(demo_bags: dict[str, Path], tmp_path: Path) -> None:
    """A spin-up bag alone (no test): exit 4, 'no verdict'; every bag unreadable: exit 1, 'no verdict';
    a test without any calibration: its corrected efficiency is unknown, not judged (exit 4)."""
    from rbt_estimator.offline.fit_cli import EXIT_NOTHING_JUDGED, main

    common = ["--workers", "1", "--no-plots", "--no-progress", "--models", "julien"]
    rc = main([str(demo_bags["paper_spinup_no_wheel"]), "--out", str(tmp_path / "a"), *common])
    doc = json.loads((tmp_path / "a/report.json").read_text())
    assert rc == EXIT_NOTHING_JUDGED and doc["tests"] == [] and doc["verdicts"]["overall"] == "no verdict"
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x.mcap").write_bytes(b"not an mcap file")
    rc = main([str(bad), "--out", str(tmp_path / "b"), *common])
    doc = json.loads((tmp_path / "b/report.json").read_text())
    assert rc == 1 and doc["verdicts"]["overall"] == "no verdict" and len(doc["errors"]) == 1
    # paper_2p5 alone: no spin-up, no --jc, no calibration topic -> no Jc
    rc = main([str(demo_bags["paper_2p5"]), "--out", str(tmp_path / "c"), *common])
    doc = json.loads((tmp_path / "c/report.json").read_text())
    (t,) = doc["tests"]
    assert rc == EXIT_NOTHING_JUDGED and not t["corrected"] and t["peak_mu_corrected"] is None
    assert t["verdict"]["severity"] == "no verdict" and "calibration" in t["verdict"]["reason"]
    assert doc["verdicts"]["overall"] == "no verdict"


def test_a_bag_without_a_cell_configuration_is_refused(demo_bags: dict[str, Path], tmp_path: Path) -> None:
    """The bag's cell record removed: refused with the reason (never the paper's tester); with
    --cell it is fitted."""
    from rbt_bag.reader import open_bag
    from rbt_bag.writer import BagWriter
    from rbt_estimator.offline.fit_cli import main

    src = demo_bags["paper_100"]
    out = tmp_path / "nocell"
    with open_bag(src) as bag:
        meta = {k: v for k, v in bag.custom_data.items() if k != "rbt.cell_yaml"}
        with BagWriter(out, custom_metadata=meta) as w:
            for name, info in bag.topics().items():
                w.add_topic(name, info.msgtype, qos=info.offered_qos_profiles or None)
            for m in bag.messages():
                pub = getattr(m, "publish_time_ns", None)
                w.write(m.topic, m.data, m.log_time_ns, m.log_time_ns if pub is None else pub)
    common = ["--workers", "1", "--no-plots", "--no-progress", "--models", "julien", "--jc", str(JC_TRUE)]
    assert main([str(out), "--out", str(tmp_path / "r"), *common]) == 1
    doc = json.loads((tmp_path / "r/report.json").read_text())
    assert "records no cell configuration" in doc["errors"][0]["error"] and "--cell" in doc["errors"][0]["error"]
    cell = Path(__file__).resolve().parents[4] / "src/rbt_common/config/cells/paper_tester.yaml"
    assert main([str(out), "--out", str(tmp_path / "r2"), "--cell", str(cell), *common]) == 0


def test_bag_estimate_mode_needs_the_topic(demo_bags: dict[str, Path]) -> None:
    from rbt_estimator.fit.errors import BagContentError

    with pytest.raises(BagContentError, match="estimate"):
        process_bag(demo_bags["paper_100"], FitOptions(use_bag_estimate=True))


def test_fit_of_one_test_is_fast_enough_to_use(demo_bags: dict[str, Path]) -> None:
    """Not a benchmark (benchmarks/bench_fit.py measures); a sanity check that fitting terminates
    with converged fits and a finite curve."""
    runs = process_bag(demo_bags["paper_100"], FitOptions(inertia_jc_kg_m2=JC_TRUE))
    fits = runs[0].fits["paper_100/rbt/paper_100-1"]
    assert set(fits) == set(M.MODEL_NAMES)
    assert all(np.all(np.isfinite(f.curve()[1])) for f in fits.values())


def test_mu_tire_sliding_only_when_the_test_slides(batch: tuple[dict, Path]) -> None:
    """paper_100 locks the wheel: mu_s = 0.5 (Table 1); the 25 % and 2.5 % slip holds never reach
    slip 0.9: null with a reason (the 2.5 % hold used to report a fit's extrapolation, 0.41)."""
    report, _ = batch
    by_id = {t["id"]: t for t in report["tests"]}
    locked = by_id["paper_100-1"]
    assert locked["mu_tire_sliding"] == pytest.approx(0.5, abs=0.005)  # mu noise ~0.003 / sqrt(>1000 points)
    assert locked["mu_tire_sliding_source"].startswith("median of")
    for tid in ("paper_25-1", "paper_2p5-1"):
        t = by_id[tid]
        assert t["mu_tire_sliding"] is None, tid
        assert t["mu_tire_sliding_source"].startswith("not reached"), t["mu_tire_sliding_source"]


def test_sliding_criterion_needs_50_ms_at_high_slip() -> None:
    from rbt_estimator.fit.pipeline import MIN_SLIDING_S, SLIDING_SLIP, sliding_friction

    dt = 1e-3
    need = round(MIN_SLIDING_S / dt)  # 50 points at 1 kHz
    slip = np.concatenate([np.linspace(0.0, 0.89, 200), np.full(need - 1, 0.95)])
    mu_t = np.concatenate([np.full(200, 0.6), np.full(need - 1, 0.52)])
    value, why = sliding_friction(slip, mu_t, dt)
    assert value is None and "49 points" in why
    value, why = sliding_friction(np.append(slip, SLIDING_SLIP), np.append(mu_t, 0.52), dt)
    assert value == pytest.approx(0.52, abs=1e-12) and "50 points" in why


def test_progress_counts_each_pass_to_its_total(demo_bags: dict[str, Path], tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """Two passes (the spin-up bag lends its Jc to paper_2p5): each bar ends at its own total."""
    from rbt_estimator.offline.fit_cli import main

    bags = [str(demo_bags["paper_2p5"]), str(demo_bags["paper_spinup_no_wheel"])]
    rc = main([*bags, "--out", str(tmp_path / "r"), "--workers", "1", "--no-plots", "--models", "julien"])
    assert rc == 0
    err = capsys.readouterr().err
    # tqdm redraws with '\r'; the last state of each bar is "<done>/<total>"
    states = [seg for seg in err.replace("\n", "\r").split("\r") if "bag" in seg and "/" in seg]
    finals = {}
    for seg in states:
        desc = seg.split(":", 1)[0]
        finals[desc] = seg
    assert set(finals) == {"fit", "fit (Jc lent by the batch)"}, finals
    assert "2/2" in finals["fit"] and "1/1" in finals["fit (Jc lent by the batch)"]
    assert not any("3/2" in s or "2/1" in s or "bag [" in s for s in states)  # never past a total


def test_grouping_by_cell_vehicle_and_known_tire() -> None:
    """combine_groups on hand-made test references: only complete tests of one cell, side, vehicle
    and known tire are combined; an unknown tire is never combined, not even with a test of the same
    bag and wheel stint (the wheel may have been changed: nothing recorded says it was not)."""
    from dataclasses import replace

    from rbt_common.cell import load_cell
    from rbt_estimator.fit.pipeline import UNKNOWN_TIRE, TestRef, combine_groups
    from rbt_estimator.fit.points import MuSlipPoints

    cell = load_cell(Path(__file__).resolve().parents[4] / "src/rbt_common/config/cells/paper_tester.yaml")
    z = np.zeros(3)
    base = TestRef("b/rbt/a", "a", "/rbt", 4675.0, 5350.4, MuSlipPoints(z, z, z, z, z, z), False, bag="b",
                   station="/rbt", cell=cell, tire_identity="tire_id T1", vehicle_id="V1")
    refs = [base, replace(base, key="b/rbt/b"),  # same bag, same tire: combined
            replace(base, key="c/rbt/a", bag="c"),  # another bag, same vehicle and tire: combined too
            replace(base, key="b/rbt/c", tire_identity="tire_id T2"),  # other tire
            replace(base, key="b/rbt/d", vehicle_id="V2"),  # same tire id on another vehicle
            replace(base, key="b/rbt/e", cell=replace(cell, wheel_load_n=5000.0)),  # other cell (load)
            replace(base, key="b/rbt/f", complete=False),
            replace(base, key="b/rbt/g", tire_identity=None),  # unknown tire, same bag and stint
            replace(base, key="b/rbt/h", tire_identity=None)]
    groups, alone = combine_groups(refs)
    assert [[r.key for r in g] for g in groups] == [["b/rbt/a", "b/rbt/b", "c/rbt/a"]]
    why = {x["test"]: x["reason"] for x in alone}
    assert set(why) == {"b/rbt/c", "b/rbt/d", "b/rbt/e", "b/rbt/f", "b/rbt/g", "b/rbt/h"}
    assert why["b/rbt/g"] == why["b/rbt/h"] == UNKNOWN_TIRE
    assert why["b/rbt/f"] == "incomplete test: not combined"
    # an unknown vehicle is a value of its own: two tests of one known tire, vehicle unknown, combine
    g2, _ = combine_groups([replace(base, vehicle_id=None), replace(base, key="x", vehicle_id=None)])
    assert len(g2) == 1
