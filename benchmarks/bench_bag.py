"""Bag layer throughput: raw write path and recording through DDS.

* ``raw_write``: BagWriter.write of pre-serialised SpeedSamples blocks (10 samples, ~250 B),
  zstd chunks of 32 KiB, indexes and CRCs, to a file in a temp dir. Median of REPEATS runs.
* ``recording_queue``: the same through rbt_bag.recording.Recording (offer from the caller's
  thread, writing in the writer thread, stamp extraction), i.e. the recorder minus DDS.
* ``dds_recording``: the recorder node records 4 topics (roller, idler, load cell, truth) from a
  publisher process at ``FACTOR`` x the cell's nominal rate. Median of REPEATS runs.

The cell's nominal message rate, from the real plant (sim_plant, paper_tester.yaml: 1 kHz sampling,
10-sample blocks) and the estimator: roller speed, idler speed, load cell (3 x 100 blocks/s) + truth
(100 blocks/s) + wheel switch (10/s) + estimate (100 blocks/s) = 510 messages/s. FACTOR 5 =
2550 messages/s, offered here as 4 block topics at 637.5 blocks/s each. Reports messages/s
written and drops (sent - written, from the publisher's count and the bag); target: 0 drops.
"""

from __future__ import annotations

import json
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for pkg in ("rbt_bag", "rbt_tools"):
    sys.path.insert(0, str(REPO / "src" / pkg))

from rbt_bag.reader import open_bag  # noqa: E402
from rbt_bag.recording import Recording  # noqa: E402
from rbt_bag.testing import SPEED, make_speed, serialize  # noqa: E402
from rbt_bag.writer import BagWriter  # noqa: E402

REPEATS = 3
N_MESSAGES = 100_000
NOMINAL_MSGS_PER_S = 3 * 100.0 + 100.0 + 10.0 + 100.0  # = 510, see the module doc
FACTOR = 5.0
DDS_DURATION_S = 4.0
FAKE = REPO / "src" / "rbt_driver" / "test" / "ros" / "fake_sensors.py"


def _payloads() -> list[bytes]:
    rng = random.Random(1)
    return [serialize(make_speed(i, rng), SPEED) for i in range(1000)]


def raw_write_rate(tmp: Path, k: int, payloads: list[bytes]) -> float:
    t0 = time.perf_counter()
    with BagWriter(tmp / f"raw{k}") as w:
        w.add_topic("/s", SPEED)
        for i in range(N_MESSAGES):
            w.write("/s", payloads[i % 1000], 1_000_000 + i * 1000, 1_000_000 + i * 1000)
    return N_MESSAGES / (time.perf_counter() - t0)


def queue_rate(tmp: Path, k: int, payloads: list[bytes]) -> tuple[float, int]:
    rec = Recording(BagWriter(tmp / f"q{k}"), queue_size=20_000)
    rec.add_topic("/s", SPEED, None)
    rec.start()
    t0 = time.perf_counter()
    for i in range(N_MESSAGES):
        rec.offer("/s", payloads[i % 1000], 1_000_000 + i * 1000)
    rec.stop()
    written = rec.counts["/s"].written
    return written / (time.perf_counter() - t0), rec.counts["/s"].dropped


def dds_recording(tmp: Path, factor: float) -> dict[str, float]:
    from rbt_tools.testing import start_node

    tmp.mkdir(parents=True, exist_ok=True)
    bag = tmp / f"dds{factor:g}"
    rate_hz = NOMINAL_MSGS_PER_S * factor / 4  # blocks/s per topic over 4 topics
    rec = start_node("rbt_driver", "recorder", ["--out", str(bag), "--regex", "^/rbt/"], log_dir=tmp)
    out = tmp / "sent.json"
    fake = subprocess.Popen(
        ["bash", "-c", f'. "{REPO}/scripts/_env.sh" && rbt_activate && exec python "{FAKE}" '
                       f'--out "{out}" --rate-hz {rate_hz} --duration-s {DDS_DURATION_S} --wait-subscribers'],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        fake.wait(timeout=120)
        rec.send(signal.SIGINT)
        rec.wait(10)
    finally:
        rec.stop()
    sent = json.loads(out.read_text())["sent"]
    with open_bag(bag) as b:
        written = b.message_count
        span = b.time_range_ns() or (0, 1)
    return {"sent": float(sum(sent.values())), "written": float(written),
            "rate": written / max(1e-9, (span[1] - span[0]) / 1e9)}


def run() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    payloads = _payloads()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        raw = [raw_write_rate(tmp, k, payloads) for k in range(REPEATS)]
        rows.append({"name": "raw_write", "value": statistics.median(raw), "unit": "msg/s",
                     "note": f"median of {REPEATS} x {N_MESSAGES} SpeedSamples(10) {len(payloads[0])} B, zstd 32 KiB"
                             f" chunks; target >= 50000; runs {[round(r) for r in raw]}"})
        q = [queue_rate(tmp, k, payloads) for k in range(REPEATS)]
        rows.append({"name": "recording_queue", "value": statistics.median(r for r, _ in q), "unit": "msg/s",
                     "note": f"written/s through offer()+writer thread (incl. close), median of {REPEATS}; "
                             f"a producer faster than the writer overflows the 20k queue: drops {[dr for _, dr in q]}"})
        runs = []
        for k in range(REPEATS):
            (tmp / "sent.json").unlink(missing_ok=True)
            runs.append(dds_recording(tmp / f"dds_run{k}", FACTOR))
        rates = [r["rate"] for r in runs]
        drops = [r["sent"] - r["written"] for r in runs]
        rows.append({"name": f"dds_recording_{FACTOR:g}x", "value": statistics.median(rates), "unit": "msg/s",
                     "note": f"median of {REPEATS}; 4 topics at {FACTOR:g} x nominal {NOMINAL_MSGS_PER_S:g} msg/s "
                             f"({NOMINAL_MSGS_PER_S * FACTOR:g} msg/s offered); runs {[round(r) for r in rates]}; "
                             f"sent {[int(r['sent']) for r in runs]}, written {[int(r['written']) for r in runs]}"})
        rows.append({"name": f"dds_recording_{FACTOR:g}x_drops", "value": statistics.median(drops),
                     "unit": "msg", "note": f"sent - written, median of {REPEATS} (runs {drops}); target 0"})
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
