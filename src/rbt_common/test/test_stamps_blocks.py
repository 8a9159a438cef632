"""rbt_common.stamps (integer-nanosecond stamps) and rbt_common.blocks (the shared sample blocks)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rbt_common.blocks import IDLER, ROLLER, ForceBlock, MotorEvent, PresenceSample, SpeedBlock
from rbt_common.errors import BlockError
from rbt_common.stamps import NS_PER_S, from_sec_nanosec, ns_to_s, s_to_ns, sample_stamps_ns, to_sec_nanosec


def test_ns_per_s_is_nanoseconds_per_second() -> None:
    assert NS_PER_S == 10**9
    assert s_to_ns(1.0) == 10**9 and ns_to_s(10**9) == 1.0


def test_seconds_to_nanoseconds_rounds_to_the_nearest() -> None:
    assert s_to_ns(0.3) == 300_000_000  # 0.3 * 1e9 = 299999999.99999994 in binary: rounded, not cut
    assert s_to_ns(1e-3) == 1_000_000
    assert s_to_ns(-0.25) == -250_000_000
    assert ns_to_s(1) == 1e-9 and ns_to_s(1_500_000_000) == 1.5


def test_sec_nanosec_split_of_a_stamp() -> None:
    assert to_sec_nanosec(1_500_000_007) == (1, 500_000_007)
    assert to_sec_nanosec(0) == (0, 0)
    assert to_sec_nanosec(-1) == (-1, 999_999_999)  # nanosec stays in [0, 1e9), as builtin_interfaces/Time
    assert from_sec_nanosec(1, 500_000_007) == 1_500_000_007


@given(st.integers(-(2**62), 2**62))
def test_sec_nanosec_round_trip(ns: int) -> None:
    sec, nanosec = to_sec_nanosec(ns)
    assert 0 <= nanosec < NS_PER_S
    assert from_sec_nanosec(sec, nanosec) == ns


def test_sample_stamps_of_a_block() -> None:
    np.testing.assert_array_equal(sample_stamps_ns(10, 4, 1e-3), [10, 1_000_010, 2_000_010, 3_000_010])
    # a period that is no whole number of ns: each sample rounded on its own (not accumulated)
    np.testing.assert_array_equal(sample_stamps_ns(0, 4, 1.0 / 3.0e6), [0, 333, 667, 1000])
    assert sample_stamps_ns(5, 0, 1e-3).dtype == np.int64


def _speed(**kw: object) -> SpeedBlock:
    args: dict[str, object] = {"sensor": ROLLER, "stamp_ns": 0, "first_index": 0, "sample_period_s": 1e-3,
                               "omega_rad_s": np.zeros(3), "count": np.zeros(3, dtype=np.int64),
                               "counts_per_rev": 4096}
    args.update(kw)
    return SpeedBlock(**args)  # type: ignore[arg-type]


def test_valid_blocks() -> None:
    assert len(_speed()) == 3 and len(_speed(sensor=IDLER)) == 3
    # a speed-only sensor (counts_per_rev 0) needs no counts
    assert len(_speed(counts_per_rev=0, count=np.zeros(0, dtype=np.int64))) == 3
    f = ForceBlock(0, 0, 1e-3, np.ones(5))
    assert len(f) == 5 and math.isnan(f.range_min_n) and math.isnan(f.range_max_n)
    assert PresenceSample(7, True).present and not MotorEvent(7, False).enabled


@pytest.mark.parametrize(("change", "message"), [
    ({"sample_period_s": 0.0}, "sample_period_s = 0.0 is outside the allowed range"),
    ({"sample_period_s": math.nan}, "sample_period_s = nan"),
    ({"sample_period_s": 11.0}, "outside the allowed range [1e-07, 10] s"),
    ({"first_index": -1}, "first_index = -1 must be >= 0"),
    ({"sensor": "wheel"}, "sensor = 'wheel'"),
    ({"count": np.zeros(2, dtype=np.int64)}, "roller: 2 counts for 3 speed samples"),
    ({"counts_per_rev": -1}, "counts_per_rev = -1 must be >= 0"),
])
def test_malformed_speed_blocks_raise_block_error(change: dict[str, object], message: str) -> None:
    with pytest.raises(BlockError) as info:
        _speed(**change)
    assert message in str(info.value)
    assert isinstance(info.value, ValueError)


def test_malformed_force_block_raises_block_error() -> None:
    with pytest.raises(BlockError, match="first_index = -3"):
        ForceBlock(0, -3, 1e-3, np.ones(2))
    with pytest.raises(BlockError, match="sample_period_s"):
        ForceBlock(0, 0, -1e-3, np.ones(2))
