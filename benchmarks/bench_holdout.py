"""Hold-out accuracy suite (the headline figures): simulate -> calibrate from the spin-up ->
estimate, with nothing of the plant model passed to the estimator.

Grid: {paper motor law, Kloss induction motor} x {the paper's tester, lane B (other rollers, lever
arm, gear ratio, beta, wheel load)} x {fine: 4096 counts/rev + 5 N, coarse: 1024 counts/rev + 10 N}
x load-cell drift {+20 N, -20 N} between calibration and tests, 20 us encoder jitter, seeds 0..5
(src/rbt_estimator/test/holdout.py describes the runs). Per group the worst case over seeds,
drifts and the lock/slip tests: Jc error (and in sigmas), corrected mu against the simulator's
truth on the unflagged braking samples (causal = the live node, offline = zero phase), the
flagged (TRANSIENT) fraction, the same on all samples, and the uncorrected mu for scale.
Targets (fine / coarse): offline RMS <= 0.003 / 0.004, max <= 0.02 / 0.03; causal RMS
<= 0.005 / 0.008, max <= 0.03 / 0.05; Jc within 0.3 % and 3 sigma; flags <= 2 %.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/rbt_common", "src/rbt_bag", "src/rbt_sim_plant", "src/rbt_estimator", "src/rbt_estimator/test"):
    if str(ROOT / sub) not in sys.path:
        sys.path.insert(0, str(ROOT / sub))

SEEDS = range(6)
BIASES = (20.0, -20.0)
TARGETS = {"fine": {"offline": (0.003, 0.02), "causal": (0.005, 0.03)},
           "coarse": {"offline": (0.004, 0.03), "causal": (0.008, 0.05)}}


def run() -> list[dict[str, object]]:
    import holdout as h

    rows: list[dict[str, object]] = []
    for motor in ("paper", "kloss"):
        for tester in ("paper", "lane_b"):
            for sensors in ("fine", "coarse"):
                results = [h.run_case(h.Case(motor, tester, sensors, bias, 20e-6, seed))
                           for seed in SEEDS for bias in BIASES]
                group = f"{motor} motor / {tester} tester / {sensors}"
                jc_err = max(abs(r.jc / r.jc_true - 1.0) for r in results)
                jc_sig = max(abs(r.jc - r.jc_true) / r.jc_sigma for r in results)
                sig_med = sorted(r.jc_sigma / r.jc_true for r in results)[len(results) // 2]
                rows.append({"name": f"{group}: Jc |error| max", "value": f"{100 * jc_err:.3f}", "unit": "%",
                             "note": f"max {jc_sig:.1f} sigma over {len(results)} runs, median sigma "
                                     f"{100 * sig_med:.3f} % (target 0.3 %, 3 sigma)"})
                jd = [r.jd / r.jd_true - 1.0 for r in results]
                rows.append({"name": f"{group}: drive inertia J_d error", "value": f"{100 * min(jd):+.1f} .. "
                             f"{100 * max(jd):+.1f}", "unit": "%", "note": "from a slip test's braking data"})
                for mode in ("causal", "offline"):
                    scores = [s for r in results for s in getattr(r, mode).values()]
                    rms_t, max_t = TARGETS[sensors][mode]
                    rows.append({
                        "name": f"{group}: {mode} mu_corrected RMS / max (unflagged)",
                        "value": f"{max(s.rms_unflagged for s in scores):.4f} / "
                                 f"{max(s.max_unflagged for s in scores):.3f}",
                        "unit": "-",
                        "note": (f"target {rms_t} / {max_t}; flagged <= "
                                 f"{100 * max(s.flagged_fraction for s in scores):.1f} %; all samples "
                                 f"{max(s.rms for s in scores):.4f} / {max(s.max for s in scores):.3f}; "
                                 f"uncorrected {max(s.rms_uncorrected for s in scores):.4f} / "
                                 f"{max(s.max_uncorrected for s in scores):.3f}")})
    return rows
