"""rbt_common.continuity: a foreign or jumping stream is flagged and never takes a live stream over."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rbt_common.continuity import GuardLimits, StreamGuard, Verdict, check

MS = 1_000_000
T = 0.001  # 1 kHz
B = 10  # samples per block


def _real(k: int, epoch_ns: int = 10**12) -> tuple[int, int]:
    """(stamp, first index) of block k of a stream stamped from its sample index."""
    return epoch_ns + k * B * MS, k * B


def _feed(g: StreamGuard, blocks: list[tuple[int, int]], n: int = B) -> tuple[StreamGuard, list[Verdict]]:
    out = []
    for stamp, first in blocks:
        g, v, _skip, _why = check(g, stamp, first, n, T)
        out.append(v)
    return g, out


def test_a_continuous_stream_a_plausible_gap_and_a_duplicate_are_accepted() -> None:
    blocks = [_real(k) for k in range(50)]
    blocks.pop(20)  # one block lost: the gap's stamps advance with the indices
    blocks.insert(30, _real(29))  # a duplicate
    blocks.insert(40, _real(12))  # a late block, 0.28 s old
    g, verdicts = _feed(StreamGuard(), blocks)
    assert set(verdicts) == {Verdict.ACCEPT} and g.foreign_blocks == 0


@pytest.mark.parametrize(("stamp_ahead_s", "reason"), [(0.0, "off the stream's time"), (10.0, "ahead of the stream")])
def test_a_second_publisher_10_s_ahead_is_foreign_and_never_takes_over(stamp_ahead_s: float, reason: str) -> None:
    # the probe of the issue: a second publisher whose indices are 10 s ahead (its stamps now, or
    # 10 s ahead as well), interleaved with the real stream
    g = StreamGuard()
    verdicts = []
    for k in range(300):  # 3 s of both streams
        g, v_real = _feed(g, [_real(k)])
        stamp, first = _real(k)
        g, v_foreign, skip, why = check(g, stamp + round(stamp_ahead_s * 1e9), first + 10_000, B, T)
        verdicts.append((v_real[0], v_foreign))
        assert skip == B and reason in why
    assert all(v == (Verdict.ACCEPT, Verdict.FOREIGN) for v in verdicts)
    assert g.foreign_blocks == 300 and g.switches == 0


def test_index_and_stamp_that_disagree_are_foreign() -> None:
    g, _ = _feed(StreamGuard(), [_real(k) for k in range(10)])
    stamp, first = _real(10)
    # a replayed bag: the next index, stamped an hour ago
    _, v, _, why = check(g, stamp - 3600 * 10**9, first, B, T)
    assert v is Verdict.FOREIGN and "off the stream's time" in why
    # another sample period
    _, v, _, why = check(g, stamp, first, B, 0.002)
    assert v is Verdict.FOREIGN and "sample period" in why
    # a stamp 60 ms off its index (the tolerance is 50 ms)
    _, v, _, _ = check(g, stamp + 60 * MS, first, B, T)
    assert v is Verdict.FOREIGN
    _, v, _, _ = check(g, stamp + 40 * MS, first, B, T)
    assert v is Verdict.ACCEPT


def test_a_restarted_sensor_is_followed_after_switch_after_s_of_silence_of_the_old_track() -> None:
    lim = GuardLimits()
    g, _ = _feed(StreamGuard(), [_real(k) for k in range(100)])
    t_end = _real(100)[0]
    # the sensor restarts: index 0 again, stamps go on
    restarted = [(t_end + k * B * MS, k * B) for k in range(40)]
    g, verdicts = _feed(g, restarted)
    need = round(lim.switch_after_s / T) // B  # 25 blocks stay dropped
    assert verdicts[:need] == [Verdict.FOREIGN] * need
    assert verdicts[need] is Verdict.SWITCH and set(verdicts[need + 1:]) == {Verdict.ACCEPT}
    assert g.switches == 1


def test_a_candidate_in_the_past_never_takes_over() -> None:
    g, _ = _feed(StreamGuard(), [_real(k) for k in range(100)])
    old = [(10**12 - 3600 * 10**9 + k * B * MS, k * B) for k in range(100)]  # a bag of an hour ago
    g, verdicts = _feed(g, old)
    assert set(verdicts) == {Verdict.FOREIGN} and g.switches == 0


@settings(max_examples=60, deadline=None)
@given(split=st.lists(st.integers(1, 40), min_size=1, max_size=30))
def test_the_switch_point_does_not_depend_on_the_block_split(split: list[int]) -> None:
    """Samples accepted from a restarted stream: the same for any split into blocks (batch == streaming)."""
    g0, _ = _feed(StreamGuard(), [_real(k) for k in range(20)])
    t0 = _real(20)[0]
    n_total = sum(split)

    def accepted(sizes: list[int]) -> list[int]:
        g, i = g0, 0
        out: list[int] = []
        for n in sizes:
            g, v, skip, _ = check(g, t0 + i * MS, i, n, T)
            if v is not Verdict.FOREIGN:
                out.extend(range(i + skip, i + n))
            i += n
        return out

    assert accepted(split) == accepted([n_total])
    need = round(GuardLimits().switch_after_s / T)
    assert accepted([n_total]) == list(range(need, n_total))
