"""Cross-process DDS throughput of SpeedSamples blocks (block sizes 1, 10, 100).

Two processes (``throughput pub`` / ``throughput sub`` of rbt_tools, started through
scripts/ros2run.sh like every node) exchange blocks on the sensor QoS (reliable, transient local,
keep_last 100). The publisher runs as fast as it can for a few seconds; blocks/s and samples/s are
what the subscriber received, loss = 1 - received/sent. Median of REPEATS runs per block size.
Also at fixed rates, including the cell's nominal one (1 kHz sampling: 100 blocks/s of 10
samples), to show where loss begins and the headroom.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src" / "rbt_tools"))

from rbt_tools.testing import start_node  # noqa: E402

REPEATS = 3
# (block size, blocks/s; 0 = as fast as the publisher can). 100 blocks/s of 10 samples is the
# cell's nominal rate per sensor (1 kHz); the fixed rates find where loss begins.
CONFIGS = (
    (1, 0.0),
    (10, 0.0),
    (100, 0.0),
    (1, 1000.0),
    (1, 3000.0),
    (10, 100.0),
    (10, 1000.0),
    (10, 3000.0),
    (100, 1000.0),
)
DURATION_S = 3.0


def _one(block_size: int, rate_hz: float, log_dir: Path) -> dict[str, float]:
    out = log_dir / f"sub_{block_size}_{rate_hz}.json"
    sub = start_node(
        "rbt_tools", "throughput", ["sub", "--out", str(out), "--idle-s", "1.5"], log_dir=log_dir, name="sub"
    )
    pub = start_node(
        "rbt_tools",
        "throughput",
        ["pub", "--block-size", str(block_size), "--duration-s", str(DURATION_S), "--rate-hz", str(rate_hz)],
        log_dir=log_dir,
        name="pub",
    )
    try:
        if pub.wait(60.0) is None or sub.wait(30.0) is None:
            raise RuntimeError(f"benchmark processes hung; logs in {log_dir}")
    finally:
        pub.stop()
        sub.stop()
    sent = json.loads(pub.log().strip().splitlines()[-1])
    got = json.loads(out.read_text())
    received = got["received_blocks"]
    return {
        "blocks_per_s": received / sent["elapsed_s"],
        "samples_per_s": received * block_size / sent["elapsed_s"],
        "loss": 1.0 - received / sent["sent_blocks"],
        "latency_p99_ms": got["latency_p99_s"] * 1e3,
    }


def run() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for block_size, rate in CONFIGS:
            runs = [_one(block_size, rate, Path(tmp) / f"{block_size}_{rate}_{i}") for i in range(REPEATS)]
            label = f"SpeedSamples block={block_size} " + ("max rate" if rate == 0 else f"{rate:g} blocks/s")
            for key, unit in (
                ("blocks_per_s", "blocks/s"),
                ("samples_per_s", "samples/s"),
                ("loss", "fraction"),
                ("latency_p99_ms", "ms"),
            ):
                values = [r[key] for r in runs]
                rows.append(
                    {
                        "name": f"{label}: {key}",
                        "value": statistics.median(values),
                        "unit": unit,
                        "note": f"median of {REPEATS} x {DURATION_S:g} s; runs {', '.join(f'{v:.4g}' for v in values)}",
                    }
                )
    return rows
