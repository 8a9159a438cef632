"""``fit BAG... --out DIR``: brake tests of recorded bags -> mu-slip points, tire fits, verdicts, report.

    fit BAG [BAG ...] --out DIR [--force] [--cell FILE] [--use-bag-estimate] [--causal]
        [--calibration FILE] [--jc KG_M2] [--rules FILE] [--retainer] [--tire-radius M]
        [--tire-vertical-stiffness N_M] [--workers N] [--models M ...] [--no-plots]
        [--wheel-radius M] [--rolling-resistance lower-wheel|coefficient|none] [--rolling-resistance-coeff F]
        [--cutoff-slip F]

Writes DIR/report.json (docs/interfaces.md keys), DIR/points.csv, PNG plots, DIR/report.html
(self-contained) and a complete PAC2002 ``.tir`` file per identified Magic Formula fit. The
estimator core runs offline on the sensor topics (zero-phase by default, ``--causal`` for the live
node's outputs) unless ``--use-bag-estimate`` takes the bag's own ``estimate`` topic; the bag's
``motor/command`` messages are the filter's motor events, as in ``estimate``. Tests come from
``cell/state``, else by brake-onset detection.

The tester geometry and the wheel load come only from the cell configuration: ``--cell FILE`` (a
parameter file with a ``cell:`` section), else the one the bag records (metadata ``rbt.cell_yaml``
or the recorder's ``tester_configuration``); a bag with neither is refused (never the paper's
tester). A simulated bag's true tire curve comes from the plant model it records (else no truth
comparison of curves).

A bag with a ``.../left`` and a ``.../right`` station (an axle) also gets the axle measures
(fit/axle.py, docs/axle.md): its left and right tests paired by time, imbalance at equal times,
peak ratio, axle efficiency, drag with the brake released split into rolling resistance and
binding (``--rolling-resistance``), ovality per wheel revolution (needs the wheels' rolling radius:
``--wheel-radius``, else ``--tire-radius``), judged by the rule set's ``axle:`` section; report.json
key ``axles`` and the page DIR/axle.html.

DIR is written next to itself and moved into place when complete; an existing DIR is refused
unless ``--force``, which replaces it as a whole (only a previous report directory: one holding
report.json) so that no file of the previous run (a ``.tir`` of a fit no longer identified) stays.

Exit codes: 0 every bag processed and something judged, 3 some bags skipped, 1 no bag processed
or DIR exists without ``--force`` or cannot be written, 4 bags processed but no test judged (no
test, incomplete tests, no calibration ...: the verdict is "no verdict" with its reason), 2 usage
/ bad option files.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Any

#: exit code: bags processed but nothing judged
EXIT_NOTHING_JUDGED = 4


class _PassBars:
    """One tqdm bar per pass of the batch (its total is that pass's number of bags)."""

    def __init__(self) -> None:
        self._bar: Any = None

    def start(self, name: str, total: int) -> None:
        from tqdm import tqdm

        self.close()
        self._bar = tqdm(total=total, unit="bag", desc=name, file=sys.stderr)

    def update(self, n: int) -> None:
        if self._bar is not None:
            self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def build_parser() -> argparse.ArgumentParser:
    from rbt_estimator.fit.models import MODEL_NAMES

    ap = argparse.ArgumentParser(prog="fit", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("bags", nargs="+", help="bag directories or bare .mcap files")
    ap.add_argument("--out", type=Path, required=True,
                    help="report directory (created; an existing one is refused unless --force)")
    ap.add_argument("--force", action="store_true",
                    help="replace an existing report directory --out as a whole (no file of the previous run stays)")
    ap.add_argument("--cell", "--params", dest="cell", type=Path, default=None,
                    help="cell configuration (parameter YAML with a cell: section; default: the one each bag records)")
    ap.add_argument("--use-bag-estimate", action="store_true", help="use the bag's estimate topic")
    ap.add_argument("--causal", action="store_true", help="causal estimator outputs (default: zero-phase)")
    ap.add_argument("--calibration", type=Path, default=None, help="calibration record JSON (Jc) for every bag")
    ap.add_argument("--jc", type=float, default=None,
                    help="Jc in kg m^2 for bags without a calibration (plausible: 1e-3 .. 1e3)")
    ap.add_argument("--rules", type=Path, default=None, help="verdict rule set YAML (default: EU 2014/45 M1)")
    ap.add_argument("--retainer", action="store_true",
                    help="a retainer held the non-tested wheel: judge tires with mu_p >= sin(beta) (Eq. 23-24)")
    ap.add_argument("--tire-radius", type=float, default=None, help="tested tire's unloaded radius [m] for the .tir")
    ap.add_argument("--tire-vertical-stiffness", type=float, default=None,
                    help="tested tire's vertical stiffness [N/m] for the .tir")
    ap.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 4), help="processes (default: cores)")
    ap.add_argument("--models", nargs="+", default=list(MODEL_NAMES), choices=list(MODEL_NAMES))
    ap.add_argument("--no-plots", action="store_true", help="skip PNGs (faster)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ax = ap.add_argument_group("axle measures (bags with .../left and .../right stations; docs/axle.md)")
    ax.add_argument("--wheel-radius", type=float, default=None, metavar="M",
                    help="rolling radius r_w of the tested wheels [m]: the wheel revolution for the ovality "
                         "(wheel angle = idler angle r_id / r_w; default: --tire-radius, else no ovality)")
    ax.add_argument("--rolling-resistance", choices=["lower-wheel", "coefficient", "none"], default="lower-wheel",
                    help="how the drag with the brake released splits into rolling resistance and binding: the "
                         "wheel with the lower drag/W has no binding (default), a given coefficient, or not at all")
    ax.add_argument("--rolling-resistance-coeff", type=float, default=None, metavar="F",
                    help="rolling-resistance coefficient f_r for --rolling-resistance coefficient")
    ax.add_argument("--cutoff-slip", type=float, default=None, metavar="F",
                    help="a wheel's axle evaluation ends at this slip (lock-up / the tester's cut-off; default 0.3)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from rbt_common.errors import OutputError
    from rbt_common.outputs import check_output, staged_output

    from rbt_estimator.core.errors import EstimatorError
    from rbt_estimator.core.store import load_calibration
    from rbt_estimator.core.types import JC_PLAUSIBLE_KG_M2
    from rbt_estimator.fit.axle import AxleConfig
    from rbt_estimator.fit.pipeline import FitOptions
    from rbt_estimator.fit.report import build_report, run_batch_bags
    from rbt_estimator.fit.sources import cell_source_from_file
    from rbt_estimator.fit.verdict import DEFAULT_RULES, load_rules

    try:
        cell = cell_source_from_file(args.cell) if args.cell is not None else None
        rules = load_rules(args.rules) if args.rules else DEFAULT_RULES
        if args.calibration is not None:
            if not args.calibration.is_file():
                raise EstimatorError(f"calibration file {args.calibration} not found")
            load_calibration(args.calibration)  # refused here, once, rather than bag by bag
        for name, v in (("--tire-radius", args.tire_radius),
                        ("--tire-vertical-stiffness", args.tire_vertical_stiffness), ("--jc", args.jc)):
            if v is not None and not (math.isfinite(v) and v > 0.0):
                raise EstimatorError(f"{name} = {v!r}: must be a finite number > 0")
        lo, hi = JC_PLAUSIBLE_KG_M2
        if args.jc is not None and not lo <= args.jc <= hi:
            raise EstimatorError(f"--jc = {args.jc!r}: implausible Jc, allowed [{lo:g}, {hi:g}] kg m^2")
    except EstimatorError as exc:
        print(f"fit: {exc}", file=sys.stderr)
        return 2
    try:
        check_output(args.out, force=args.force, kind="report", inputs=args.bags)
    except OutputError as exc:
        print(f"fit: {exc}", file=sys.stderr)
        return 1
    try:
        axle_kw: dict[str, Any] = {"rolling_resistance": args.rolling_resistance.replace("-", "_"),
                                   "rolling_resistance_coeff": args.rolling_resistance_coeff,
                                   "wheel_radius_m": args.wheel_radius if args.wheel_radius is not None
                                   else args.tire_radius}
        if args.cutoff_slip is not None:
            axle_kw["cutoff_slip"] = args.cutoff_slip
        axle = AxleConfig(**axle_kw)
    except ValueError as exc:
        print(f"fit: {exc}", file=sys.stderr)
        return 2
    opts = FitOptions(cell=cell, use_bag_estimate=args.use_bag_estimate, causal=args.causal,
                      calibration_file=args.calibration, inertia_jc_kg_m2=args.jc,
                      calibration_from="--jc" if args.jc is not None else "", models=tuple(args.models),
                      retainer_fitted=args.retainer, tire_unloaded_radius_m=args.tire_radius,
                      tire_vertical_stiffness_n_m=args.tire_vertical_stiffness, axle=axle)
    progress = None if args.no_progress else _PassBars()
    try:  # written next to --out and moved into place when complete (rbt_common.outputs)
        with staged_output(args.out, force=args.force, kind="report", inputs=args.bags) as out_dir:
            try:
                outcomes = run_batch_bags(args.bags, opts, out_dir, workers=max(1, args.workers),
                                          progress=progress.update if progress else None,
                                          make_plots=not args.no_plots, on_pass=progress.start if progress else None)
            finally:
                if progress:
                    progress.close()
            for o in outcomes:
                if not o.ok:
                    print(f"fit: skipped {o.bag}: {o.error}", file=sys.stderr)
            report = build_report(outcomes, opts, out_dir, rules, make_plots=not args.no_plots)
    except OutputError as exc:
        print(f"fit: {exc}", file=sys.stderr)
        return 1
    ok = sum(o.ok for o in outcomes)
    v = report["verdicts"]
    print(f"fit: {ok}/{len(outcomes)} bags, {len(report['tests'])} tests ({v['judged_tests']} judged), "
          f"{len(report['combined'])} combined fits -> {args.out / 'report.json'}, {args.out / 'report.html'}; "
          f"verdict {v['overall']} ({v['overall_reason']})")
    if ok == 0:
        return 1
    if ok != len(outcomes):
        return 3
    return 0 if v["judged_tests"] > 0 else EXIT_NOTHING_JUDGED


if __name__ == "__main__":
    sys.exit(main())
