"""The estimator core on synthetic data: accuracy, batch == streaming, bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import synth_plant as sp
from blocks_util import make_blocks
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rbt_estimator.core import lti
from rbt_estimator.core import types as rt
from rbt_estimator.core.estimator import Estimator, flush, initial_state, run_batch, smooth, step

CFG = sp.estimator_config()  # the paper cell + the synthetic plant's drive (as a calibration gives it)


@pytest.fixture(scope="module")
def brake_run() -> dict:
    return sp.simulate("brake", t_end=3.2, seed=3)


def _cat(blocks: list[rt.EstimateBlock], name: str) -> np.ndarray:
    return np.concatenate([getattr(b, name) for b in blocks])


def test_accuracy_on_the_synthetic_plant(brake_run: dict) -> None:
    o = brake_run
    est = run_batch(CFG, make_blocks(o), sp.JC)
    assert sum(len(b) for b in est) == len(o["t"])
    mask = (o["t"] > 2.0) & (o["wr"] > 0.1)
    mu_true = o["fx"] / sp.W
    e_c = (_cat(est, "mu_corrected") - mu_true)[mask]
    e_s = (_cat(smooth(CFG, est), "mu_corrected") - mu_true)[mask]
    e_u = (_cat(est, "mu") - mu_true)[mask]
    # The acceptance targets (causal 0.006 / 0.04, offline 0.004 / 0.03) are checked against the real
    # simulator (test_accuracy_sim.py). This plant's tire curve locks the wheel within ~15 ms (a
    # harsher transient than the simulator's), so its causal bounds are 1.4x looser; offline: 1.25x.
    assert np.sqrt(np.mean(e_c**2)) <= 0.0085 and np.abs(e_c).max() <= 0.05
    assert np.sqrt(np.mean(e_s**2)) <= 0.005 and np.abs(e_s).max() <= 0.03
    # and the correction matters: the uncorrected error is several times larger
    assert np.sqrt(np.mean(e_u**2)) > 3 * np.sqrt(np.mean(e_c**2))


def test_naive_differentiation_is_worse(brake_run: dict) -> None:
    """Design justification: central differences of the encoder speed vs the Kalman filter."""
    o = brake_run
    est = run_batch(CFG, make_blocks(o), sp.JC)
    q = 2 * math.pi / 4096
    theta = (o["count"] - o["count"][0]) * q
    alpha_naive = np.gradient(np.gradient(theta, 1e-3), 1e-3)
    mask = (o["t"] > 2.0) & (o["wr"] > 0.1)
    err_kf = (_cat(est, "roller_alpha_rad_s2") - o["ar"])[mask]
    err_naive = (alpha_naive - o["ar"])[mask]
    # quantisation (q/dt^2 = 1534 rad/s^2 per count) makes the naive estimate ~100x noisier
    assert np.sqrt(np.mean(err_naive**2)) > 50 * np.sqrt(np.mean(err_kf**2))


def test_filter_matches_a_textbook_kalman_loop() -> None:
    """Eigenbasis/lfilter evaluation == x_k = F x_{k-1} + K y_k evaluated directly.

    Tolerance 1e-7 relative: the eigenvector matrix of F has a condition number ~1e6 (poles close
    to z = 1), so rounding at eps = 2e-16 grows to ~1e-9 relative in the smallest state."""
    q = 2 * math.pi / 4096
    m = lti.drive_model(1e-3, q * q / 12, 6.25, 6.086, 1e6, 1.5e3)
    f = lti.SteadyStateFilter.design(m)
    rng = np.random.default_rng(1)
    y = np.column_stack((np.cumsum(rng.normal(0.01, 0.001, 500)), rng.normal(100, 3, 500)))
    x0 = np.array([0.0, 10.0, 100.0, 0.0, 100.0])
    xs, _ = f.run(y, f.initial_modal_state(x0))
    x = x0.copy()
    for k in range(len(y)):
        x = f.F @ x + f.K @ y[k]
        np.testing.assert_allclose(xs[k], x, rtol=1e-7, atol=1e-9)


def test_smoother_matches_a_textbook_rts_loop() -> None:
    """Modal smoother == x_s,k = S x_s,k+1 + (I - S A) x_f,k from x_s,N = x_f,N, evaluated directly
    (tolerance as above: the eigenvector matrices are ill-conditioned)."""
    q = 2 * math.pi / 4096
    f = lti.SteadyStateFilter.design(lti.drive_model(1e-3, q * q / 12, 6.25, 6.086, 1e6, 1.5e3))
    rng = np.random.default_rng(2)
    y = np.column_stack((np.cumsum(rng.normal(0.01, 0.001, 400)), rng.normal(100, 3, 400)))
    xf, _ = f.run(y, f.initial_modal_state(np.array([0.0, 10.0, 100.0, 0.0, 100.0])))
    xs = f.smooth(xf)
    ref = xf[-1].copy()
    D = np.eye(5) - f.S @ f.model.A
    for k in range(len(xf) - 1, -1, -1):
        if k < len(xf) - 1:
            ref = f.S @ ref + D @ xf[k]
        np.testing.assert_allclose(xs[k], ref, rtol=1e-7, atol=1e-9)


def test_chunked_evaluation_changes_no_bit(short_run: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    """Long records are evaluated in chunks of lti.CHUNK samples: any chunk size gives the same bits."""
    blocks = make_blocks(short_run, block=len(short_run["t"]))
    ref = smooth(CFG, run_batch(CFG, blocks, sp.JC))
    for chunk in (1, 7, 64):
        monkeypatch.setattr(lti, "CHUNK", chunk)
        got = smooth(CFG, run_batch(CFG, blocks, sp.JC))
        for name in ("roller_alpha_rad_s2", "mu_corrected", "slip"):
            np.testing.assert_array_equal(_cat(got, name), _cat(ref, name))


def _split(blocks: list, cuts: list[int]) -> list:
    """Re-split each stream's blocks into pieces (cuts in samples) keeping the interleaving order."""
    out = []
    for b in blocks:
        n = len(b)
        pts = sorted({0, n, *[c % (n + 1) for c in cuts]})
        for a, c in itertools.pairwise(pts):
            if c <= a:
                continue
            st = b.stamp_ns + round(a * b.sample_period_s * 1e9)
            if isinstance(b, rt.SpeedBlock):
                out.append(rt.SpeedBlock(b.sensor, st, b.first_index + a, b.sample_period_s,
                                        b.omega_rad_s[a:c], b.count[a:c], b.counts_per_rev))
            else:
                out.append(rt.ForceBlock(st, b.first_index + a, b.sample_period_s, b.force_n[a:c]))
    return out


