"""Issue-4 accuracy targets against the simulator's ground truth (sim/truth arrays).

The targets are the tolerances: Jc within 0.3 % of 3.825 and within 3 sigma; offline (zero-phase)
RMS(mu_corrected - mu_true) <= 0.004, max <= 0.03; causal <= 0.006 / 0.04; a coarse suite where
the corrected mu still beats the uncorrected one. Braking phase = from brake onset while the
roller turns; mu_true = friction_force / W.
"""

from __future__ import annotations

import pytest
import sim_util

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="rbt_sim_plant simulator not available")

CASES = ["paper_100", "paper_25", "paper_2p5"]
JC_TRUE = 3.825  # model-notes: J_ring + 2 J_r


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_jc_from_the_no_wheel_spinup(seed: int) -> None:
    jc, sigma, truth = sim_util.jc_of_spinup(seed)
    assert truth == pytest.approx(JC_TRUE, rel=1e-12)
    err = jc - truth
    assert abs(err) <= 0.003 * JC_TRUE, f"Jc {jc:.5f} sigma {sigma:.5f}"
    assert abs(err) <= 3.0 * sigma, f"Jc {jc:.5f} sigma {sigma:.5f}: error not covered"


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("case", CASES)
def test_mu_accuracy_offline_and_causal(case: str, seed: int) -> None:
    # every seed of the sensor noise, not one lucky draw: the causal worst case over these 18 runs is
    # 0.0057 RMS (paper_100 seed 3; the live session is checked against 0.006 in CI)
    causal, offline = sim_util.estimate_case(case, seed=seed)
    assert offline.rms_corrected <= 0.004 and offline.max_corrected <= 0.03, offline
    assert causal.rms_corrected <= 0.006 and causal.max_corrected <= 0.04, causal
    # the paper's uncorrected error (issue: ~0.035 RMS) is what the correction removes
    assert offline.rms_uncorrected > 0.02


@pytest.mark.parametrize("case", CASES)
def test_coarse_suite_still_beats_uncorrected(case: str) -> None:
    causal, offline = sim_util.estimate_case(case, coarse=True)
    for s in (causal, offline):
        assert s.rms_corrected < s.rms_uncorrected and s.max_corrected < s.max_uncorrected, s


def test_estimated_jc_feeds_the_correction() -> None:
    """End to end: Jc identified from the spin-up, then used for paper_25 (offline target)."""
    jc, _sigma, _ = sim_util.jc_of_spinup(7)
    _causal, offline = sim_util.estimate_case("paper_25", jc=jc)
    assert offline.rms_corrected <= 0.004 and offline.max_corrected <= 0.03, offline
