"""Ring cursor (speculative reads classified by sequence tags), uint32 unwrapping, the sample clock
and the raw-value scaling of the device node. Expected values follow from the definitions in
docs/device.md (slot s mod N holds sample s with tag s mod 65536) and the scaling formulas."""

from __future__ import annotations

import math

import pytest
from rbt_common.plc_map import MAP_VERSION, Identity, Slot
from rbt_driver.core.ring import RingCursor, SampleClock, Verdict, unwrap_u32
from rbt_driver.core.scaling import EncoderChannel, LoadCellChannel

N = 64


def ident(n: int = N) -> Identity:
    return Identity(map_version=MAP_VERSION, ring_slots=n, slot_regs=8, ring_base=100, sample_rate_mhz=1_000_000,
                    roller_cpr=4096, idler_cpr=4096, boot_id=1, heartbeat_timeout_ms=80, owner_timeout_ms=1000)


def slot(seq: int) -> Slot:
    return Slot(seq % 65536, 0x7, seq, seq, seq)


def test_unwrap_u32() -> None:
    assert unwrap_u32(5, 2**32 + 3) == 2**32 + 5
    assert unwrap_u32(2**32 - 2, 2**32 + 3) == 2**32 - 2
    assert unwrap_u32(2**32 - 1, -1) == -1  # "no sample yet" before the first sync


def test_first_sync_starts_with_the_next_sample_and_reads_to_the_ring_end() -> None:
    c = RingCursor(ident(), samples_per_read=15)
    assert c.sync(2**32 - 1) == (0, True)  # a PLC with no sample yet: start at 0
    assert c.next_seq == 0
    c = RingCursor(ident(), samples_per_read=15)
    c.sync(100)
    assert c.next_seq == 101
    # slot 101 mod 64 = 37: 15 slots from register 100 + 37 * 8
    assert c.plan() == (100 + 37 * 8, 15)
    c.next_seq = 64 * 5 + 60  # 4 slots before the ring's end: the read stops there
    assert c.plan() == (100 + 60 * 8, 4)


def test_speculative_read_classification() -> None:
    c = RingCursor(ident(), samples_per_read=6)
    c.sync(9)  # next 10
    # 10..12 written; slot of 13 still holds 13 - 64 (one lap older): caught up
    r = c.accept([slot(10), slot(11), slot(12), slot(13 - N), slot(14 - N), slot(15 - N)])
    assert [s for s, _ in r.samples] == [10, 11, 12] and r.verdict is Verdict.CAUGHT_UP and c.next_seq == 13
    r = c.accept([slot(13), slot(14), slot(15), slot(16), slot(17), slot(18)])
    assert r.verdict is Verdict.MORE and c.next_seq == 19
    # the PLC overwrote slot 19 with sample 19 + 64: neither new nor one lap old
    r = c.accept([slot(19 + N), slot(20 + N)])
    assert r.verdict is Verdict.ANOMALY and r.anomaly_seq == 19 and r.samples == []


def test_overrun_skips_to_the_oldest_safe_sample_and_counts_exactly() -> None:
    c = RingCursor(ident(), samples_per_read=15)
    c.sync(99)  # next 100
    lost, ok = c.sync(100 + 200)  # the PLC is 200 samples ahead of a 64-slot ring
    margin = N // 16
    assert ok and c.next_seq == 300 - N + 1 + margin
    assert lost == 300 - N + 1 + margin - 100 and c.missing_total == lost
    assert c.sync(c.next_seq + 3) == (0, True)  # within the ring: nothing lost
    assert c.sync(c.next_seq - 5)[1] is False  # the PLC went back: not consistent


def test_corrupt_slot_skip() -> None:
    c = RingCursor(ident(), samples_per_read=15)
    c.sync(9)
    c.skip()
    assert c.next_seq == 11 and c.missing_total == 1