@pytest.fixture(scope="module")
def short_run() -> dict:
    return sp.simulate("brake", t_end=0.6, seed=5, t_brake=0.3, brake_nm=1500.0)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(block=st.integers(1, 97), cuts=st.lists(st.integers(0, 200), max_size=3), order=st.permutations([0, 1, 2]))
def test_batch_equals_streaming_for_any_split(short_run: dict, block: int, cuts: list[int],
                                               order: list[int]) -> None:
    o = short_run
    ref = run_batch(CFG, make_blocks(o, block=len(o["t"])), sp.JC)  # batch: one block per stream
    blocks = make_blocks(o, block=block)
    # permute the order of the three streams within each round
    rounds = [blocks[i:i + 3] for i in range(0, len(blocks), 3)]
    blocks = [r[j] for r in rounds for j in order if j < len(r)]
    got = run_batch(CFG, _split(blocks, cuts), sp.JC, streaming=True)
    for name in ("roller_alpha_rad_s2", "mu_corrected", "mu", "slip", "roller_omega_rad_s"):
        np.testing.assert_allclose(_cat(got, name), _cat(ref, name), rtol=0, atol=1e-12, equal_nan=True)
    np.testing.assert_array_equal(_cat(got, "sample_status"), _cat(ref, "sample_status"))


