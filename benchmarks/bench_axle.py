"""The axle measures (fit/axle.py) against simulator truth, corrected against uncorrected.

Bags: two stations of the paper's tester (cell paper_tester, plant paper_plant: the load cell's
5 N noise) under one pedal (core/axle.py), calibration run, wheels on, 3.3 s of rolling, a pedal
ramp 0 -> 2400 N m over 1 s to lock-up. Each side's brakes as simulated are the reference (the
truth: the same definitions on sim/truth's tire force, on the same samples).

Rows:
* imbalance_error_{corrected,uncorrected}_{max,rms}_pp: the equal-time imbalance (HU form) minus
  the truth's, in percentage points, over ASYMMETRIES x SEEDS (weaker brake 85/70/50 % of the
  other, in time or 100 ms late; a late brake's rollers decelerate later, so the two uncorrected
  forces carry different inertia errors); target: corrected within 1 pp;
* peak_ratio_error_* and efficiency_error_*: the EU ratio of the two wheels' peaks and the axle
  efficiency (F_L + F_R) / (W_L + W_R), in percentage points;
* ovality_amplitude_rel_error_{corrected,uncorrected}_max: the once-per-revolution amplitude of each
  wheel's brake force against the truth's (same revolution, same wheel angle), ovality 15 %/5 %,
  a 4.5 s pedal hold; disc_ovality_rel_error_max: the disc's ovality estimate against the simulated
  one (the wheel's inertia takes 0.8 % of the fluctuation); target 5 %;
* binding_error_{max,rms}_n: binding of a wheel (25 N m = 68.5 N at the tire, the other 0; split by
  the lower-wheel assumption) against the simulated one, with the paper's 5 N load-cell noise and
  with a 0.5 N one; the load cell's resolution at the tire is 0.1 N L/r_r = 0.42 N.
"""

from __future__ import annotations

import math
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/rbt_sim_plant", "src/rbt_bag", "src/rbt_estimator", "src/rbt_common", "src/rbt_tools"):
    if str(ROOT / sub) not in sys.path:
        sys.path.insert(0, str(ROOT / sub))

SEEDS = (1, 2, 3)
#: (weaker side's brake gain, its delay [s])
ASYMMETRIES = ((0.85, 0.0), (0.7, 0.0), (0.5, 0.0), (0.7, 0.1))
R_W = 0.365  # the wheels' radius of the paper plant (the test's input)
RESOLUTION_N = 0.1 * 0.5 / 0.12  # load-cell ADC step at the tire, L/r_r * 0.1 N

BASE = {"scenario": {
    "name": "bench_axle", "duration_s": 9.0,
    "motor": {"enabled_at_start": True, "events": [{"t_s": 3.0, "enabled": False}, {"t_s": 3.2, "enabled": True}]},
    "wheel": {"present_at_start": False, "events": [{"t_s": 3.2, "present": True}]},
    "brake": {"start_s": 6.5, "profile": {"type": "ramp", "from_nm": 0.0, "to_nm": 2400.0, "duration_s": 1.0}},
    "axle": {"left": {}, "right": {}}}}


def _axle_summary(doc: dict[str, Any], seed: int, out: Path, plant_overrides: dict[str, Any] | None = None
                  ) -> dict[str, Any]:
    from rbt_common.stations import station_metadata
    from rbt_estimator.fit.axle import AxleConfig, axle_pairs, axle_truth_from_metadata, compute_axle, pair_windows
    from rbt_estimator.fit.pipeline import FitOptions, process_bag_full
    from rbt_sim_plant.core.axle import axle_from_dict, side_params
    from rbt_sim_plant.core.params import load_params, shipped_cell_file, shipped_plant_file, with_plant
    from rbt_sim_plant.offline.simulate_cli import write_axle_bag

    ax = axle_from_dict(doc)
    assert ax is not None
    base = load_params(shipped_cell_file(), shipped_plant_file())
    if plant_overrides:
        base = with_plant(base, plant_overrides)
    write_axle_bag({s: side_params(base, ax.side(s)) for s in ("left", "right")}, ax, out, seed=seed)
    cfg = AxleConfig(wheel_radius_m=R_W)
    runs = process_bag_full(out, FitOptions(models=("julien",), axle=cfg))
    (left, right), = axle_pairs(runs.runs)
    (wl, wr), = pair_windows(left, right)
    truth = {s: axle_truth_from_metadata(station_metadata(runs.custom_data, r.namespace), s)
             for s, r in (("left", left), ("right", right))}
    return compute_axle(left, right, wl, wr, cfg, 1, truth).summary


def _stats(values: list[float]) -> tuple[float, float]:
    return max(abs(v) for v in values), math.sqrt(statistics.fmean(v * v for v in values))