def test_sample_clock_anchor_is_the_lower_envelope() -> None:
    clk = SampleClock(1e-3, window_s=2.0, tolerance_s=2e-4)
    t0 = 1_000_000_000_000
    clk.observe(100, t0 + 100 * 10**6 + 3_000_000)  # received 3 ms late
    assert clk.stamp_ns(100) == t0 + 100 * 10**6 + 3_000_000
    clk.observe(110, t0 + 110 * 10**6 + 500_000)  # a read with less latency lowers the anchor
    assert clk.stamp_ns(0) == t0 + 500_000
    clk.observe(120, t0 + 120 * 10**6 + 9_000_000)  # a late read changes nothing
    assert clk.stamp_ns(0) == t0 + 500_000
    assert clk.stamp_ns(1) - clk.stamp_ns(0) == 10**6


def test_sample_clock_follows_a_slow_device_clock_by_slewing() -> None:
    # the device's 1 kHz runs 100 ppm slow: sample i is taken at i * 1.0001 ms of host time, read
    # 0.1 ms later; after 60 s the stamps lag by 6 ms without correction
    clk = SampleClock(1e-3, slew_ppm=200.0, window_s=2.0, tolerance_s=2e-4)
    for i in range(0, 60_000, 10):
        clk.observe(i, round(i * 1.0001e6) + 100_000)
    true_last = round(59_990 * 1.0001e6)
    err = clk.stamp_ns(59_990) - true_last
    # never later than the reception (0.1 ms after the sample); behind by at most the tolerance
    # (0.2 ms) plus two windows of drift (100 ppm x 2 s = 0.2 ms each: the window minimum is its
    # oldest read, and the correction comes at the window's end) -- uncorrected it would be -6 ms
    assert -(200_000 + 2 * 200_000) <= err <= 100_000
    assert clk.slewed_ns > 5_000_000


def test_sample_clock_follows_a_fast_device_clock_by_steps_back() -> None:
    clk = SampleClock(1e-3)
    for i in range(0, 30_000, 10):  # 100 ppm fast: never stamped after its reception
        recv = round(i * 0.9999e6) + 100_000
        clk.observe(i, recv)
        assert clk.stamp_ns(i) <= recv
    assert clk.stepped_back_ns > 0


def test_encoder_channel() -> None:
    ch = EncoderChannel(4096, 1e-3, max_speed_rad_s=1000.0)
    assert ch.max_counts_per_sample == pytest.approx(1000.0 * 4096 * 1e-3 / (2 * math.pi))
    assert ch.process(10, 2**31 - 2) == (2**31 - 2, 0.0)  # the first sample reports 0 rad/s
    # the int32 counter wraps: +5 counts
    c, w = ch.process(11, -(2**31) + 3)  # type: ignore[misc]
    assert c == 2**31 + 3 and w == pytest.approx(5 * 2 * math.pi / (4096 * 1e-3))
    # across a gap of 3 samples: the mean speed
    c, w = ch.process(14, -(2**31) + 3 + 30)  # type: ignore[misc]
    assert c == 2**31 + 33 and w == pytest.approx(30 * 2 * math.pi / (4096 * 3e-3))
    # 10^6 counts in one sample (> 652 allowed): garbage, twice; the third time a new baseline
    assert ch.process(15, 10**6) is None and ch.process(16, 10**6 + 3) is None
    assert ch.process(17, 10**6 + 6) == (2**31 + 33, 0.0)  # the count continues, speed 0 restarts
    assert ch.process(18, 10**6 + 9) == (2**31 + 36, pytest.approx(3 * 2 * math.pi / (4096 * 1e-3)))
    assert ch.rejected == 3 and ch.rebaselines == 1


def test_load_cell_channel() -> None:
    lc = LoadCellChannel(0.1, 8000, (-2500.0, 2500.0))
    assert lc.process(8000 + 12345, False) == pytest.approx(1234.5, abs=1e-9)
    assert lc.process(8000 - 5, False) == pytest.approx(-0.5, abs=1e-9)
    assert lc.process(8000 + 1, True) == 2500.0  # over-range flagged: the bound on its side
    assert lc.process(8000 - 1, True) == -2500.0
    assert lc.process(8000 + 25_010, False) == 2500.0  # 1 N beyond: saturated, clipped
    assert lc.process(8000 + 30_001, False) is None  # > 10 % of the span beyond: garbage
    assert lc.rejected == 1 and lc.saturated == 3
    inverted = LoadCellChannel(-0.1, 0, (-2500.0, 2500.0))
    assert inverted.process(100, False) == pytest.approx(-10.0, abs=1e-9)
