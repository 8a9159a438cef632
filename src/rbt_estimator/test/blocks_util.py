"""Build core input blocks from arrays (tests only)."""

from __future__ import annotations

from typing import Any

import numpy as np
from rbt_estimator.core.types import ForceBlock, SpeedBlock


def make_blocks(o: dict[str, Any], block: int = 10, dt: float = 1e-3, cpr: int = 4096,
                t0_ns: int = 1_000_000_000) -> list[Any]:
    """Interleaved roller, idler, load-cell blocks of `block` samples."""
    n = len(o["count"])
    out: list[Any] = []
    for a in range(0, n, block):
        st = t0_ns + round(a * dt * 1e9)
        b = slice(a, a + block)
        out.append(SpeedBlock("roller", st, a, dt, np.asarray(o["wr"][b], float), o["count"][b], cpr))
        out.append(SpeedBlock("idler", st, a, dt, np.asarray(o["wid"][b], float), o["count_id"][b], cpr))
        out.append(ForceBlock(st, a, dt, np.asarray(o["fl_meas"][b], float)))
    return out
