# ruff: noqa: N812, PLR0917, E501
# (models as M: maths-style alias; builders take explicit arguments; HTML/.tir template lines)
"""The batch over many bags and the report: report.json, points.csv, PNG plots, report.html, .tir.

Each bag is processed by a worker (a process pool when ``workers > 1``) that writes that bag's
plots and returns JSON-able results; a bag that fails is reported under ``errors`` and skipped.
Bags without a calibration of their own get, in a second pass, the Jc identified on another bag
of the batch (e.g. a no-wheel spin-up bag recorded before the test bags).
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rbt_estimator.core.types import CalibrationRecord
from rbt_estimator.fit.pipeline import (
    CAL_BATCH,
    CAL_SPINUP,
    CAL_TOPIC,
    FitOptions,
    StationRun,
    TestRef,
    calibration_dict,
    combine_groups,
    combined_fit,
    process_bag_full,
)
from rbt_estimator.fit.verdict import DEFAULT_RULES, RuleSet, verdicts

REPORT_VERSION = 1


@dataclass
class BagOutcome:
    bag: str
    ok: bool
    error: str = ""
    stations: list[dict[str, Any]] = field(default_factory=list)
    refs: list[TestRef] = field(default_factory=list)
    needs_jc: bool = False
    #: (namespace, record, source text) of calibrations identified on this bag (spin-up or topic):
    #: the candidates to lend to the batch's bags without one
    identified: list[tuple[str, CalibrationRecord, str]] = field(default_factory=list)
    plots: dict[str, list[str]] = field(default_factory=dict)
    cell_source: str = ""
    cell_notes: list[str] = field(default_factory=list)
    true_curve_source: str = ""
    #: axle tests of the bag (fit/axle.py summaries): its .../left and .../right stations paired by time
    axles: list[dict[str, Any]] = field(default_factory=list)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def _plots_for(run: StationRun, out: Path, roller_radius_m: float, idler_radius_m: float) -> dict[str, list[str]]:
    from rbt_estimator.fit import plots

    made: dict[str, list[str]] = {}
    spin = plots.plot_spinup(run, out / f"{_safe(run.bag)}{_safe(run.namespace)}_jc_spinup.png")
    for w in run.windows:
        key = w.key or w.test_id
        tid = _safe(key)
        p = run.points[key]
        names = [
            plots.plot_mu_time(run, w, out / f"{tid}_mu_time.png"),
            plots.plot_mu_slip(f"{key}: mu-slip points and every fit", p.slip, p.mu_tire,
                               p.mu_tire_uncorrected, run.fits[key], run.fits_uncorrected[key],
                               run.true_tire, run.series.normal_force_n, out / f"{tid}_mu_slip.png"),
            plots.plot_speeds(run, w, out / f"{tid}_speeds.png", roller_radius_m, idler_radius_m),
        ]
        if spin:
            names.append(spin)
        made[key] = names
    if spin and not run.windows:
        made[f"{run.bag}{run.namespace}"] = [spin]
    return made


def process_one(path: str, options: FitOptions, out_dir: str, make_plots: bool = True) -> BagOutcome:
    """Worker: never raises (a bad bag becomes an outcome with ok = False)."""
    try:
        bag = process_bag_full(path, options)
        res = BagOutcome(bag=path, ok=True)
        res.cell_source = bag.cell.source
        res.cell_notes = list(bag.cell_notes)
        res.true_curve_source = bag.true_tire.source
        for run in bag.runs:
            if run.tests and run.calibration is None:
                res.needs_jc = True
            res.stations.append({"namespace": run.namespace, "side": run.side,
                                 "calibration": calibration_dict(run.calibration, run.calibration_source,
                                                                 run.calibration_kind, run.calibration_bag),
                                 "tests": run.tests})
            if (run.calibration is not None and run.calibration.valid
                    and run.calibration_kind in (CAL_SPINUP, CAL_TOPIC)):
                res.identified.append((run.namespace, run.calibration, run.calibration_source))
            cell = run.cell.cell if run.cell is not None else bag.cell.cell  # a station's own (an axle's)
            for t in run.tests:
                res.refs.append(TestRef(t["key"], t["id"], run.side, t["wheel_load_n"], t["normal_force_n"],
                                        run.points[t["key"]], "truth" in t, run.true_tire, run.true_curve_source,
                                        bag=run.bag, station=run.namespace, cell=cell,
                                        tire_identity=t["tire_identity"], vehicle_id=t["vehicle_id"],
                                        complete=t["status"] == "complete"))
            if make_plots:
                res.plots.update(_plots_for(run, Path(out_dir), cell.roller_radius_m, cell.idler_radius_m))
        res.axles = _axles_of(bag.runs, bag.custom_data, options, Path(out_dir), res.plots if make_plots else None)
        return res
    except Exception as exc:
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return BagOutcome(bag=path, ok=False, error=tb)


def _axles_of(runs: list[StationRun], custom: dict[str, str], options: FitOptions, out_dir: Path,
              plots: dict[str, list[str]] | None) -> list[dict[str, Any]]:
    """The axle tests of one bag (fit/axle.py): every .../left + .../right station pair, their tests
    paired by time; with ``plots``, each axle's force and imbalance plots are added there."""
    from rbt_common.stations import station_metadata

    from rbt_estimator.fit.axle import axle_pairs, axle_truth_from_metadata, compute_axle, pair_windows

    out: list[dict[str, Any]] = []
    for left, right in axle_pairs(runs):
        truth = {s: axle_truth_from_metadata(station_metadata(custom, r.namespace), s)
                 for s, r in (("left", left), ("right", right))}
        prefix = left.namespace.rstrip("/").rsplit("/", 1)[0]
        for i, (wl, wr) in enumerate(pair_windows(left, right, options.axle.pair_min_overlap_s), start=1):
            res = compute_axle(left, right, wl, wr, options.axle, i, truth)
            ident = f"{left.bag}{prefix}/axle-{i}"
            res.summary["id"] = ident
            if plots is not None:
                from rbt_estimator.fit import plots as P

                plots[ident] = [P.plot_axle_forces(ident, res.arrays, out_dir / f"{_safe(ident)}_forces.png"),
                                P.plot_axle_imbalance(ident, res.arrays, out_dir / f"{_safe(ident)}_imbalance.png")]
            out.append(res.summary)
    return out


