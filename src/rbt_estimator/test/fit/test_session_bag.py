"""Session-style bags: tests from cell/state, ids from CellState.test_id, Jc from the calibration
topic, and the ``--use-bag-estimate`` path on an ``estimate`` topic written by the estimate CLI.

The bag is built from simulate() output (the demo's paper_100 bag) through rbt_bag's writer and
type store: its messages copied, plus cell/state transitions as the cell controller publishes them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rbt_estimator.fit.bagio import STATE_TESTING, CellStateEvent
from rbt_estimator.fit.points import Series, windows_from_states
from rbt_estimator.offline.fit_cli import main as fit_main

PARAMS = Path(__file__).resolve().parents[4] / "src/rbt_sim_plant/config/paper_table1.yaml"
JC_TRUE = 3.825  # docs/model.md: J_ring + 2 J_r
MU_P, SLIP_PEAK = 0.7, 0.09145  # docs/model.md: Table 1 tire peak and slip at the peak
S = 1_000_000_000
# (stamp, state, test_id, reason): the brake ramp of paper_100 starts at 2.0 s, the wheel locks ~2.6 s
STATES = [(0, 2, "", "motor on"), (int(1.5 * S), 3, "", "speed reached"),
          (int(1.95 * S), STATE_TESTING, "T-0042", "test T-0042 started (tire-modelling mode)"),
          (int(3.6 * S), 6, "T-0042", "stop requested")]


def _with_cell_state(src: Path, out: Path, states: list[tuple[Any, ...]], drop_meta: tuple[str, ...] = ()) -> None:
    """``src`` with cell/state transitions (stamp, state, test_id, reason[, vehicle_id, tire_id])
    written as the driver publishes them (every other CellState field at its zero value), without
    the custom-metadata keys ``drop_meta``."""
    from rbt_bag.qos import qos_profile
    from rbt_bag.reader import open_bag
    from rbt_bag.testing import message
    from rbt_bag.types import typestore
    from rbt_bag.writer import BagWriter

    store = typestore()
    T = store.types
    with open_bag(src) as bag, BagWriter(out, custom_metadata={k: v for k, v in bag.custom_data.items()
                                                                if k not in drop_meta}) as w:
        for name, info in bag.topics().items():
            w.add_topic(name, info.msgtype, qos=info.offered_qos_profiles or None)
        w.add_topic("/rbt/cell/state", "rbt_msgs/msg/CellState",
                    qos=[qos_profile("reliable", "transient_local", "keep_last", 1)])
        pending = sorted(states)
        for m in bag.records():  # the stored records: publish times too
            while pending and pending[0][0] <= m.log_time_ns:
                ns, state, tid, reason, *tags = pending.pop(0)
                vehicle, tire = tags if tags else ("", "")
                hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // S, nanosec=ns % S),
                                               frame_id="")
                msg = message("rbt_msgs/msg/CellState", header=hdr, state=state, wheel_present=True, motor_on=True,
                              test_id=tid, reason=reason, vehicle_id=vehicle, tire_id=tire)
                w.write("/rbt/cell/state", store.serialize_cdr(msg, "rbt_msgs/msg/CellState"), ns, ns)
            w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)


@pytest.fixture(scope="module")
def session_bag(demo_bags: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """paper_100 + cell/state, then the estimate CLI adds `estimate` and `calibration` (Jc
    identified on the spin-up bag), as a live session's bag holds them."""
    from rbt_estimator.offline.estimate_cli import main as estimate_main

    d = tmp_path_factory.mktemp("session")
    _with_cell_state(demo_bags["paper_100"], d / "with_state", STATES)
    out = d / "session_bag"
    assert estimate_main([str(d / "with_state"), "--out", str(out),
                          "--calibration-bag", str(demo_bags["paper_spinup_no_wheel"])]) == 0
    return out


def _fit(bag: Path, out: Path, *extra: str) -> dict[str, Any]:
    rc = fit_main([str(bag), "--out", str(out), "--workers", "1", "--no-plots", "--no-progress", *extra])
    assert rc == 0
    return json.loads((out / "report.json").read_text())


