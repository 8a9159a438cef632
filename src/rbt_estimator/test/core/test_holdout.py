"""The hold-out suite's main cases (test/holdout.py): simulate -> calibrate on the spin-up -> J_d on a
slip test -> estimate a lock and a slip test whose load cell drifted by +-20 N, with nothing of
the plant model passed to the estimator (the cell configuration only). One seed per group of the
grid (motor law x tester x sensors); benchmarks/bench_holdout.py runs the whole grid.

Targets on the unflagged braking samples (the acceptance targets of the hold-out suite):
fine (4096 counts/rev, 5 N): offline RMS <= 0.003, max <= 0.02; causal <= 0.005 / 0.03;
coarse (1024 counts/rev, 10 N): offline <= 0.004 / 0.03; causal <= 0.008 / 0.05; flagged
(TRANSIENT) <= 2 % of the braking samples; Jc within 3 of its sigmas.
"""

from __future__ import annotations

import holdout as h
import pytest
import sim_util

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="rbt_sim_plant simulator not available")

TARGETS = {"fine": {"offline": (0.003, 0.02), "causal": (0.005, 0.03)},
           "coarse": {"offline": (0.004, 0.03), "causal": (0.008, 0.05)}}
MAX_FLAGGED = 0.02
#: the load-cell noise floor of mu_corrected (RMS): what the estimator reaches where there is
#: nothing to correct, the fine paper-tester Kloss case of the grid (offline 0.0019, causal 0.0030 on
#: its braking phase; 0.0018 / 0.0025 on the steady speed before the brake). Raw, the 5 N of the
#: load cell are L*sigma/(r_r*W) = 0.0045 in mu; the filter and smoother take it to this level.
NOISE_FLOOR = {"offline": 0.0019, "causal": 0.0031}
#: relative error of the drive inertia on a paper-law motor: the grid (48 runs) measures -4.2 .. +1.3 %
JD_TOLERANCE = 0.05

CASES = [
    h.Case("paper", "paper", "fine", 20.0, 20e-6, 0),
    h.Case("paper", "paper", "coarse", -20.0, 20e-6, 0),
    h.Case("paper", "lane_b", "fine", -20.0, 20e-6, 0),
    h.Case("paper", "lane_b", "coarse", 20.0, 20e-6, 0),
    h.Case("kloss", "paper", "fine", -20.0, 20e-6, 0),
    h.Case("kloss", "paper", "coarse", 20.0, 20e-6, 0),
    h.Case("kloss", "lane_b", "fine", 20.0, 20e-6, 0),
    h.Case("kloss", "lane_b", "coarse", -20.0, 20e-6, 0),
]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: c.name)
def result(request: pytest.FixtureRequest) -> h.Result:
    return h.run_case(request.param)


@pytest.mark.parametrize("mode", ["offline", "causal"])
def test_unflagged_mu_meets_the_targets(result: h.Result, mode: str) -> None:
    rms_t, max_t = TARGETS[result.case.sensors][mode]
    for kind, s in getattr(result, mode).items():
        assert s.samples > 1000, (kind, s)  # the braking phase: 2 s at 1 kHz
        assert s.rms_unflagged <= rms_t and s.max_unflagged <= max_t, (kind, s)
        assert s.flagged_fraction <= MAX_FLAGGED, (kind, s)


@pytest.mark.parametrize("mode", ["offline", "causal"])
def test_correction_never_costs_more_than_the_noise_floor(result: h.Result, mode: str) -> None:
    """Where the inertia term is large (the paper's motor law) the correction removes most of the
    error; where it is small (a stiff Kloss induction motor: the rollers barely slow) the corrected
    mu is not worse than the uncorrected one by more than the load-cell noise floor."""
    for kind, s in getattr(result, mode).items():
        assert s.rms_unflagged <= s.rms_uncorrected + NOISE_FLOOR[mode], (kind, s)
        if result.case.motor == "paper":
            assert s.rms_unflagged < 0.5 * s.rms_uncorrected, (kind, s)


def test_jc_and_drive_inertia(result: h.Result) -> None:
    assert abs(result.jc - result.jc_true) <= 3 * result.jc_sigma, (result.jc, result.jc_sigma, result.jc_true)
    if result.case.motor == "paper":
        # the paper-law motor loads the rollers through its inertia: J_d identified from the slip test
        assert abs(result.jd - result.jd_true) <= JD_TOLERANCE * result.jd_true, (result.jd, result.jd_true)