def run() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    err: dict[str, list[float]] = {k: [] for k in ("imb_c", "imb_u", "pr_c", "pr_u", "eff_c", "eff_u")}
    worst_u = (0.0, "")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for g, delay in ASYMMETRIES:
            for seed in SEEDS:
                scn = {"scenario": {**BASE["scenario"], "axle": {"left": {}, "right": {
                    "brake_gain": g, "brake_delay_s": delay}}}}
                a = _axle_summary(scn, seed, d / f"imb_{g}_{delay}_{seed}")
                e = a["truth"]["errors"]
                for q, tag in (("corrected", "c"), ("uncorrected", "u")):
                    err[f"imb_{tag}"].append(100.0 * e[q]["imbalance"])
                    err[f"pr_{tag}"].append(100.0 * e[q]["peak_ratio"])
                    err[f"eff_{tag}"].append(100.0 * e[q]["efficiency"])
                if abs(err["imb_u"][-1]) > abs(worst_u[0]):
                    worst_u = (err["imb_u"][-1], f"weaker brake {g:.0%}, {1e3 * delay:.0f} ms late, seed {seed}: "
                               f"truth {100 * a['truth']['imbalance']['value']:.1f} %")
        n = len(ASYMMETRIES) * len(SEEDS)
        cases = ", ".join(f"{g:.0%}/{1e3 * dl:.0f} ms" for g, dl in ASYMMETRIES)
        for key, name, note in (("imb", "imbalance_error", f"equal-time imbalance minus truth's, {n} bags ({cases}; "
                                 f"seeds {SEEDS}); target corrected <= 1 pp"),
                                ("pr", "peak_ratio_error", "weaker/stronger peak (EU form) minus truth's"),
                                ("eff", "efficiency_error", "(F_L + F_R)/(W_L + W_R) minus truth's")):
            for tag, q in (("c", "corrected"), ("u", "uncorrected")):
                mx, rms = _stats(err[f"{key}_{tag}"])
                rows.append({"name": f"{name}_{q}_max_pp", "value": round(mx, 3), "unit": "pp", "note": note})
                rows.append({"name": f"{name}_{q}_rms_pp", "value": round(rms, 3), "unit": "pp", "note": note})
        rows.append({"name": "imbalance_error_uncorrected_worst_case_pp", "value": round(worst_u[0], 2), "unit": "pp",
                     "note": worst_u[1]})
        # ovality and binding: the shipped axle_ovality_binding scenario's brakes
        import yaml
        from rbt_sim_plant.core.scenario import find_scenario

        ovb = yaml.safe_load(find_scenario("axle_ovality_binding").read_text(encoding="utf-8"))
        amp_c: list[float] = []
        amp_u: list[float] = []
        disc: list[float] = []
        bind: dict[str, list[float]] = {"noise 5 N": [], "noise 0.5 N": []}
        sig_bind: dict[str, list[float]] = {"noise 5 N": [], "noise 0.5 N": []}
        quiet = {"sensors": {"load_cell": {"noise_sigma_n": 0.5}}}
        for seed in SEEDS:
            for label, over in (("noise 5 N", None), ("noise 0.5 N", quiet)):
                a = _axle_summary(ovb, seed, d / f"ovb_{seed}_{label.split()[1]}", over)
                tw = a["truth"]["wheels"]
                for side in ("left", "right"):
                    w = a["wheels"][side]
                    if w.get("binding_n") is not None and side == "left":  # the right defines f_r (0 by assumption)
                        bind[label].append(tw[side]["binding_error_n"])
                        sig_bind[label].append(w["binding_sigma_n"])
                    if label == "noise 5 N":
                        amp_c.append(100.0 * tw[side]["ovality_amplitude_rel_error"])
                        amp_u.append(100.0 * tw[side]["ovality_amplitude_rel_error_uncorrected"])
                        disc.append(100.0 * tw[side]["disc_ovality_rel_error"])
        rows.append({"name": "ovality_amplitude_rel_error_corrected_max", "value": round(_stats(amp_c)[0], 3),
                     "unit": "%", "note": f"left 15 % / right 5 % disc ovality, {len(SEEDS)} seeds; target 5 %; "
                                          f"values {[round(v, 2) for v in amp_c]}"})
        rows.append({"name": "ovality_amplitude_rel_error_uncorrected_max", "value": round(_stats(amp_u)[0], 3),
                     "unit": "%", "note": "today's reading (the roller inertia term in it): "
                                          f"{[round(v, 2) for v in amp_u]}"})
        rows.append({"name": "disc_ovality_rel_error_max", "value": round(_stats(disc)[0], 3), "unit": "%",
                     "note": "A / (mean - drag) against the simulated disc ovality (the wheel's inertia takes ~0.8 %)"})
        for label, errors in bind.items():
            mx, rms = _stats(errors)
            sig = statistics.fmean(sig_bind[label])
            rows.append({"name": f"binding_error_max_n_{label.replace(' ', '_').replace('.', 'p')}",
                         "value": round(mx, 3), "unit": "N",
                         "note": f"{label}: rms {rms:.3f} N, reported sigma ~{sig:.2f} N; load-cell resolution at the "
                                 f"tire {RESOLUTION_N:.2f} N; errors {[round(v, 2) for v in errors]}"})
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
