"""Stream integrity in the estimator core (align + rbt_common.continuity): a second publisher or a
jumping stream is flagged STATUS_STREAM_CONFLICT and never takes the real stream over; batch ==
streaming still holds."""

from __future__ import annotations

import numpy as np
import pytest
import synth_plant as sp
from blocks_util import make_blocks
from rbt_common.continuity import GuardLimits
from rbt_estimator.core import types as rt
from rbt_estimator.core.estimator import run_batch

CFG = sp.estimator_config()


@pytest.fixture(scope="module")
def run() -> dict:
    return sp.simulate("brake", t_end=0.8, seed=5, t_brake=0.4, brake_nm=1500.0)


def _cat(blocks: list[rt.EstimateBlock], name: str) -> np.ndarray:
    return np.concatenate([getattr(b, name) for b in blocks])


def _foreign(b: object, index_ahead: int, stamp_ahead_ns: int) -> object:
    """The same block as a second publisher would send it: indices (and stamps) ahead, other values."""
    if isinstance(b, rt.SpeedBlock):
        return rt.SpeedBlock(b.sensor, b.stamp_ns + stamp_ahead_ns, b.first_index + index_ahead, b.sample_period_s,
                             b.omega_rad_s * 0.5, b.count + 12345, b.counts_per_rev)
    assert isinstance(b, rt.ForceBlock)
    return rt.ForceBlock(b.stamp_ns + stamp_ahead_ns, b.first_index + index_ahead, b.sample_period_s,
                         b.force_n + 999.0)


@pytest.mark.parametrize("stamp_ahead_s", [0.0, 10.0])
@pytest.mark.parametrize("streaming", [False, True])
def test_a_second_publisher_10_s_ahead_never_takes_the_estimates_over(run: dict, stamp_ahead_s: float,
                                                                      streaming: bool) -> None:
    clean = make_blocks(run)
    ref = run_batch(CFG, clean, sp.JC)
    mixed = []
    for b in clean:  # every block of every stream also comes from a second publisher, 10 s ahead
        mixed += [b, _foreign(b, 10_000, round(stamp_ahead_s * 1e9))]
    got = run_batch(CFG, mixed, sp.JC, streaming=streaming)
    # every real sample is estimated, with the values of the clean run (the foreign blocks are dropped)
    assert sum(len(b) for b in got) == len(run["t"])
    for name in ("slip", "mu_corrected", "roller_omega_rad_s"):
        np.testing.assert_array_equal(_cat(got, name), _cat(ref, name))
    flags = _cat(got, "sample_status")
    assert np.count_nonzero(flags & rt.STATUS_STREAM_CONFLICT) > 0.9 * len(flags) / 10  # flagged, block by block
    np.testing.assert_array_equal(flags & ~np.uint32(rt.STATUS_STREAM_CONFLICT), _cat(ref, "sample_status"))


@pytest.mark.parametrize("streaming", [False, True])
def test_a_restarted_roller_encoder_is_followed_after_switch_after_s(run: dict, streaming: bool) -> None:
    """The encoder restarts at 0.3 s (index 0 again, its stamps go on): the old track is silent, so
    after GuardLimits.switch_after_s of the new one the estimates continue on it (filter restarted)."""
    blocks = make_blocks(run)
    k_restart = 300
    out = []
    for b in blocks:
        if isinstance(b, rt.SpeedBlock) and b.sensor == "roller" and b.first_index >= k_restart:
            out.append(rt.SpeedBlock(b.sensor, b.stamp_ns, b.first_index - k_restart, b.sample_period_s,
                                     b.omega_rad_s, b.count, b.counts_per_rev))
        else:
            out.append(b)
    est = run_batch(CFG, out, sp.JC, streaming=streaming)
    skip = round(GuardLimits().switch_after_s / 1e-3)
    n = len(run["t"])
    # the samples from the restart on: the first switch_after_s dropped, the rest estimated
    assert sum(len(b) for b in est) == n - skip
    t_restart_ns = blocks[0].stamp_ns + k_restart * 1_000_000
    first_new = next(b for b in est if b.stamp_ns >= t_restart_ns)
    assert first_new.stamp_ns == t_restart_ns + skip * 1_000_000
    assert first_new.first_index == skip and first_new.sample_status[0] & rt.STATUS_STREAM_CONFLICT
    assert len({b.segment for b in est}) == 2  # the filter restarted on the new track


def test_batch_and_streaming_agree_with_a_foreign_publisher(run: dict) -> None:
    clean = make_blocks(run)
    mixed = []
    for i, b in enumerate(clean):
        mixed.append(b)
        if i % 7 == 0:  # an occasional foreign block (a bag replayed an hour late)
            mixed.append(_foreign(b, 0, -3600 * 10**9))
    a = run_batch(CFG, mixed, sp.JC)
    b = run_batch(CFG, mixed, sp.JC, streaming=True)
    for name in ("slip", "mu_corrected", "sample_status"):
        np.testing.assert_array_equal(_cat(a, name), _cat(b, name))
