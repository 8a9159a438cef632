"""rbt_tools.stamps and rbt_tools.sensor_blocks on duck-typed messages (the field names of
builtin_interfaces/Time and rbt_msgs; no ROS needed)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from rbt_common.blocks import IDLER, ROLLER
from rbt_common.errors import BlockError
from rbt_tools.sensor_blocks import force_block, motor_event, presence_sample, speed_block
from rbt_tools.stamps import set_stamp, stamp_ns, time_msg


def _header(sec: int, nanosec: int) -> SimpleNamespace:
    return SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id="")


def test_time_to_ns_and_back() -> None:
    t = SimpleNamespace(sec=3, nanosec=250)
    assert stamp_ns(t) == 3_000_000_250
    set_stamp(t, 12_000_000_001)
    assert (t.sec, t.nanosec) == (12, 1)
    made = time_msg(7_000_000_009, SimpleNamespace)
    assert (made.sec, made.nanosec) == (7, 9)


def test_speed_samples_to_block() -> None:
    msg = SimpleNamespace(header=_header(2, 5), first_index=40, sample_period=1e-3,
                          angular_velocity=[1.0, 2.0], count=[10, 12], counts_per_revolution=4096)
    b = speed_block(msg, IDLER)
    assert (b.sensor, b.stamp_ns, b.first_index, b.sample_period_s, b.counts_per_rev) == (
        IDLER, 2_000_000_005, 40, 1e-3, 4096)
    np.testing.assert_array_equal(b.omega_rad_s, [1.0, 2.0])
    np.testing.assert_array_equal(b.count, [10, 12])
    assert b.count.dtype == np.int64 and b.omega_rad_s.dtype == np.float64
    with pytest.raises(BlockError, match="sensor = 'wheel'"):
        speed_block(msg, "wheel")
    bad = SimpleNamespace(**{**vars(msg), "count": [1]})
    with pytest.raises(BlockError, match="1 counts for 2 speed samples"):
        speed_block(bad, ROLLER)


def test_force_presence_and_motor_messages_to_blocks() -> None:
    f = force_block(SimpleNamespace(header=_header(1, 0), first_index=0, sample_period=1e-3, force=[5.0],
                                    range_min=-100.0, range_max=900.0))
    assert (f.stamp_ns, f.range_min_n, f.range_max_n) == (1_000_000_000, -100.0, 900.0)
    # a message type without the range fields: NaN (the consumer's configured range applies)
    g = force_block(SimpleNamespace(header=_header(1, 0), first_index=0, sample_period=1e-3, force=[5.0]))
    assert math.isnan(g.range_min_n) and math.isnan(g.range_max_n)
    p = presence_sample(SimpleNamespace(header=_header(0, 9), present=1))
    assert p.stamp_ns == 9 and p.present is True
    m = motor_event(SimpleNamespace(header=_header(4, 0), enable=0, reason="x"))
    assert m.stamp_ns == 4_000_000_000 and m.enabled is False
