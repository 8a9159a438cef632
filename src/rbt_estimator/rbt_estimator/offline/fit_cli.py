"""``fit BAG... --out DIR``: brake tests of recorded bags -> mu-slip points, tire fits, verdicts, report.

    fit BAG [BAG ...] --out DIR [--params FILE] [--use-bag-estimate] [--causal]
        [--calibration FILE] [--jc KG_M2] [--rules FILE] [--workers N] [--models M ...] [--no-plots]

Writes DIR/report.json (interfaces.md keys), DIR/points.csv, PNG plots, DIR/report.html (self-contained)
and a PAC2002 ``.tir`` file per Magic Formula fit. The estimator core runs offline on the sensor
topics (zero-phase by default, ``--causal`` for the live node's outputs) unless
``--use-bag-estimate`` takes the bag's own ``estimate`` topic; the bag's ``motor/command``
messages are the filter's motor events, as in ``estimate`` (a test's ``motor_commands``).
Tests come from ``cell/state``, else by brake-onset detection.
``--params`` (default: the shipped paper_table1.yaml) gives the
tester geometry, W and N, and - when the bag holds ``sim/truth`` - the true tire curve.
A bag that cannot be processed is reported and skipped. Exit codes: 0 all bags processed,
3 some bags skipped, 1 no bag processed, 2 usage / bad option files.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any


def _default_params() -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("rbt_sim_plant")) / "config/paper_table1.yaml"
        if p.is_file():
            return p
    except Exception:
        pass
    return Path(__file__).resolve().parents[3] / "rbt_sim_plant/config/paper_table1.yaml"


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
    ap.add_argument("--out", type=Path, required=True, help="report directory (created)")
    ap.add_argument("--params", type=Path, default=None,
                    help="ROS parameter YAML of tester, vehicle and tire (default: shipped paper_table1.yaml)")
    ap.add_argument("--use-bag-estimate", action="store_true", help="use the bag's estimate topic")
    ap.add_argument("--causal", action="store_true", help="causal estimator outputs (default: zero-phase)")
    ap.add_argument("--calibration", type=Path, default=None, help="calibration record JSON (Jc) for every bag")
    ap.add_argument("--jc", type=float, default=None, help="Jc in kg m^2 for bags without a calibration")
    ap.add_argument("--rules", type=Path, default=None, help="verdict rule set YAML (default: EU 2014/45 M1)")
    ap.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 4), help="processes (default: cores)")
    ap.add_argument("--models", nargs="+", default=list(MODEL_NAMES), choices=list(MODEL_NAMES))
    ap.add_argument("--no-plots", action="store_true", help="skip PNGs (faster)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from rbt_estimator.core.errors import EstimatorError
    from rbt_estimator.fit.pipeline import FitOptions
    from rbt_estimator.fit.report import build_report, run_batch_bags
    from rbt_estimator.fit.verdict import DEFAULT_RULES, load_rules

    params = args.params or _default_params()
    try:
        if not params.is_file():
            raise EstimatorError(f"parameter file {params} not found")
        rules = load_rules(args.rules) if args.rules else DEFAULT_RULES
        if args.calibration is not None and not args.calibration.is_file():
            raise EstimatorError(f"calibration file {args.calibration} not found")
    except EstimatorError as exc:
        print(f"fit: {exc}", file=sys.stderr)
        return 2
    opts = FitOptions(params_file=params, use_bag_estimate=args.use_bag_estimate, causal=args.causal,
                      calibration_file=args.calibration, inertia_jc_kg_m2=args.jc,
                      calibration_from="--jc" if args.jc is not None else "", models=tuple(args.models))
    progress = None if args.no_progress else _PassBars()
    try:
        outcomes = run_batch_bags(args.bags, opts, args.out, workers=max(1, args.workers),
                                  progress=progress.update if progress else None, make_plots=not args.no_plots,
                                  on_pass=progress.start if progress else None)
    finally:
        if progress:
            progress.close()
    for o in outcomes:
        if not o.ok:
            print(f"fit: skipped {o.bag}: {o.error}", file=sys.stderr)
    report = build_report(outcomes, opts, args.out, rules, make_plots=not args.no_plots)
    ok = sum(o.ok for o in outcomes)
    print(f"fit: {ok}/{len(outcomes)} bags, {len(report['tests'])} tests, {len(report['combined'])} combined fits "
          f"-> {args.out / 'report.json'}, {args.out / 'report.html'}; verdict {report['verdicts']['overall']}")
    if ok == 0:
        return 1
    return 0 if ok == len(outcomes) else 3


if __name__ == "__main__":
    sys.exit(main())