def test_class_wrapper_equals_pure_function(short_run: dict) -> None:
    blocks = make_blocks(short_run)
    e = Estimator(CFG, sp.JC)
    got = [b for blk in blocks for b in e.step(blk)] + e.flush()
    ref = run_batch(CFG, blocks, sp.JC, streaming=True)
    np.testing.assert_allclose(_cat(got, "mu_corrected"), _cat(ref, "mu_corrected"), atol=1e-12,
                               equal_nan=True)


def _flags(blocks: list[rt.EstimateBlock]) -> np.ndarray:
    return _cat(blocks, "sample_status")


def test_not_calibrated_gives_nan_and_flag(short_run: dict) -> None:
    est = run_batch(CFG, make_blocks(short_run))
    assert np.all(np.isnan(_cat(est, "mu_corrected")))
    assert np.all(_flags(est) & rt.STATUS_NOT_CALIBRATED)
    assert np.all(np.isfinite(_cat(est, "mu")[100:]))


def test_gap_duplicate_out_of_order(short_run: dict) -> None:
    blocks = make_blocks(short_run)
    # drop roller block 20 (a bridged gap), duplicate force block 30, deliver idler block 40 late
    r20 = 3 * 20
    late = blocks[3 * 40 + 1]
    mod = [b for i, b in enumerate(blocks) if i not in (r20, 3 * 40 + 1)]
    mod.insert(3 * 30 + 2, blocks[3 * 30 + 2 - 1])  # duplicate
    mod.insert(3 * 45, late)
    est = run_batch(CFG, mod, sp.JC)
    flags = _flags(est)
    n = len(short_run["t"])
    assert len(flags) == n  # the 10 missing roller samples are bridged, flagged
    assert np.all(flags[200:210] & rt.STATUS_GAP)
    assert np.any(flags & rt.STATUS_DUPLICATE)
    assert np.any(flags & rt.STATUS_OUT_OF_ORDER) or np.any(flags & rt.STATUS_GAP)
    assert np.all(np.isfinite(_cat(est, "mu_corrected")[300:]))