#: names of the passes of run_batch_bags (the ``on_pass`` callback's first argument)
PASS_BAGS = "fit"
PASS_BATCH_JC = "fit (Jc lent by the batch)"


def run_batch_bags(bags: Sequence[str], options: FitOptions, out_dir: Path, workers: int = 1,
                   progress: Callable[[int], None] | None = None, make_plots: bool = True,
                   on_pass: Callable[[str, int], None] | None = None) -> list[BagOutcome]:
    """Process every bag (in parallel with ``workers`` > 1); results in the input order.

    There are one or two passes: every bag, then (when another bag of the batch identified a Jc)
    again the bags with tests but no calibration. ``on_pass(name, n_bags)`` is called before each
    pass and ``progress(1)`` after each bag of it, so a progress display can show one total per pass.
    """
    out_dir.mkdir(parents=True, exist_ok=True)

    def run_all(paths: Sequence[str], opts: FitOptions, name: str) -> list[BagOutcome]:
        if on_pass:
            on_pass(name, len(paths))
        results: dict[str, BagOutcome] = {}
        if workers <= 1 or len(paths) <= 1:
            for p in paths:
                results[p] = process_one(p, opts, str(out_dir), make_plots)
                if progress:
                    progress(1)
        else:
            if make_plots:  # matplotlib (~0.35 s): imported once here, inherited by the forked workers
                from rbt_estimator.fit import plots as _plots  # noqa: F401
            with ProcessPoolExecutor(max_workers=workers) as ex:
                futs = {ex.submit(process_one, p, opts, str(out_dir), make_plots): p for p in paths}
                for fut in as_completed(futs):
                    results[futs[fut]] = fut.result()
                    if progress:
                        progress(1)
        return [results[p] for p in paths]

    outcomes = run_all(list(bags), options, PASS_BAGS)
    # second pass: bags with tests but no Jc take the batch's first identified calibration (with its
    # own sigma, sample count and method; source_bag says where it was identified)
    if options.inertia_jc_kg_m2 is None and options.calibration_file is None:
        donor = next(((o.bag, ns, rec, src) for o in outcomes if o.ok for ns, rec, src in o.identified), None)
        redo = [o.bag for o in outcomes if o.ok and o.needs_jc]
        if donor is not None and redo:
            bag, ns, rec, src = donor
            opts2 = replace(options, batch_calibration=rec, batch_calibration_bag=str(Path(bag)),
                            batch_calibration_source=f"{ns}: {src}")
            again = {o.bag: o for o in run_all(redo, opts2, PASS_BATCH_JC)}
            outcomes = [again.get(o.bag, o) for o in outcomes]
    return outcomes


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def write_points_csv(path: Path, refs: list[TestRef]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(["test_id", "side", "t_s", "slip", "mu_uncorrected_fx_over_w", "mu_corrected_fx_over_w",
                     "mu_tire_corrected_fx_over_n", "mu_tire_uncorrected_fx_over_n"])
        for r in refs:
            p = r.points
            for row in zip(p.t_s, p.slip, p.mu, p.mu_corrected, p.mu_tire, p.mu_tire_uncorrected, strict=True):
                wr.writerow([r.test_id, r.side, *(f"{x:.6g}" if math.isfinite(x) else "" for x in row)])


def _unique_keys(tests: list[dict[str, Any]], refs: list[TestRef]) -> None:
    """Make the tests' keys unique across the batch (two bags may share a directory name)."""
    seen: dict[str, int] = {}
    by_key: dict[str, list[int]] = {}
    for i, r in enumerate(refs):
        by_key.setdefault(r.key, []).append(i)
    for t in tests:
        k = t["key"]
        seen[k] = seen.get(k, 0) + 1
        if seen[k] > 1:
            new = f"{k}~{seen[k]}"
            idx = by_key.get(k, [])
            if len(idx) >= seen[k]:
                j = idx[seen[k] - 1]
                refs[j] = replace(refs[j], key=new)
            t["key"] = new


def tir_extras_for(points_slip: np.ndarray, normal_force_n: float, wheel_load_n: float,
                   options: FitOptions) -> Any:
    from rbt_common.tir import TirExtras

    top = float(np.nanmax(points_slip)) if len(points_slip) and np.any(np.isfinite(points_slip)) else 1.0
    return TirExtras(unloaded_radius_m=options.tire_unloaded_radius_m,
                     vertical_stiffness_n_m=options.tire_vertical_stiffness_n_m,
                     slip_max=min(max(top, 1e-3), 1.0), fz_min_n=normal_force_n, fz_max_n=normal_force_n,
                     wheel_load_n=wheel_load_n)


def _mf_params(block: dict[str, Any]) -> Any:
    from rbt_common.tire import MagicFormulaParams

    mf = block["fits"].get("magic_formula")
    if mf is None:
        return None
    return MagicFormulaParams(**{k: v for k, v in mf["params"].items() if k in MagicFormulaParams.__dataclass_fields__})


def _tir_block(out_dir: Path, ident: str, block: dict[str, Any], slip: np.ndarray,
               normal_force_n: float, wheel_load_n: float, tests: list[str], options: FitOptions) -> dict[str, Any]:
    """Write the .tir of the Magic Formula fit when it is identified and the data pass its peak."""
    p = _mf_params(block)
    if p is None:
        return {"file": None, "reason": "no Magic Formula fit" + (f" ({block['fit_errors'].get('magic_formula')})"
                                                                  if block.get("fit_errors", {}).get("magic_formula") else "")}
    d = block["fits"]["magic_formula"]
    if not d["identified"]:
        return {"file": None, "reason": "Magic Formula fit not identified: " + "; ".join(d["identification_issues"])}
    if not d["peak_reached"]:
        return {"file": None, "reason": "Magic Formula peak not reached by the data: " + d["peak_reached_reason"]}
    extras = tir_extras_for(slip, normal_force_n, wheel_load_n, options)
    name = _write_tir(out_dir, ident, p, tests, extras)
    return {"file": name, "assumed": list(extras.assumed),
            "note": ("values not measured on the roller tester and not given (fit --tire-radius, "
                     "--tire-vertical-stiffness) are written as ASSUMED typical values") if extras.assumed else ""}


def build_report(outcomes: list[BagOutcome], options: FitOptions, out_dir: Path, rules: RuleSet = DEFAULT_RULES,
                 make_plots: bool = True, tir: bool = True) -> dict[str, Any]:
    """Assemble report.json (+ CSV, combined fits and their plots, .tir files, HTML)."""
    tests: list[dict[str, Any]] = []
    calibs: list[dict[str, Any]] = []
    refs: list[TestRef] = []
    plots: dict[str, list[str]] = {}
    sources: list[dict[str, Any]] = []
    axles: list[dict[str, Any]] = []
    for o in outcomes:
        if not o.ok:
            continue
        axles.extend(o.axles)
        sources.append({"bag": o.bag, "cell": o.cell_source, "cell_notes": o.cell_notes,
                        "true_curve": o.true_curve_source})
        for st in o.stations:
            calibs.append({"bag": o.bag, "namespace": st["namespace"], **st["calibration"]})
            tests.extend(st["tests"])
        refs.extend(o.refs)
        plots.update(o.plots)
    _unique_keys(tests, refs)
    top_cal = _top_calibration(calibs, tests)
    combined: list[dict[str, Any]] = []
    groups, alone = combine_groups(refs)
    for i, g in enumerate(groups, start=1):
        summary, arrays = combined_fit(g, options, i)
        if make_plots:
            from rbt_estimator.fit import plots as P

            tt = arrays["true_tire"]
            name = P.plot_mu_slip(f"{summary['id']} ({', '.join(summary['tests'])}): points and every fit",
                                  arrays["slip"], arrays["mu_tire"], arrays["mu_tire_uncorrected"], arrays["fits"],
                                  arrays["fits_uncorrected"], tt, summary["normal_force_n"],
                                  out_dir / f"{summary['id']}_mu_slip.png")
            plots[summary["id"]] = [name]
        if tir:
            summary["tir"] = _tir_block(out_dir, summary["id"], summary, arrays["slip"], summary["normal_force_n"], summary["wheel_load_n"], summary["tests"], options)
            summary["tir_file"] = summary["tir"]["file"]
        combined.append(summary)
    if tir:
        by_key = {r.key: r for r in refs}
        for t in tests:
            r = by_key.get(t["key"])
            if r is None:
                continue
            t["tir"] = _tir_block(out_dir, t["key"], t, r.points.slip, t["normal_force_n"], t["wheel_load_n"],
                                  [t["key"]], options)
            t["tir_file"] = t["tir"]["file"]
    write_points_csv(out_dir / "points.csv", refs)
    verdict = verdicts(tests, rules, options.retainer_fitted, axles=axles or None)
    for t in tests:
        t["verdict"] = verdict["efficiency"].get(t["key"])
    for a, av in zip(axles, verdict["axles"], strict=True):
        a["verdict"] = av
    report = {
        "report_version": REPORT_VERSION,
        "calibration": top_cal,
        "calibrations": calibs,
        "tests": tests,
        "combined": combined,
        "grouping": {"rule": "complete tests are combined only when they share the cell configuration, the side, "
                             "the vehicle (vehicle_id) and a known tire identity (the test's tire_id, else metadata "
                             "rbt.tire_id, and a simulated bag's recorded plant tire); a test of an unknown tire is "
                             "never combined",
                     "groups": [{"id": c["id"], "tests": c["tests"], "basis": c["basis"]} for c in combined],
                     "not_combined": alone},
        "verdicts": verdict,
        "axles": axles,
        "errors": [{"bag": o.bag, "error": o.error} for o in outcomes if not o.ok],
        "bags": [o.bag for o in outcomes],
        "sources": sources,
        "options": {"cell": options.cell.source if options.cell else "each bag's recorded cell configuration",
                    "use_bag_estimate": options.use_bag_estimate, "causal": options.causal,
                    "models": list(options.models), "loss": options.loss, "f_scale": options.f_scale,
                    "retainer_fitted": options.retainer_fitted,
                    "tire_unloaded_radius_m": options.tire_unloaded_radius_m,
                    "tire_vertical_stiffness_n_m": options.tire_vertical_stiffness_n_m,
                    "axle": asdict(options.axle)},
        "notes": [
            "mu / peak_mu / peak_mu_corrected: braking efficiency Fx/W (tester verdicts); mu_tire: tire-surface "
            "friction Fx/N with N = W/cos(beta/2) (tire models; docs/model.md)",
            "headline peak (peak_mu_corrected, peak_mu, mu_tire_peak, slip_at_peak; block 'peak'): the peak of the best "
            "identified fit whose peak the data pass, with a 95 % CI; null with peak.reason otherwise; "
            "raw_maximum is the largest single sample (secondary)",
            "a fit is identified when no fitted variable sits at a bound and every 95 % interval is finite and "
            "narrower than the bound range; its peak is reached when the data extend to 1.5x its slip",
            "fits are on mu_tire (corrected); 'uncorrected' holds the same fits on the uncorrected points",
            "ci95: Student-t 95 % intervals from the sandwich covariance; samples are serially correlated "
            "(1 kHz, filtered), so the true uncertainty is larger",
            "verdicts: a test is judged only when complete, with its efficiency known (corrected needs a Jc) and, "
            "when mu_p >= sin(beta), a retainer; otherwise 'no verdict' / 'incomplete' with the reason",
            "axles (docs/axle.md): the .../left and .../right stations of a bag, their tests paired by time; imbalance "
            "= max |F_L - F_R| / max(F_L, F_R) at equal times until the first wheel's slip cut-off, peak_ratio = "
            "weaker / stronger brake force, efficiency = (F_L + F_R) / (W_L + W_R), drag = force with the brake "
            "released (rolling resistance + binding, split by settings.rolling_resistance), ovality = 2 A / mean of "
            "the once-per-revolution fluctuation; sigma = 1 standard uncertainty (noise and Jc), not the bias of a "
            "maximum; axle.html shows each axle",
        ],
        "plots": plots,
        "points_csv": "points.csv",
    }
    report = dict(_jsonable(report))
    (out_dir / "report.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    write_html(out_dir / "report.html", report, out_dir)
    if axles:
        write_axle_html(out_dir / "axle.html", report, out_dir)
    return report


def _top_calibration(calibs: list[dict[str, Any]], tests: list[dict[str, Any]]) -> dict[str, Any]:
    """The calibration the tests used, as identified (a lent Jc shows its identifying bag's record).

    Preference: the first test's valid calibration; else the first valid calibration of any bag.
    ``used_by_tests`` lists the tests corrected with the same Jc from the same source bag.
    """
    def key(c: dict[str, Any]) -> tuple[Any, Any]:
        return (c.get("inertia_jc"), c.get("source_bag"))

    first = next((t["calibration"] for t in tests if t["calibration"].get("valid")), None)
    if first is None:
        valid = [c for c in calibs if c.get("valid")]
        return dict(valid[0]) if valid else calibration_dict(None, "")
    top: dict[str, Any] | None = None
    if first.get("source_kind") == CAL_BATCH:
        top = next((dict(c) for c in calibs if c.get("source_kind") in (CAL_SPINUP, CAL_TOPIC)
                    and key(c) == key(first)), None)
        if top is not None:
            top["lent_to_batch"] = True
    if top is None:
        top = dict(next((c for c in calibs if key(c) == key(first) and c.get("source_kind") == first.get("source_kind")),
                        first))
    top["used_by_tests"] = [t["key"] for t in tests if t["calibration"].get("valid") and key(t["calibration"]) == key(first)]
    return top


def _write_tir(out_dir: Path, ident: str, p: Any, tests: list[str], extras: Any = None) -> str:
    from rbt_common.tir import write_tir

    path = write_tir(out_dir / f"{_safe(ident)}_magic_formula.tir", p, title=f"rbt fit {ident}",
                     source=f"tests {', '.join(tests)}", extras=extras)
    return path.name


def _fmt(v: Any, nd: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}g}" if abs(v) >= 1e4 or (v != 0 and abs(v) < 1e-3) else f"{v:.{nd}f}"
    return html.escape(str(v))


def _img(out_dir: Path, name: str) -> str:
    p = out_dir / name
    if not p.is_file():
        return ""
    data = base64.b64encode(p.read_bytes()).decode("ascii")
    return f'<figure><img alt="{html.escape(name)}" src="data:image/png;base64,{data}"/><figcaption>{html.escape(name)}</figcaption></figure>'


def _fits_table(block: dict[str, Any], truth: dict[str, Any] | None, key: str) -> str:
    rows = ["<tr><th>model</th><th>rms</th><th>AIC</th><th>BIC</th><th>peak mu_tire</th><th>slip at peak [%]</th>"
            + ("<th>rms vs true curve</th><th>peak err</th><th>slip-at-peak err</th>" if truth else "")
            + "<th>parameters (95 % CI)</th></tr>"]
    for m, f in block.get("fits", {}).items():
        tr = (truth or {}).get(key, {}).get(m, {}) if truth else {}
        star = (" (best)" if m == block.get("best_fit") else "") + ("" if f.get("identified") else " (not identified)")
        ci = ", ".join(f"{k} {_fmt(v)} [{_fmt(f['ci95'][k][0])}, {_fmt(f['ci95'][k][1])}]"
                       for k, v in f["fitted_variables"].items())
        rows.append(f"<tr><td>{m}{star}</td><td>{_fmt(f['rms'])}</td><td>{_fmt(f['aic'], 6)}</td>"
                    f"<td>{_fmt(f['bic'], 6)}</td><td>{_fmt(f['peak_mu_tire'])}</td><td>{_slip_pct(f['slip_at_peak'])}</td>"
                    + (f"<td>{_fmt(tr.get('rms_vs_true_curve'))}</td><td>{_fmt(100 * tr['peak_rel_error'], 3)} %</td>"
                       f"<td>{_fmt(100 * tr['slip_at_peak_rel_error'], 3)} %</td>" if tr else ("<td></td>" * 3 if truth else ""))
                    + f"<td>{ci}</td></tr>")
    return "<table>" + "".join(rows) + "</table>"


def _slip_pct(slip: Any) -> str:
    """A slip [-] of the report shown in percent on the page (report.json keeps fractions)."""
    return _fmt(100.0 * slip, 3) if isinstance(slip, int | float) and not isinstance(slip, bool) else _fmt(slip)


def _peak_cell(pk: dict[str, Any] | None) -> str:
    if not pk or pk.get("mu_tire") is None:
        return f"- ({html.escape(str((pk or {}).get('reason', 'no fit'))[:160])})"
    ci = pk.get("mu_tire_ci95") or [None, None]
    sci = pk.get("slip_ci95") or [None, None]
    return (f"{_fmt(pk['mu_tire'])} [{_fmt(ci[0])}, {_fmt(ci[1])}] at slip {_slip_pct(pk['slip'])} "
            f"[{_slip_pct(sci[0])}, {_slip_pct(sci[1])}] % ({html.escape(str(pk.get('model')))})")


def write_html(path: Path, report: dict[str, Any], out_dir: Path) -> None:
    """Self-contained HTML (PNG embedded as data URIs)."""
    c = report["calibration"]
    v = report["verdicts"]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>rbt test report</title><style>",
        "body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}table{border-collapse:collapse;"
        "margin:.5em 0}td,th{border:1px solid #bbb;padding:2px 6px;font-size:13px}img{max-width:100%}"
        ".fail{color:#b00}.pass{color:#070}figure{margin:.5em 0}</style></head><body>",
        "<h1>Roller brake tester report</h1>",
        f"<p>Bags: {len(report['bags'])}; tests: {len(report['tests'])} ({v['judged_tests']} judged); skipped bags: "
        f"{len(report['errors'])}. Verdict ({html.escape(v['rule_set'])}): <b>{html.escape(v['overall'])}</b> "
        f"&mdash; {html.escape(v['overall_reason'])}</p>",
        "<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in report["notes"]) + "</ul>",
        "<h2>Inputs</h2><ul>" + "".join(
            f"<li>{html.escape(src['bag'])}: cell from {html.escape(src['cell'])}; {html.escape(src['true_curve'])}"
            + "".join(f"; {html.escape(n)}" for n in src["cell_notes"]) + "</li>" for src in report["sources"]) + "</ul>",
        "<h2>Calibration</h2>",
        f"<p>Jc = {_fmt(c.get('inertia_jc'), 5)} &plusmn; {_fmt(c.get('inertia_jc_stddev'), 3)} kg m&sup2; (1 sigma), "
        f"{c.get('sample_count')} samples, method {html.escape(str(c.get('method')))}, "
        f"source: {html.escape(str(c.get('source')))}, bag {html.escape(str(c.get('source_bag')))}; "
        f"used by tests: {html.escape(', '.join(c.get('used_by_tests') or []) or '-')}</p>",
    ]
    if report.get("axles"):
        parts.append("<h2>Axles</h2><p>Left and right stations paired by time; definitions in docs/axle.md; "
                     "each axle's forces, imbalance over time and verdict table: <a href='axle.html'>axle.html</a>."
                     "</p>" + _axle_summary_table(report["axles"]))
    if report["errors"]:
        parts.append("<h2 class='fail'>Skipped bags</h2><ul>" + "".join(
            f"<li>{html.escape(e['bag'])}: {html.escape(e['error'])}</li>" for e in report["errors"]) + "</ul>")
    for t in report["tests"]:
        tr = t.get("truth")
        tv = t.get("verdict") or {}
        raw = t.get("raw_maximum") or {}
        co = t.get("climb_out") or {}
        parts += [f"<h2>Test {html.escape(t['key'])}</h2>",
                  f"<p>id {html.escape(t['id'])}, vehicle {html.escape(str(t.get('vehicle_id') or 'unknown'))}, "
                  f"tire {html.escape(str(t.get('tire_id') or 'unknown'))}, bag {html.escape(t['bag'])}, "
                  f"station {html.escape(t['station'])}; window "
                  f"{_fmt(t['window']['start_s'], 3)}-{_fmt(t['window']['stop_s'], 3)} s ({html.escape(t['window']['source'])}, "
                  f"{html.escape(t['window']['end_reason'])}); <b>{html.escape(t['status'])}</b>: "
                  f"{html.escape(t['status_reason'])}; W = {_fmt(t['wheel_load_n'], 1)} N, N = {_fmt(t['normal_force_n'], 1)} N</p>",
                  "<table><tr><th>peak Fx/W uncorrected</th><th>peak Fx/W corrected</th><th>peak Fx/N [95 % CI] at slip [CI]</th>"
                  "<th>sliding Fx/N</th><th>raw max Fx/N (single sample) at slip [%]</th><th>efficiency verdict</th></tr>"
                  f"<tr><td>{_fmt(t['peak_mu'])}</td><td>{_fmt(t['peak_mu_corrected'])}</td><td>{_peak_cell(t.get('peak'))}</td>"
                  f"<td>{_fmt(t['mu_tire_sliding'])}</td><td>{_fmt(raw.get('mu_tire'))} at {_slip_pct(raw.get('slip_at_max'))}</td>"
                  f"<td>{html.escape(str(tv.get('severity')))}: {_fmt(tv.get('value'))} "
                  f"{html.escape(str(tv.get('value_source') or ''))} {html.escape(str(tv.get('reason') or ''))}</td></tr></table>",
                  f"<p>Climb-out (Eq. 23-24): mu_p {_fmt(co.get('mu_p'))} vs sin(beta) {_fmt(co.get('sin_beta'))}: "
                  f"retainer required {html.escape(str(co.get('retainer_required')))}. {html.escape(str(co.get('note', '')))}</p>",
                  f"<p>.tir: {html.escape(str((t.get('tir') or {}).get('file') or (t.get('tir') or {}).get('reason', '-')))}</p>",
                  "<h3>Fits on corrected points</h3>", _fits_table(t, tr, "fits"),
                  "<h3>Same fits on uncorrected points</h3>", _fits_table(t["uncorrected"], tr, "fits_uncorrected")]
        if tr:
            parts.append(f"<p>Truth (sim/truth): mu RMS error uncorrected {_fmt(tr['mu']['rms'])}, corrected "
                         f"{_fmt(tr['mu_corrected']['rms'])}; {html.escape(tr['true_curve_source'])}"
                         f"{'; ' + html.escape(tr['true_curve_note']) if tr.get('true_curve_note') else ''}</p>")
        for name in report["plots"].get(t["key"], []):
            parts.append(_img(out_dir, name))
    for cmb in report["combined"]:
        parts += [f"<h2>Combined fit {html.escape(cmb['id'])}: {html.escape(', '.join(cmb['tests']))}</h2>",
                  f"<p>basis: {html.escape(cmb['basis'])}; peak {_peak_cell(cmb.get('peak'))}; .tir: "
                  f"{html.escape(str((cmb.get('tir') or {}).get('file') or (cmb.get('tir') or {}).get('reason', '-')))}</p>",
                  "<h3>Corrected</h3>", _fits_table(cmb, cmb.get("truth"), "fits"),
                  "<h3>Uncorrected</h3>", _fits_table(cmb["uncorrected"], cmb.get("truth"), "fits_uncorrected")]
        for name in report["plots"].get(cmb["id"], []):
            parts.append(_img(out_dir, name))
    nc = report["grouping"]["not_combined"]
    if nc:
        parts.append("<h2>Tests not combined</h2><ul>" + "".join(
            f"<li>{html.escape(x['test'])}: {html.escape(x['reason'])}</li>" for x in nc) + "</ul>")
    shown = {n for t in report["tests"] for n in report["plots"].get(t["key"], [])}
    axle_ids = {a["id"] for a in report.get("axles") or []}
    for key, names in report["plots"].items():
        for name in names:
            if name not in shown and not key.startswith("combined-") and key not in axle_ids:
                parts.append(_img(out_dir, name))
    parts.append("</body></html>")
    path.write_text("\n".join(parts), encoding="utf-8")