@pytest.mark.parametrize("mode", ["sensors", "bag_estimate"])
def test_session_bag_tests_from_cell_state(session_bag: Path, tmp_path: Path, mode: str) -> None:
    extra = ("--use-bag-estimate",) if mode == "bag_estimate" else ()
    report = _fit(session_bag, tmp_path / "r", *extra)
    assert [t["id"] for t in report["tests"]] == ["T-0042"]  # CellState.test_id, not a detected id
    t = report["tests"][0]
    assert t["window"]["source"] == "cell/state" and t["mode"] == "tire-modelling"
    assert t["window"]["end_reason"] == "stop requested" and t["status"] == "complete"
    # the window is the TESTING interval (1.95-3.6 s after the first sample at 0): the first and
    # last estimator samples inside it, 1 ms grid
    assert t["window"]["start_s"] == pytest.approx(1.95, abs=1.5e-3)
    assert t["window"]["stop_s"] == pytest.approx(3.6, abs=1.5e-3)
    # Jc from the bag's calibration topic (identified by the estimate CLI on the spin-up bag)
    cal = t["calibration"]
    assert cal["source_kind"] == "calibration topic" and cal["source"] == "/rbt/calibration topic"
    assert cal["method"] == "integral-ls" and cal["sample_count"] > 1000
    # the estimator's acceptance target: within 3 sigma of its own (< 0.3 %) uncertainty
    assert cal["inertia_jc_stddev"] < 3e-3 * JC_TRUE
    assert abs(cal["inertia_jc"] - JC_TRUE) <= 3.0 * cal["inertia_jc_stddev"]
    assert report["calibration"]["source_kind"] == "calibration topic"
    # the fit's acceptance targets on this one locked-wheel test (the same bound as test_pipeline's paper_100)
    e = t["truth"]["fits"][t["best_fit"]]
    assert e["rms_vs_true_curve"] < 0.01
    assert abs(e["peak_rel_error"]) < 0.01 and abs(e["slip_at_peak_rel_error"]) < 0.10
    u = t["truth"]["fits_uncorrected"][t["best_fit"]]
    assert u["rms_vs_true_curve"] > e["rms_vs_true_curve"]
    assert t["mu_tire_sliding"] == pytest.approx(0.5, abs=0.005)  # locked wheel: mu_s (Table 1)


def test_windows_from_states_pairs_testing_intervals() -> None:
    n = 1000
    t_s = np.arange(n) * 1e-3
    z = np.zeros(n)
    s = Series(t_s=t_s, t0_ns=5 * S, slip=z, brake_force_n=z, brake_force_corrected_n=z, roller_omega_rad_s=z,
               idler_omega_rad_s=z, roller_alpha_rad_s2=z, status=np.zeros(n, np.uint32),
               wheel_present=np.ones(n, bool), wheel_load_n=4675.0, normal_force_n=5350.4, inertia_jc_kg_m2=3.8)
    ev = [CellStateEvent(5 * S + 100_000_000, STATE_TESTING, "a", "start"),
          CellStateEvent(5 * S + 300_000_000, 6, "a", "slip cut-off 27.4 %"),
          CellStateEvent(5 * S + 500_000_000, STATE_TESTING, "", "start"),  # no id: numbered
          CellStateEvent(5 * S + 800_000_000, 7, "", "sensor timeout")]
    w = windows_from_states(s, ev, "bag")
    assert [(x.test_id, x.start, x.stop, x.reason) for x in w] == [
        ("a", 100, 300, "slip cut-off 27.4 %"), ("bag-2", 500, 800, "sensor timeout")]


def test_truth_curve_from_the_bags_own_parameters(demo_bags: dict[str, Path], tmp_path: Path) -> None:
    """A bag simulated with another tire (mu_p 0.85): the truth comparison uses the bag's own
    rbt.plant_yaml tire, and the report says so (the paper's 0.7 curve would be off by 21 %).
    Calibrated by the spin-up bag (Jc and the drive characteristic: the drive-model filter)."""
    from fit_sim import simulate_bag

    bag = simulate_bag(tmp_path / "b85", "paper_100", plant_overrides={"tire": {"julien": {"mu_peak": 0.85}}})
    assert fit_main([str(demo_bags["paper_spinup_no_wheel"]), str(bag), "--out", str(tmp_path / "r"), "--workers",
                     "1", "--no-plots", "--no-progress", "--models", "julien"]) == 0
    report = json.loads((tmp_path / "r/report.json").read_text())
    t = report["tests"][0]
    assert t["truth"]["true_curve_source"].startswith("bag metadata rbt.plant_yaml plant.tire")
    e = t["truth"]["fits"]["julien"]
    assert e["true_peak_mu_tire"] == pytest.approx(0.85, abs=1e-9)  # refined peak of the bag's own curve
    assert abs(e["peak_rel_error"]) < 0.01
    # the truth's friction force agrees with that curve (the sim's own mu(s)): consistency ~0
    assert t["truth"]["params_consistency_rms"] < 1e-6