def test_long_gap_restarts_the_filter(short_run: dict) -> None:
    blocks = make_blocks(short_run)
    mod = [b for i, b in enumerate(blocks) if not (i % 3 == 0 and 20 <= i // 3 < 30)]  # 100 ms gap
    est = run_batch(CFG, mod, sp.JC)
    assert len({b.segment for b in est}) == 2
    assert sum(len(b) for b in est) == len(short_run["t"]) - 100
    seg2 = [b for b in est if b.segment == est[-1].segment]
    assert seg2[0].status & rt.STATUS_WARMUP and seg2[0].status & rt.STATUS_GAP


def test_nan_inf_negative_and_saturation(short_run: dict) -> None:
    o = dict(short_run)
    fl = o["fl_meas"].copy()
    fl[100] = np.nan
    fl[101] = np.inf
    fl[150] = 1e6
    o["fl_meas"] = fl
    wr = o["wr"].copy()
    wr[120] = -1.0
    o["wr"] = wr
    est = run_batch(CFG, make_blocks(o), sp.JC)
    flags = _flags(est)
    mc = _cat(est, "mu_corrected")
    assert flags[100] & rt.STATUS_INVALID_INPUT and flags[101] & rt.STATUS_INVALID_INPUT
    assert math.isnan(mc[100]) and math.isnan(mc[101])
    assert flags[150] & rt.STATUS_SATURATED
    assert flags[120] & rt.STATUS_NEGATIVE_SPEED
    assert np.all(np.isfinite(mc[400:]))  # the filter recovers


def test_dead_load_cell_times_out(short_run: dict) -> None:
    blocks = [b for i, b in enumerate(make_blocks(short_run)) if not (i % 3 == 2 and i // 3 >= 30)]
    est = run_batch(CFG, blocks, sp.JC)
    flags = _flags(est)
    assert len(flags) == len(short_run["t"])
    assert np.all(flags[310:] & rt.STATUS_SENSOR_TIMEOUT)
    assert np.all(np.isnan(_cat(est, "mu_corrected")[310:]))


def test_low_speed_slip_guard() -> None:
    o = sp.simulate("spinup", t_end=0.3, seed=0)
    est = run_batch(CFG, make_blocks(o), sp.JC)
    slip = _cat(est, "slip")
    flags = _flags(est)
    slow = _cat(est, "roller_omega_rad_s") <= CFG.min_slip_speed_rad_s
    assert np.all(np.isnan(slip[slow])) and np.all(flags[slow] & rt.STATUS_LOW_SPEED)


@settings(max_examples=40, deadline=None)
@given(data=st.lists(st.tuples(st.sampled_from(["roller", "idler", "force", "presence"]),
                               st.integers(0, 60), st.integers(0, 12), st.integers(-3, 40),
                               st.floats(allow_nan=True, allow_infinity=True, width=32)), max_size=30))
def test_garbage_never_crashes(data: list) -> None:
    """Random blocks (any index, stamp, NaN/inf values, empty) give flagged output, never a crash."""
    s = initial_state(CFG, 3.8)
    for kind, first, n, stamp_ms, v in data:
        stamp = 10**9 + stamp_ms * 1_000_000
        vals = np.full(n, v, dtype=np.float64)
        if kind == "presence":
            blk: object = rt.PresenceSample(stamp, bool(first % 2))
        elif kind == "force":
            blk = rt.ForceBlock(stamp, first, 1e-3, vals)
        else:
            cnt = np.arange(n, dtype=np.int64) * (first % 5)
            blk = rt.SpeedBlock(kind, stamp, first, 1e-3, vals, cnt, 4096)
        s, est = step(s, blk)  # type: ignore[arg-type]
        for e in est:
            assert len(e.sample_status) == len(e.mu)
            bad = ~np.isfinite(e.mu_corrected)
            assert np.all(e.sample_status[bad] != 0), "a NaN output without a flag"
    s, _ = flush(s)


@pytest.mark.parametrize("streaming", [False, True])
def test_streaming_and_batch_agree_on_bad_input(short_run: dict, streaming: bool) -> None:
    """Gaps and a dead load cell give the same flags and values in both paths."""
    blocks = [b for i, b in enumerate(make_blocks(short_run))
              if i != 3 * 20 and not (i % 3 == 2 and i // 3 >= 45)]
    a = run_batch(CFG, blocks, sp.JC, streaming=streaming)
    b = run_batch(CFG, blocks, sp.JC, streaming=not streaming)
    np.testing.assert_array_equal(_flags(a), _flags(b))
    np.testing.assert_allclose(_cat(a, "mu_corrected"), _cat(b, "mu_corrected"), atol=1e-12, equal_nan=True)


def test_presence_switch_is_time_resolved(short_run: dict) -> None:
    blocks = make_blocks(short_run)
    t_on = blocks[0].stamp_ns + 200_000_000  # switch closes at sample 200
    blocks.insert(0, rt.PresenceSample(t_on, True))
    blocks.insert(0, rt.PresenceSample(blocks[1].stamp_ns - 1, False))
    for streaming in (False, True):
        est = run_batch(CFG, blocks, sp.JC, streaming=streaming)
        wheel = _cat(est, "wheel_present")
        idler_fast = np.abs(_cat(est, "idler_omega_rad_s")) > CFG.calib_max_idler_speed_rad_s
        assert np.all(wheel[200:]) and not np.any(wheel[:200] & ~idler_fast[:200])


# --------------------------------------------------------------------------------- motor events
def _with_event(blocks: list, stamp_ns: int, enabled: bool = False) -> list:
    """Insert a MotorEvent before the first block that holds a sample at or after its stamp
    (the order in which a live node receives them: a command is published before the samples)."""
    ev = rt.MotorEvent(stamp_ns, enabled)
    for i, b in enumerate(blocks):
        if isinstance(b, rt.MotorEvent):
            continue
        if b.stamp_ns + round((len(b) - 1) * b.sample_period_s * 1e9) >= stamp_ns:
            return [*blocks[:i], ev, *blocks[i:]]
    return [*blocks, ev]


EVENT_NS = 1_000_000_000 + 450_000_000 + 300_000  # between samples 450 and 451 of short_run (t0 = 1 s)


def test_event_applies_from_the_first_sample_at_or_after_its_stamp(short_run: dict) -> None:
    blocks = make_blocks(short_run, block=10)
    for streaming in (False, True):
        est = run_batch(CFG, _with_event(blocks, EVENT_NS), sp.JC, streaming=streaming)
        tvi = _cat(est, "transient_index")
        assert np.flatnonzero(tvi == 0).tolist() == [451]
        assert tvi[450] == -1 and tvi[452] == 1
    # a repeated command is not a state change; an event on a sample stamp applies from that sample
    on = [rt.MotorEvent(EVENT_NS, True), rt.MotorEvent(EVENT_NS + 10**6, True),
          rt.MotorEvent(1_000_000_000 + 500_000_000, False)]
    est = run_batch(CFG, [*on, *blocks], sp.JC)
    assert np.flatnonzero(_cat(est, "transient_index") == 0).tolist() == [451, 500]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(block=st.integers(1, 97), cuts=st.lists(st.integers(0, 200), max_size=3),
       order=st.permutations([0, 1, 2]), second=st.integers(1, 140))
def test_batch_equals_streaming_bit_for_bit_with_motor_events(short_run: dict, block: int, cuts: list[int],
                                                             order: list[int], second: int) -> None:
    """Two events (off, then on again `second` ms later: inside the first one's transient or after
    it), any block split and stream order: causal and smoothed outputs identical to the bit."""
    o = short_run
    ev2 = EVENT_NS + second * 1_000_000
    ref_blocks = [rt.MotorEvent(EVENT_NS, False), rt.MotorEvent(ev2, True), *make_blocks(o, block=len(o["t"]))]
    ref = run_batch(CFG, ref_blocks, sp.JC)
    blocks = make_blocks(o, block=block)
    rounds = [blocks[i:i + 3] for i in range(0, len(blocks), 3)]
    blocks = _split([r[j] for r in rounds for j in order if j < len(r)], cuts)
    got = run_batch(CFG, _with_event(_with_event(blocks, EVENT_NS), ev2, True), sp.JC, streaming=True)
    assert np.count_nonzero(_cat(ref, "transient_index") == 0) == 2
    for a, b in ((got, ref), (smooth(CFG, got), smooth(CFG, ref))):
        for name in ("roller_alpha_rad_s2", "mu_corrected", "roller_omega_rad_s", "transient_index", "sample_status"):
            np.testing.assert_array_equal(_cat(a, name), _cat(b, name))


def test_event_transient_matches_a_textbook_time_varying_kalman_filter_and_rts() -> None:
    """The tabulated transient == the covariance-form Kalman filter with P_pred = P_ss + Q_e at the
    event, and the piecewise smoother == a textbook RTS loop over the whole record with that
    impulse. Tolerances: 1e-7 relative as the modal tests above (ill-conditioned eigenvectors),
    plus the steady gain used once the covariance has settled to EVENT_CONVERGENCE = 1e-8."""
    import scipy.linalg as sla
    from rbt_estimator.core.estimator import _design, _run_filter, _smooth_roller

    rf, _ = _design(CFG, 1e-3, 4096, 4096)
    f, tr = rf.filt, rf.transient
    assert tr is not None
    m = f.model
    A, Q, H, R = m.A, m.Q, m.H, m.R
    rng = np.random.default_rng(4)
    n, e = 1500, 300
    y = [np.cumsum(rng.normal(0.01, 0.001, n)), np.concatenate((rng.normal(400, 3, e), rng.normal(260, 3, n - e)))]
    event = np.zeros(n, dtype=bool)
    event[e] = True
    restart = np.zeros(n, dtype=bool)
    restart[0] = True
    _, xf, _, tvi = _run_filter(rf, y, (0.0, 10.0, 0.0, 0.0, 0.0), restart, event)
    assert tvi[e] == 0 and tvi[e + tr.samples - 1] == tr.samples - 1 and tvi[e + tr.samples] == -1
    sig = CFG.event_drive_sigma_nm
    Qe = np.diag([0, 0, sig**2, (sig / CFG.event_rate_time_s) ** 2, sig**2])
    P = sla.solve_discrete_are(A.T, H.T, Q, R)
    K_ss = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    Pf = (np.eye(5) - K_ss @ H) @ P
    x = xf[0].copy()
    ref_f, pf_l, pp_l = [x.copy()], [Pf], [P]
    for k in range(1, n):
        Pp = A @ Pf @ A.T + Q + (Qe if k == e else 0.0)
        K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
        xp = A @ x
        x = xp + K @ (np.array([y[0][k], y[1][k]]) - H @ xp)
        Pf = (np.eye(5) - K @ H) @ Pp
        ref_f.append(x.copy())
        pf_l.append(Pf)
        pp_l.append(Pp)
    scale = np.abs(np.array(ref_f)).max(axis=0)
    np.testing.assert_allclose(xf, np.array(ref_f), rtol=0, atol=1e-7 * scale.max())
    xs = _smooth_roller(rf, xf, tvi)
    ref_s = np.array(ref_f)
    for k in range(n - 2, -1, -1):
        S = pf_l[k] @ A.T @ np.linalg.inv(pp_l[k + 1])
        ref_s[k] = ref_f[k] + S @ (ref_s[k + 1] - A @ ref_f[k])
    for j in range(5):
        np.testing.assert_allclose(xs[:, j], ref_s[:, j], rtol=0, atol=1e-6 * scale[j] + 1e-9)


def test_blocks_in_interval_selects_by_stamp(short_run: dict) -> None:
    """A calibration run's data by its stamps: exactly the samples in [start, end], blocks cut at
    the ends, every per-sample array cut alike, order kept."""
    from rbt_estimator.core.errors import InputError
    from rbt_estimator.core.estimator import blocks_in_interval, split_blocks

    est = split_blocks(run_batch(CFG, make_blocks(short_run, block=10)), 10)  # the live node's 10-sample blocks
    t_all = np.concatenate([b.stamp_ns + np.round(np.arange(len(b)) * b.sample_period_s * 1e9).astype(np.int64)
                            for b in est])
    start, end = int(t_all[123]), int(t_all[456]) + 1  # mid-block at both ends (block = 10 samples)
    sel = blocks_in_interval(est, start, end)
    t_sel = np.concatenate([b.stamp_ns + np.round(np.arange(len(b)) * b.sample_period_s * 1e9).astype(np.int64)
                            for b in sel])
    np.testing.assert_array_equal(t_sel, t_all[123:457])
    np.testing.assert_array_equal(_cat(sel, "roller_angle_rad"), _cat(est, "roller_angle_rad")[123:457])
    np.testing.assert_array_equal(_cat(sel, "load_torque_nm"), _cat(est, "load_torque_nm")[123:457])
    assert sel[0].first_index == est[0].first_index + 123 and len(sel[0]) == 7
    assert all(len(b.roller_state) == len(b) for b in sel)
    assert blocks_in_interval(est, int(t_all[-1]) + 1, int(t_all[-1]) + 10**9) == []
    with pytest.raises(InputError, match="before its start"):
        blocks_in_interval(est, end, start)
