"""Load-cell tare at standstill before each motor switch-on, and the TRANSIENT flag (core/tare.py).

On the simulator: the load cell drifts by +20 N between the calibration and the test (what
temperature and creep do); the tare taken at standstill before the motor switch-on removes it.
Without the tare the drift is a bias of L*dF/(r_r*W) = 0.5*20/(0.12*4675) = 0.0178 in mu (the
filter is linear: exactly that), several times the noise floor. On synthetic data: the zero is
the mean force at standstill, the flag marks large load-cell innovations and motor events, and the
streaming path gives the batch path's bits.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import holdout as h
import numpy as np
import pytest
import sim_util
import synth_plant as sp
from blocks_util import make_blocks
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rbt_estimator.core import types as rt
from rbt_estimator.core.calibration import calibrate_run, identify_drive, with_calibration
from rbt_estimator.core.config import EstimatorConfig, config_from_cell
from rbt_estimator.core.estimator import run_batch, smooth
from rbt_estimator.core.types import STATUS_TRANSIENT

DRIFT_N = 20.0
MOTOR = [(0.2, True)]  # the hold-out runs: 0.2 s at standstill, then the motor switches on
#: the zero-phase noise floor of mu_corrected (test_holdout.py: RMS where nothing is to correct)
NOISE_FLOOR = 0.0019


def _cat(blocks: list[rt.EstimateBlock], name: str) -> np.ndarray:
    return np.concatenate([getattr(b, name) for b in blocks])


# ----------------------------------------------------------------------------- on the simulator
@pytest.fixture(scope="module")
def drift_runs() -> dict[str, Any]:
    """Calibration (no drift) and J_d from a slip test on the paper cell, then the same lock test
    (same seed, same noise) with and without the drift, with and without the motor commands."""
    from rbt_sim_plant.core.simulator import simulate

    case = h.Case("paper", "paper", "fine", DRIFT_N, 20e-6, 0)
    p0, p_drift = h.plant(case, 0.0), h.plant(case, DRIFT_N)
    cfg = config_from_cell(p0.cell)
    spin = simulate(p0, h.scenario("calibration", p0), 1000)
    rec = calibrate_run(run_batch(cfg, h.blocks_of(spin, MOTOR)), cfg, 0, "calibration")
    rec = identify_drive(rec, cfg, h.blocks_of(simulate(p0, h.scenario("slip", p0), 2000), MOTOR), "slip")
    filt = with_calibration(cfg, rec)
    out: dict[str, Any] = {"cfg": filt, "cell": p0.cell}
    for name, p in (("zero", p0), ("drift", p_drift)):
        r = simulate(p, h.scenario("lock", p), 3000)
        out[name + "_run"] = r
        for events, tag in ((MOTOR, ""), ([], "_no_commands")):
            causal = run_batch(filt, h.blocks_of(r, events), rec.inertia_jc_kg_m2)
            out[name + tag] = (causal, smooth(filt, causal))
    return out


def test_tare_is_the_standstill_mean_force(drift_runs: dict[str, Any]) -> None:
    """The zero of every block from the switch-on (sample 200) on: the drift plus the mean noise of
    the ~200 standstill samples, i.e. 20 N within 4 sigma/sqrt(199) = 1.4 N; the two runs have the same
    noise, so their zeros differ by exactly the drift. Before the switch-on no zero was taken (0)."""
    k_on = round(MOTOR[0][0] * drift_runs["cell"].sample_rate_hz)
    for name, drift in (("zero", 0.0), ("drift", DRIFT_N)):
        causal, _ = drift_runs[name]
        zeros = {b.load_cell_zero_n for b in causal if b.first_index >= k_on}
        assert len(zeros) == 1, zeros
        assert abs(zeros.pop() - drift) <= 4 * 5.0 / math.sqrt(199)
        assert all(b.load_cell_zero_n == 0.0 for b in causal if b.first_index + len(b) <= k_on)
    zd = drift_runs["drift"][0][-1].load_cell_zero_n
    z0 = drift_runs["zero"][0][-1].load_cell_zero_n
    assert zd - z0 == pytest.approx(DRIFT_N, abs=1e-9)


def test_tare_removes_a_drift_between_calibration_and_test(drift_runs: dict[str, Any]) -> None:
    """With the motor commands (the tare): in the braking phase the drifted run's outputs are the
    undrifted run's (the zero absorbs the 20 N exactly and the filter is linear; the 10 N m the
    filter saw before the switch-on have decayed in the 2 s since: rounding only), and the corrected
    mu meets the fine offline target with a mean error inside the noise floor (the tare's own error
    is sigma/sqrt(199) * L/(r_r*W) = 0.0003 in mu)."""
    r = drift_runs["drift_run"]
    mask = sim_util.braking_mask(r)
    truth = r.friction_force_n / r.wheel_load_n
    for i in (0, 1):  # causal, zero-phase
        mc_d = _cat(drift_runs["drift"][i], "mu_corrected")
        mc_0 = _cat(drift_runs["zero"][i], "mu_corrected")
        np.testing.assert_allclose(mc_d[mask], mc_0[mask], rtol=0, atol=1e-9)
    mc = _cat(drift_runs["drift"][1], "mu_corrected")
    e = (mc - truth)[mask]
    assert abs(np.mean(e)) <= NOISE_FLOOR, np.mean(e)
    assert np.sqrt(np.mean(e**2)) <= 0.003 and np.max(np.abs(e)) <= 0.02  # fine offline target


def test_without_the_tare_the_drift_is_a_bias(drift_runs: dict[str, Any]) -> None:
    """No motor commands, no tare: the drift shows up in mu as L*dF/(r_r*W), to rounding once the
    filter has settled (from the brake onset on), far beyond the noise floor."""
    cell = drift_runs["cell"]
    bias = DRIFT_N * cell.lever_arm_m / (cell.roller_radius_m * cell.wheel_load_n)
    assert bias == pytest.approx(0.01783, abs=1e-5)
    r = drift_runs["drift_run"]
    mask = sim_util.braking_mask(r)
    for i in (0, 1):
        d = _cat(drift_runs["drift_no_commands"][i], "mu_corrected") - _cat(drift_runs["zero_no_commands"][i],
                                                                            "mu_corrected")
        np.testing.assert_allclose(d[mask], bias, rtol=1e-6)
        assert all(b.load_cell_zero_n == 0.0 for b in drift_runs["drift_no_commands"][i])
    e = (_cat(drift_runs["drift_no_commands"][1], "mu_corrected") - r.friction_force_n / r.wheel_load_n)[mask]
    assert np.mean(e) > bias - NOISE_FLOOR


# ----------------------------------------------------------------------------- synthetic data
REST = 300  # samples at standstill before the synthetic run starts
T0_NS = 1_000_000_000


def _with_rest(o: dict[str, np.ndarray], offset_n: float, seed: int = 11) -> dict[str, np.ndarray]:
    """REST standstill samples (motor off, counts constant, load cell = offset + noise) before the
    synthetic run, whose load cell reads offset_n more too (a zero that is not 0)."""
    rng = np.random.default_rng(seed)
    out = {}
    for key, v in o.items():
        if key in ("count", "count_id"):
            out[key] = np.concatenate((np.zeros(REST, dtype=np.int64), v))
        elif key == "fl_meas":
            out[key] = np.concatenate((offset_n + rng.normal(0.0, 5.0, REST), v + offset_n))
        else:
            out[key] = np.concatenate((np.zeros(REST), v))
    return out


CFG: EstimatorConfig = sp.estimator_config()


@pytest.fixture(scope="module")
def rest_run() -> dict[str, np.ndarray]:
    return _with_rest(sp.simulate("brake", t_end=0.6, seed=5, t_brake=0.3, brake_nm=1500.0), 35.0)


def _on_ns(k: int = REST) -> int:
    return T0_NS + round(k * 1e6)


def test_zero_is_taken_at_the_switch_on(rest_run: dict[str, np.ndarray]) -> None:
    blocks = [rt.MotorEvent(T0_NS - 1, False), rt.MotorEvent(_on_ns(), True), *make_blocks(rest_run)]
    est = run_batch(CFG, blocks, sp.JC)
    f = rest_run["fl_meas"]
    # the standstill samples: motor off and the angle unchanged since the previous sample (the
    # first sample has no previous one)
    expect = float(np.mean(f[1:REST]))
    for b in est:
        assert b.load_cell_zero_n == (0.0 if b.first_index < REST else pytest.approx(expect, rel=1e-12)), b.first_index
    # what the filter sees is the force minus the zero
    np.testing.assert_allclose(_cat(est, "load_torque_nm")[REST:], (f[REST:] - expect) * CFG.lever_arm_m,
                               rtol=0, atol=1e-9)
    # too short a standstill (tare_min_rest_s = 50 ms): no new zero
    short = {k: v[REST - 30:] for k, v in rest_run.items()}
    blocks = [rt.MotorEvent(T0_NS - 1, False), rt.MotorEvent(T0_NS + 30 * 10**6, True), *make_blocks(short)]
    assert {b.load_cell_zero_n for b in run_batch(CFG, blocks, sp.JC)} == {0.0}


def test_transient_flags_a_load_cell_jump_and_motor_events(rest_run: dict[str, np.ndarray]) -> None:
    """A 40-sigma load-cell spike at sample 700 is flagged with the transient_hold_s after it (10
    samples), causally nothing before it; a motor event flags its sample and the hold after it;
    elsewhere on this run nothing is flagged (6 sigma of white noise: p = 2e-9 a sample)."""
    o = dict(rest_run)
    fl = o["fl_meas"].copy()
    i = 700
    fl[i] += 40 * 5.0
    o["fl_meas"] = fl
    hold = round(CFG.transient_hold_s / 1e-3)
    ev = 400
    blocks = [rt.MotorEvent(T0_NS - 1, False), rt.MotorEvent(_on_ns(), True), rt.MotorEvent(_on_ns(ev), False),
              *make_blocks(o)]
    causal = run_batch(CFG, blocks, sp.JC)
    flags = (_cat(causal, "sample_status") & STATUS_TRANSIENT) != 0
    assert np.all(flags[i:i + hold + 1]) and not np.any(flags[i - 50:i])
    for k in (REST, ev):
        assert np.all(flags[k:k + hold + 1]), k
    quiet = np.ones(len(flags), dtype=bool)
    quiet[:60] = False  # the filter's start (first innovation has no prediction: warm-up)
    for k in (REST, ev, i):
        quiet[k:k + 100] = False  # the event/spike and the filter's recovery
    assert not np.any(flags[quiet]), np.flatnonzero(flags & quiet)
    # offline the hold also precedes the flagged samples (the smoother carries a transient backwards)
    zp = (_cat(smooth(CFG, causal), "sample_status") & STATUS_TRANSIENT) != 0
    assert np.all(zp[i - hold:i]) and not np.any(zp[i - hold - 20:i - hold])


def _split(blocks: list, cuts: list[int]) -> list:
    out: list[Any] = []
    for b in blocks:
        if isinstance(b, rt.MotorEvent):
            out.append(b)
            continue
        n = len(b)
        pts = sorted({0, n, *[c % (n + 1) for c in cuts]})
        for a, c in itertools.pairwise(pts):
            if c <= a:
                continue
            st_ns = b.stamp_ns + round(a * b.sample_period_s * 1e9)
            if isinstance(b, rt.SpeedBlock):
                out.append(rt.SpeedBlock(b.sensor, st_ns, b.first_index + a, b.sample_period_s, b.omega_rad_s[a:c],
                                         b.count[a:c], b.counts_per_rev))
            else:
                out.append(rt.ForceBlock(st_ns, b.first_index + a, b.sample_period_s, b.force_n[a:c]))
    return out


def _with_event(blocks: list, ev: rt.MotorEvent) -> list:
    """The event before the first block holding a sample at or after its stamp (as a live node gets it)."""
    for i, b in enumerate(blocks):
        if not isinstance(b, rt.MotorEvent) and b.stamp_ns + round((len(b) - 1) * b.sample_period_s * 1e9) >= \
                ev.stamp_ns:
            return [*blocks[:i], ev, *blocks[i:]]
    return [*blocks, ev]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(block=st.integers(1, 97), cuts=st.lists(st.integers(0, 200), max_size=3), order=st.permutations([0, 1, 2]),
       rest_ms=st.integers(20, REST - 1), spike=st.integers(REST + 50, 850))
def test_tare_and_transient_batch_equals_streaming(  # noqa: PLR0917 - the Hypothesis arguments
        rest_run: dict[str, np.ndarray], block: int, cuts: list[int], order: list[int], rest_ms: int,
        spike: int) -> None:
    """Any block split and stream order, a switch-off/on pair around a standstill of any length (the
    zero is taken or not) and a load-cell spike: the streaming path gives the batch path's zeros,
    flags and outputs, causal and smoothed, bit for bit."""
    o = dict(rest_run)
    fl = o["fl_meas"].copy()
    fl[spike] += 300.0
    o["fl_meas"] = fl
    events = [rt.MotorEvent(T0_NS - 1, False), rt.MotorEvent(_on_ns(REST - rest_ms), True)]
    ref = run_batch(CFG, [*events, *make_blocks(o, block=len(o["t"]))], sp.JC)
    blocks = make_blocks(o, block=block)
    rounds = [blocks[i:i + 3] for i in range(0, len(blocks), 3)]
    blocks = _split([r[j] for r in rounds for j in order if j < len(r)], cuts)
    for ev in events:
        blocks = _with_event(blocks, ev)
    got = run_batch(CFG, blocks, sp.JC, streaming=True)
    zeros_ref = np.concatenate([np.full(len(b), b.load_cell_zero_n) for b in ref])
    zeros_got = np.concatenate([np.full(len(b), b.load_cell_zero_n) for b in got])
    np.testing.assert_array_equal(zeros_got, zeros_ref)
    for a, b in ((got, ref), (smooth(CFG, got), smooth(CFG, ref))):
        for name in ("mu_corrected", "roller_alpha_rad_s2", "load_torque_nm", "sample_status"):
            np.testing.assert_array_equal(_cat(a, name), _cat(b, name), err_msg=name)