def _pct(v: Any, sigma: Any = None, nd: int = 2) -> str:
    if v is None:
        return "-"
    txt = f"{100.0 * float(v):.{nd}f} %"
    return txt + (f" &plusmn; {100.0 * float(sigma):.{nd}f}" if sigma is not None else "")


def _pp(v: Any, nd: int = 2) -> str:
    """A difference of two fractions in percentage points."""
    return "-" if v is None else f"{100.0 * float(v):+.{nd}f} pp"


def _n(v: Any, sigma: Any = None, nd: int = 1) -> str:
    if v is None:
        return "-"
    return f"{float(v):.{nd}f}" + (f" &plusmn; {float(sigma):.{nd}f}" if sigma is not None else "") + " N"


def _axle_summary_table(axles: list[dict[str, Any]]) -> str:
    rows = ["<table><tr><th>axle</th><th>imbalance at equal times (corrected)</th><th>uncorrected</th>"
            "<th>weaker/stronger</th><th>efficiency (F_L+F_R)/(W_L+W_R)</th><th>verdict</th></tr>"]
    for a in axles:
        v = a.get("verdict") or {}
        rows.append(f"<tr><td>{html.escape(a['id'])}</td><td>{_pct(a['imbalance'].get('value'), a['imbalance'].get('sigma'))}"
                    f"</td><td>{_pct(a['uncorrected']['imbalance'].get('value'))}</td>"
                    f"<td>{_pct(a['peak_ratio'].get('value'), a['peak_ratio'].get('sigma'))}</td>"
                    f"<td>{_pct(a['efficiency'].get('value'), a['efficiency'].get('sigma'))}</td>"
                    f"<td>{html.escape(str(v.get('severity', '-')))}</td></tr>")
    return "".join(rows) + "</table>"