def test_no_recorded_plant_no_truth_curve(demo_bags: dict[str, Path], tmp_path: Path) -> None:
    """sim/truth without a recorded plant model: the forces are compared, the fitted curves are not,
    and the report says why (never the paper's curve by default)."""
    from rbt_bag.reader import open_bag
    from rbt_bag.writer import BagWriter

    out = tmp_path / "noplant"
    with open_bag(demo_bags["paper_100"]) as bag:
        meta = {k: v for k, v in bag.custom_data.items() if k != "rbt.plant_yaml"}
        with BagWriter(out, custom_metadata=meta) as w:
            for name, info in bag.topics().items():
                w.add_topic(name, info.msgtype, qos=info.offered_qos_profiles or None)
            for m in bag.messages():
                pub = getattr(m, "publish_time_ns", None)
                w.write(m.topic, m.data, m.log_time_ns, m.log_time_ns if pub is None else pub)
    report = _fit(out, tmp_path / "r", "--jc", str(JC_TRUE), "--models", "julien")
    tr = report["tests"][0]["truth"]
    assert tr["true_curve_source"].startswith("no true tire curve") and tr["fits"] == {}
    assert "no comparison with a true tire curve" in tr["true_curve_note"]
    assert tr["mu_corrected"]["rms"] is not None  # sim/truth's forces still compared


def test_repeated_test_ids_get_one_verdict_each(demo_bags: dict[str, Path], tmp_path: Path) -> None:
    """Two TESTING intervals of paper_100 with the same CellState.test_id: two tests, two unique keys,
    two verdicts (a verdict keyed by the id alone would lose one)."""
    states = [(int(1.95 * S), STATE_TESTING, "T-1", "test T-1 started (inspection mode)"),
              (int(2.2 * S), 6, "T-1", "stop requested"),
              (int(2.25 * S), STATE_TESTING, "T-1", "test T-1 started (inspection mode)"),
              (int(3.6 * S), 6, "T-1", "stop requested")]
    _with_cell_state(demo_bags["paper_100"], tmp_path / "b", states)
    report = _fit(tmp_path / "b", tmp_path / "r", "--jc", str(JC_TRUE), "--models", "julien")
    assert [t["id"] for t in report["tests"]] == ["T-1", "T-1"]
    keys = [t["key"] for t in report["tests"]]
    assert len(set(keys)) == 2 and set(report["verdicts"]["efficiency"]) == set(keys)
    assert all(t["verdict"]["test"] == t["key"] for t in report["tests"])


def _tagged(src: Path, out: Path, test_id: str, vehicle: str, tire: str, *, stop_s: float) -> Path:
    """``src`` with one TESTING interval 1.95 s .. ``stop_s`` of the given vehicle and tire, and no
    recorded plant model (the tire's identity is then the request's tire_id alone)."""
    states = [(int(1.95 * S), STATE_TESTING, test_id, f"test {test_id} started (tire-modelling mode)", vehicle, tire),
              (int(stop_s * S), 6, test_id, "stop requested", vehicle, tire)]
    _with_cell_state(src, out, states, drop_meta=("rbt.plant_yaml",))
    return out


def test_tests_are_combined_only_for_the_same_vehicle_and_known_tire(demo_bags: dict[str, Path],
                                                                     tmp_path: Path) -> None:
    """The start_test request's vehicle_id and tire_id, recorded in cell/state: the 100 % and 25 %
    tests of one tire are combined; the same two tests labelled as different tires, or of the same
    tire on different vehicles, are not (the paper's tire in both bags: only the ids tell them apart)."""
    def fit(tags_100: tuple[str, str], tags_25: tuple[str, str], name: str) -> dict[str, Any]:
        a = _tagged(demo_bags["paper_100"], tmp_path / f"{name}_100", "A", *tags_100, stop_s=3.6)
        b = _tagged(demo_bags["paper_25"], tmp_path / f"{name}_25", "B", *tags_25, stop_s=3.9)
        rc = fit_main([str(a), str(b), "--out", str(tmp_path / name), "--workers", "1", "--no-plots",
                       "--no-progress", "--jc", str(JC_TRUE), "--models", "julien"])
        assert rc == 0
        return json.loads((tmp_path / name / "report.json").read_text())

    same = fit(("V1", "DOT 4521"), ("V1", "DOT 4521"), "same")
    assert [(t["vehicle_id"], t["tire_id"], t["tire_identity"]) for t in same["tests"]] == \
        [("V1", "DOT 4521", "tire_id DOT 4521")] * 2
    assert all(t["status"] == "complete" for t in same["tests"])
    (c,) = same["combined"]
    assert sorted(c["tests"]) == sorted(t["key"] for t in same["tests"])
    assert c["vehicle_id"] == "V1" and c["tire_identity"] == "tire_id DOT 4521"
    for name, tags_25 in (("other_tire", ("V1", "DOT 9999")), ("other_vehicle", ("V2", "DOT 4521"))):
        r = fit(("V1", "DOT 4521"), tags_25, name)
        assert r["combined"] == [], name
        reasons = {x["reason"] for x in r["grouping"]["not_combined"]}
        assert reasons == {"no other complete test of the same cell, vehicle and known tire"}, name
    unknown = fit(("V1", ""), ("V1", ""), "unknown")  # no tire id, no plant record: the tire is unknown
    assert unknown["combined"] == [] and [t["tire_identity"] for t in unknown["tests"]] == [None, None]
    assert all("tire unknown" in x["reason"] for x in unknown["grouping"]["not_combined"])
