"""Per-sample expansion and test points (rbt_tools.core.per_sample), ROS-free.

The CDR bytes are checked against rosbags' own serializer and deserializer of the rbt_msgs types
(an independent implementation of the same rules, built from the .msg files), the stamps against
the documented rule (block stamp + k * sample period, integer ns), the test points against
hand-built samples inside and outside a TESTING interval.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from rbt_bag.types import typestore
from rbt_common.blocks import ForceBlock, SpeedBlock
from rbt_common.errors import BlockError
from rbt_tools.core.per_sample import (
    ESTIMATE_FIELDS,
    ESTIMATE_SAMPLE_TYPE,
    FORCE_SAMPLE_TYPE,
    SPEED_SAMPLE_TYPE,
    TEST_POINTS_TYPE,
    TESTING_STATE,
    EstimateBlock,
    PointSet,
    TestPointsTracker,
    encode_test_points,
    estimate_samples,
    force_samples,
    speed_samples,
)

MS = 1_000_000  # ns
T0 = 1_700_000_000_123_456_789  # a real date with every nanosecond digit used


def _ns(stamp: object) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]


def _estimate(stamp_ns: int, first: int, slip: list[float], mu: list[float], *, period_s: float = 1e-3,
              status: list[int] | None = None, optional: bool = True) -> EstimateBlock:
    n = len(slip)
    cols = {name: np.arange(n, dtype=np.float64) + 10.0 * k for k, name in enumerate(ESTIMATE_FIELDS)}
    cols["slip"], cols["mu"] = np.asarray(slip, dtype=np.float64), np.asarray(mu, dtype=np.float64)
    cols["mu_corrected"] = cols["mu"] + 0.5
    if not optional:
        cols["roller_angular_velocity"] = cols["idler_angular_velocity"] = np.zeros(0)
    return EstimateBlock(stamp_ns=stamp_ns, first_index=first, sample_period_s=period_s,
                         sample_status=np.asarray(status if status is not None else [], dtype=np.uint32),
                         status=6, **cols)


@pytest.mark.parametrize("frame_id", ["", "a", "abc", "roller", "idler", "load_cell", "1234567", "12345678"])
def test_speed_samples_are_rosbags_cdr_with_their_own_stamps(frame_id: str) -> None:
    # frame ids of every length mod 8 exercise the padding before the uint64 index
    ts = typestore()
    omega = np.array([1.5, -2.25, 1e-300, math.inf, 12.7])
    block = SpeedBlock("roller", T0, 4096, 1e-3, omega, np.arange(5), 4096)
    stamps, msgs = speed_samples(block, frame_id)
    assert stamps.tolist() == [T0 + k * MS for k in range(5)]  # 1 ms apart from the block stamp
    for k, data in enumerate(msgs):
        msg = ts.deserialize_cdr(data, SPEED_SAMPLE_TYPE)
        assert _ns(msg.header.stamp) == T0 + k * MS and msg.header.frame_id == frame_id
        assert msg.index == 4096 + k and msg.angular_velocity == omega[k]
        assert bytes(ts.serialize_cdr(msg, SPEED_SAMPLE_TYPE)) == data  # byte-identical to rosbags


def test_force_samples_with_a_period_that_is_not_whole_ns() -> None:
    # 1/3 ms: sample k at round(k * 333333.33 ns) after the block stamp (rbt_common.stamps rule)
    ts = typestore()
    block = ForceBlock(T0, 7, 1.0 / 3000.0, np.array([0.0, -1.0, 2500.0, -0.0]))
    stamps, msgs = force_samples(block, "load_cell")
    assert stamps.tolist() == [T0, T0 + 333_333, T0 + 666_667, T0 + 1_000_000]
    decoded = [ts.deserialize_cdr(m, FORCE_SAMPLE_TYPE) for m in msgs]
    assert [d.force for d in decoded] == [0.0, -1.0, 2500.0, -0.0]
    assert math.copysign(1.0, decoded[3].force) < 0  # the sign of -0.0 survives
    assert [d.index for d in decoded] == [7, 8, 9, 10]


def test_estimate_samples_all_fields_and_the_status_of_each_sample() -> None:
    ts = typestore()
    block = _estimate(T0, 100, [0.1, math.nan, 0.3], [0.5, 0.6, math.nan], status=[0, 32, 64])
    _stamps, msgs = estimate_samples(block, "roller")
    for k, data in enumerate(msgs):
        m = ts.deserialize_cdr(data, ESTIMATE_SAMPLE_TYPE)
        assert _ns(m.header.stamp) == T0 + k * MS and m.index == 100 + k
        for name in ESTIMATE_FIELDS:
            want = float(getattr(block, name)[k])
            got = float(getattr(m, name))
            assert (math.isnan(got) and math.isnan(want)) or got == want, name
        assert m.status == [0, 32, 64][k]
        assert bytes(ts.serialize_cdr(m, ESTIMATE_SAMPLE_TYPE)) == data


def test_estimate_of_an_older_estimator_without_optional_fields() -> None:
    # no sample_status and no filtered speeds: the block's status for each sample, NaN speeds
    ts = typestore()
    _stamps, msgs = estimate_samples(_estimate(T0, 0, [0.1, 0.2], [0.3, 0.4], optional=False), "")
    m = ts.deserialize_cdr(msgs[1], ESTIMATE_SAMPLE_TYPE)
    assert m.status == 6 and math.isnan(m.roller_angular_velocity) and math.isnan(m.idler_angular_velocity)


def test_malformed_blocks_are_refused() -> None:
    with pytest.raises(BlockError, match="mu has 1 samples, slip has 2"):
        _estimate(T0, 0, [0.1, 0.2], [0.3])
    with pytest.raises(BlockError, match="sample_status has 1"):
        _estimate(T0, 0, [0.1, 0.2], [0.3, 0.4], status=[0])
    with pytest.raises(BlockError, match="sample_period_s"):
        _estimate(T0, 0, [0.1], [0.3], period_s=0.0)
    # beyond 2038 the seconds of builtin_interfaces/Time (int32) overflow: refused, not wrapped
    with pytest.raises(BlockError, match="do not fit"):
        speed_samples(SpeedBlock("idler", 2**31 * 1_000_000_000, 0, 1e-3, np.ones(2), np.zeros(0, np.int64), 0),
                      "idler")


@pytest.mark.parametrize(("test_id", "frame_id", "n"), [("", "", 0), ("t-1", "x", 3), ("abcd", "roller", 1)])
def test_test_points_cdr_is_rosbags_cdr(test_id: str, frame_id: str, n: int) -> None:
    ts = typestore()
    slip = np.linspace(0.0, 1.0, n)
    pts = PointSet(T0, test_id, n % 2 == 1, 4, slip, slip * 0.8, np.full(n, math.nan))
    data = encode_test_points(pts, frame_id)
    m = ts.deserialize_cdr(data, TEST_POINTS_TYPE)
    assert (_ns(m.header.stamp), m.header.frame_id, m.test_id, m.testing, m.stride) == (
        T0, frame_id, test_id, n % 2 == 1, 4)
    assert np.array_equal(m.slip, slip) and np.array_equal(m.mu, slip * 0.8) and len(m.mu_corrected) == n
    assert bytes(ts.serialize_cdr(m, TEST_POINTS_TYPE)) == data


# ------------------------------------------------------------------------------------ test points
def _block_at(t_ms: int, slips: list[float]) -> EstimateBlock:
    """Samples 1 ms apart from T0 + t_ms; mu = 2 * slip (so a point's pair is checkable)."""
    return _estimate(T0 + t_ms * MS, t_ms, slips, [2.0 * s for s in slips])


def test_points_before_any_cell_state_are_one_test_without_id() -> None:
    tr = TestPointsTracker(max_points=100, period_ns=0)
    tr.on_estimate(_block_at(0, [0.1, math.nan, 0.2]))
    pts = tr.take(T0)
    assert pts is not None and pts.test_id == "" and pts.testing
    assert pts.slip.tolist() == [0.1, 0.2] and pts.mu.tolist() == [0.2, 0.4]  # NaN slip dropped
    assert pts.mu_corrected.tolist() == [0.7, 0.9] and pts.stamp_ns == T0 + 2 * MS  # newest point
    assert tr.take(T0) is None  # nothing new


def test_points_are_the_samples_inside_the_testing_interval() -> None:
    tr = TestPointsTracker(max_points=100, period_ns=0)
    tr.on_estimate(_block_at(0, [0.9]))  # before the first state: provisional
    tr.on_state(T0 + 5 * MS, 0, "")  # IDLE: what came before was not a test
    assert tr.take(T0).slip.tolist() == []  # type: ignore[union-attr]
    tr.on_estimate(_block_at(10, [0.5]))  # IDLE: ignored
    tr.on_state(T0 + 20 * MS, TESTING_STATE, "t1")
    start = tr.take(T0)
    assert start is not None and (start.test_id, start.testing, len(start.slip)) == ("t1", True, 0)
    tr.on_estimate(_block_at(18, [0.01, 0.02, 0.03, 0.04]))  # 18, 19 ms: before the start; 20, 21 ms in
    tr.on_state(T0 + 23 * MS, 6, "t1")  # STOPPED at 23 ms
    tr.on_estimate(_block_at(22, [0.05, 0.06]))  # arrives late: 22 ms in, 23 ms (the end) out
    end = tr.take(T0)
    assert end is not None and not end.testing and end.test_id == "t1"
    assert end.slip.tolist() == [0.03, 0.04, 0.05] and end.mu.tolist() == [0.06, 0.08, 0.1]
    tr.on_state(T0 + 30 * MS, TESTING_STATE, "t2")  # the next test starts empty
    nxt = tr.take(T0)
    assert nxt is not None and (nxt.test_id, nxt.testing, len(nxt.slip)) == ("t2", True, 0)


def test_samples_that_came_before_the_state_messages_are_placed_by_their_stamps() -> None:
    # the driver's state is stamped with the event's time but arrives after the estimates of that
    # moment: samples at/after the TESTING stamp that came first still count, samples at/after the
    # end stamp that came before the end state do not
    tr = TestPointsTracker(max_points=100, period_ns=0)
    tr.on_state(T0, 3, "")  # READY
    tr.on_estimate(_block_at(8, [0.1, 0.2, 0.3, 0.4]))  # 8 ... 11 ms, before the state says TESTING
    tr.on_state(T0 + 10 * MS, TESTING_STATE, "t")  # TESTING from 10 ms
    tr.on_estimate(_block_at(12, [0.5, 0.6, 0.7]))  # 12 ... 14 ms
    tr.on_state(T0 + 14 * MS, 6, "t")  # STOPPED from 14 ms
    pts = tr.current()
    assert pts.slip.tolist() == [0.3, 0.4, 0.5, 0.6] and not pts.testing


def test_a_repeated_testing_state_does_not_restart_the_test() -> None:
    tr = TestPointsTracker(max_points=100, period_ns=0)
    tr.on_state(T0, TESTING_STATE, "t1")
    tr.on_estimate(_block_at(1, [0.1]))
    tr.on_state(T0 + 2 * MS, TESTING_STATE, "t1")  # e.g. a re-sent latched message
    tr.on_estimate(_block_at(3, [0.2]))
    assert tr.current().slip.tolist() == [0.1, 0.2]


def test_publishing_is_throttled_but_test_start_and_end_go_at_once() -> None:
    tr = TestPointsTracker(max_points=100, period_ns=200 * MS)
    tr.on_state(T0, TESTING_STATE, "t")
    assert tr.take(T0) is not None  # the start: at once
    tr.on_estimate(_block_at(1, [0.1]))
    assert tr.take(T0 + 50 * MS) is None  # 50 ms after the last: wait
    assert tr.take(T0 + 200 * MS) is not None  # one period later
    tr.on_estimate(_block_at(201, [0.2]))
    tr.on_state(T0 + 210 * MS, 0, "t")
    assert tr.take(T0 + 210 * MS) is not None  # the end: at once
    tr.on_estimate(_block_at(205, [0.3]))  # a late sample of the test
    assert tr.take(T0 + 220 * MS) is None
    flushed = tr.flush()
    assert flushed is not None and flushed.slip.tolist() == [0.1, 0.2, 0.3]
    assert tr.flush() is None


def test_thinning_keeps_every_stride_th_sample_within_max_points() -> None:
    tr = TestPointsTracker(max_points=8, period_ns=0)
    tr.on_state(T0, TESTING_STATE, "t")
    slips = [k / 1000.0 for k in range(37)]
    for a in range(0, 37, 5):  # blocks of 5 (the last one shorter)
        tr.on_estimate(_block_at(a, slips[a:a + 5]))
    pts = tr.current()
    # 37 samples into at most 8 points: stride 8 (37/8 > 4), samples 0, 8, ..., 32
    assert pts.stride == 8 and pts.slip.tolist() == slips[::8] and len(pts.slip) <= 8
    assert pts.mu.tolist() == [2.0 * s for s in slips[::8]]


def test_tracker_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="max_points"):
        TestPointsTracker(max_points=1)
    with pytest.raises(ValueError, match="period_ns"):
        TestPointsTracker(period_ns=-1)