def write_axle_html(path: Path, report: dict[str, Any], out_dir: Path) -> None:
    """The axle page: per axle the wheels' forces over the pedal ramp, the imbalance over time, the
    measures with their uncertainties (and against sim/truth when the bags hold it), the verdict table."""
    v = report["verdicts"]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>rbt axle report</title><style>",
        "body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}table{border-collapse:collapse;"
        "margin:.5em 0}td,th{border:1px solid #bbb;padding:2px 6px;font-size:13px}img{max-width:100%}"
        ".fail{color:#b00}.pass{color:#070}figure{margin:.5em 0}</style></head><body>",
        "<h1>Axle report</h1>",
        f"<p>Rule set {html.escape(v['rule_set'])}; overall verdict <b>{html.escape(v['overall'])}</b> &mdash; "
        f"{html.escape(v['overall_reason'])}. <a href='report.html'>Per-wheel report</a>. Values &plusmn; 1 sigma "
        "(load-cell noise and the Jc uncertainty; a maximum's selection bias is not included).</p>",
    ]
    for a in report["axles"]:
        st = a["settings"]
        parts += [f"<h2 id='{html.escape(a['id'])}'>{html.escape(a['id'])}</h2>",
                  f"<p>left {html.escape(a['stations']['left'])} test {html.escape(a['tests']['left'])}; right "
                  f"{html.escape(a['stations']['right'])} test {html.escape(a['tests']['right'])}; smoothing "
                  f"{st['smoothing_s']:g} s, imbalance floor {st['imbalance_floor_n']:.0f} N, slip cut-off "
                  f"{st['cutoff_slip']:g}, rolling resistance: {html.escape(str(st['rolling_resistance']))}, wheel "
                  f"radius {html.escape(str(st['wheel_radius_m']))} m</p>"]
        tr = a.get("truth")
        err = (tr or {}).get("errors", {})
        head = "<tr><th>axle measure</th><th>corrected</th><th>uncorrected (today's testers)</th>" + (
            "<th>truth</th><th>error corrected</th><th>error uncorrected</th>" if tr else "") + "</tr>"
        body = []
        for key, label in (("imbalance", "imbalance at equal times (max over the ramp)"),
                           ("peak_ratio", "weaker / stronger wheel brake force"),
                           ("efficiency", "efficiency (F_L + F_R) / (W_L + W_R)")):
            c, u = a[key], a["uncorrected"][key]
            row = f"<tr><td>{label}</td><td>{_pct(c.get('value'), c.get('sigma'))}</td><td>{_pct(u.get('value'))}</td>"
            if tr:
                row += (f"<td>{_pct(tr[key].get('value'))}</td><td>{_pp(err['corrected'][key])}</td>"
                        f"<td>{_pp(err['uncorrected'][key])}</td>")
            body.append(row + "</tr>")
        parts.append("<table>" + head + "".join(body) + "</table>")
        whead = ("<tr><th>wheel</th><th>W</th><th>brake force corrected</th><th>uncorrected</th><th>drag, brake "
                 "released</th><th>rolling resistance</th><th>binding</th><th>ovality 2A/mean</th><th>peak-to-peak"
                 "</th><th>disc ovality A/(mean - drag)</th></tr>")
        wrows = []
        for side in ("left", "right"):
            w = a["wheels"][side]
            ov = w.get("ovality") or {}
            wrows.append(f"<tr><td>{side}</td><td>{_n(w['wheel_load_n'], None, 0)}</td>"
                         f"<td>{_n(w['brake_force_n'], w['brake_force_sigma_n'])}</td>"
                         f"<td>{_n(w['brake_force_uncorrected_n'])}</td><td>{_n(w['drag_n'], w['drag_sigma_n'], 2)}</td>"
                         f"<td>{_n(w.get('rolling_resistance_n'), None, 2)}</td>"
                         f"<td>{_n(w.get('binding_n'), w.get('binding_sigma_n'), 2)}</td>"
                         f"<td>{_pct(ov.get('value'), ov.get('sigma'))}</td>"
                         f"<td>{_n(ov.get('peak_to_peak_n'), ov.get('peak_to_peak_sigma_n'))}</td>"
                         f"<td>{_pct(ov.get('disc_ovality'), ov.get('disc_ovality_sigma'))}"
                         f"{'' if ov.get('value') is not None else ' ' + html.escape(str(ov.get('reason', '')))}</td></tr>")
        parts.append("<table>" + whead + "".join(wrows) + "</table>")
        if tr:
            tw = tr["wheels"]
            parts.append("<p>Truth (sim/truth and the simulated brakes): " + "; ".join(
                f"{side}: drag {_n(tw[side].get('drag_n'), None, 2)} (error {_n(tw[side].get('drag_error_n'), None, 2)}), "
                f"binding {_n(tw[side].get('binding_force_n'), None, 2)} (error {_n(tw[side].get('binding_error_n'), None, 2)}), "
                f"disc ovality {_pct(tw[side].get('disc_ovality'))}, ovality amplitude relative error corrected "
                f"{_pct(tw[side].get('ovality_amplitude_rel_error'))} / uncorrected "
                f"{_pct(tw[side].get('ovality_amplitude_rel_error_uncorrected'))}" for side in ("left", "right")) + "</p>")
        av = a.get("verdict") or {}
        vrows = ["<tr><th>measure</th><th>side</th><th>rule</th><th>value</th><th>severity</th><th>note</th></tr>"]
        for r in av.get("rows", []):
            note = r.get("reason") or ("; ".join(r.get("reasons") or []))
            if r.get("near_limit"):
                note = (note + "; " if note else "") + "within 2 sigma of the limit"
            val = _pct(r.get("value"), r.get("sigma"))
            vrows.append(f"<tr><td>{html.escape(r['measure'])}</td><td>{html.escape(str(r.get('side', 'axle')))}</td>"
                         f"<td>{html.escape(r['rule'])}</td><td>{val}</td>"
                         f"<td class='{'pass' if r['severity'] == 'pass' else 'fail'}'>{html.escape(r['severity'])}</td>"
                         f"<td>{html.escape(note or '')}</td></tr>")
        parts += [f"<h3>Verdict ({html.escape(str(av.get('quantity')))} values, {html.escape(str(av.get('brake')))} brake): "
                  f"{html.escape(str(av.get('severity')))}</h3>", "<table>" + "".join(vrows) + "</table>"]
        for name in report["plots"].get(a["id"], []):
            parts.append(_img(out_dir, name))
    parts.append("</body></html>")
    path.write_text("\n".join(parts), encoding="utf-8")
