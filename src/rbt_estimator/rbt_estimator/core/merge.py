"""Merging of contiguous input blocks (the batch path ingests each stream's runs at once)."""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from typing import cast

import numpy as np
from rbt_common.blocks import Block, ForceBlock, SpeedBlock
from rbt_common.stamps import NS_PER_S


def merge_contiguous(blocks: Iterable[Block]) -> list[Block]:
    """Per stream, merge runs of blocks that continue each other exactly (index and stamp).

    Output order: wheel-switch samples, then each stream (in order of first appearance) run by
    run. The contiguity test is vectorised over the blocks of a stream (a bag holds ~100 blocks
    per second per stream)."""
    other: list[Block] = []
    streams: dict[str, list[SpeedBlock | ForceBlock]] = {}
    for b in blocks:
        t = type(b)
        if t is SpeedBlock or (t is not ForceBlock and isinstance(b, SpeedBlock)):
            name = cast(SpeedBlock, b).sensor
        elif t is ForceBlock or isinstance(b, ForceBlock):
            name = "force"
        else:
            other.append(b)
            continue
        lst = streams.get(name)
        if lst is None:
            streams[name] = lst = []
        lst.append(cast("SpeedBlock | ForceBlock", b))
    meta: dict[str, list[tuple[int, int, int, float, int]]] = {}
    for name, lst in list(streams.items()):
        if name == "force":
            rows = [(len(x.force_n), x.first_index, x.stamp_ns, x.sample_period_s, 0)
                    for x in cast("list[ForceBlock]", lst)]
        else:
            rows = [(len(x.omega_rad_s), x.first_index, x.stamp_ns, x.sample_period_s, x.counts_per_rev)
                    for x in cast("list[SpeedBlock]", lst)]
        keep = [k for k, r in enumerate(rows) if r[0]]  # empty blocks carry nothing
        if not keep:
            del streams[name]
            continue
        if len(keep) != len(rows):
            streams[name] = [lst[k] for k in keep]
            rows = [rows[k] for k in keep]
        meta[name] = rows
    out: list[Block] = list(other)
    for name, lst in streams.items():
        speed = name != "force"
        m = meta[name]
        n = np.array([t[0] for t in m], dtype=np.int64)
        first = np.array([t[1] for t in m], dtype=np.int64)
        stamp = np.array([t[2] for t in m], dtype=np.int64)
        period = np.array([t[3] for t in m], dtype=np.float64)
        cpr = np.array([t[4] for t in m], dtype=np.int64)
        # same rule as a block-by-block check: same key, index and stamp continue the previous block
        # (the expected stamp is rounded half to even like Python's round)
        expect = stamp[:-1] + np.rint((n[:-1] * period[:-1]) * NS_PER_S).astype(np.int64)
        cont = ((period[1:] == period[:-1]) & (cpr[1:] == cpr[:-1]) & (first[1:] == first[:-1] + n[:-1])
                & (stamp[1:] == expect))
        starts = [0, *(np.flatnonzero(~cont) + 1).tolist(), len(lst)]
        for s0, s1 in itertools.pairwise(starts):
            g0 = lst[s0]
            if s1 - s0 == 1:
                out.append(g0)
            elif speed:
                sb = cast("list[SpeedBlock]", lst[s0:s1])
                assert isinstance(g0, SpeedBlock)
                out.append(SpeedBlock(g0.sensor, g0.stamp_ns, g0.first_index, g0.sample_period_s,
                                      np.concatenate([x.omega_rad_s for x in sb]),
                                      np.concatenate([x.count for x in sb]).astype(np.int64), g0.counts_per_rev))
            else:
                fb = cast("list[ForceBlock]", lst[s0:s1])
                out.append(ForceBlock(g0.stamp_ns, g0.first_index, g0.sample_period_s,
                                      np.concatenate([x.force_n for x in fb]), fb[0].range_min_n, fb[0].range_max_n))
    return out
