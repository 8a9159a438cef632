"""Prints the headline numbers of a ``fit`` report (used by scripts/demo.sh).

python scripts/report_headline.py DIR/report.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def _fmt(value: Any, spec: str = ".4f") -> str:
    return "n/a" if value is None else format(value, spec)


def main(argv: list[str]) -> int:
    path = Path(argv[1])
    report = json.loads(path.read_text())
    cal = report.get("calibration") or {}
    print(f"   report: {path.parent / 'report.html'}")
    print(
        f"   Jc = {_fmt(cal.get('inertia_jc'))} kg m^2 +- {_fmt(cal.get('inertia_jc_stddev'))} (1 sigma, "
        f"{cal.get('method')}); true Jc of the simulated tester 3.825"
    )
    for test in report.get("tests", []):
        print(
            f"   test {test['id']}: peak braking efficiency Fx/W uncorrected {_fmt(test.get('peak_mu'), '.3f')} vs "
            f"corrected {_fmt(test.get('peak_mu_corrected'), '.3f')}; "
            f"tire mu peak {_fmt(test.get('mu_tire_peak'), '.3f')} "
            f"at slip {_fmt(test.get('slip_at_peak'), '.3f')}, sliding {_fmt(test.get('mu_tire_sliding'), '.3f')}"
        )
    for combined in report.get("combined", []) or []:
        best = combined.get("best_fit")
        fit = (combined.get("fits") or {}).get(best) or {}
        params = {k: round(v, 4) for k, v in (fit.get("params") or {}).items() if isinstance(v, float)}
        print(f"   fitted tire model over {', '.join(combined.get('tests', []))}: {best} (lowest AIC) {params}")
        truth = ((combined.get("truth") or {}).get("fits") or {}).get(best)
        if truth:
            print(
                f"   vs the true curve: RMS {truth['rms_vs_true_curve']:.4f}, peak {truth['peak_mu_tire']:.4f} "
                f"(true {truth['true_peak_mu_tire']:.3f}), slip at peak {truth['slip_at_peak']:.4f} "
                f"(true {truth['true_slip_at_peak']:.4f})"
            )
        unc = ((combined.get("truth") or {}).get("fits_uncorrected") or {}).get(best)
        if unc:
            print(
                f"   the same fit on uncorrected data: RMS {unc['rms_vs_true_curve']:.4f}, "
                f"peak {unc['peak_mu_tire']:.4f}"
            )
    verdicts = report.get("verdicts") or {}
    if verdicts:
        print(f"   verdict ({verdicts.get('rule_set')}): {verdicts.get('overall')}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
