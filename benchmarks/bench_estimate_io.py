"""`estimate` against the bag reading it cannot avoid: a 60 s bag of the cell's sensor topics.

The bag: `simulate` (paper_100 stretched to 60 s, no sim/truth: the estimator's inputs only,
roller + idler + load cell at 100 blocks/s of 10 samples, the wheel switch at 10/s = 18600
messages, 60000 estimator samples). Rows, medians of RUNS runs in this process:

* ``rosbags read + deserialize``: rosbags' AnyReader over the whole bag, every message decoded
  with the types built from the bag's schemas (the reference: what reading the bag costs at least).
* ``estimate end to end``: `estimate IN --out OUT --cell F --calibration F` (main() in process,
  no interpreter start-up): open and read the bag, decode, the estimator core, encode the
  estimates, copy every record into the new bag with the estimates, close it.
* ``estimate / rosbags``: their ratio; target <= 2.
* ``estimate core``: run_batch + reestimate (causal filter, zero-phase smoother, outputs) on the
  bag's input blocks as `estimate` calls them, no bag I/O; target >= 1 M samples/s.
* ``estimate input path`` / ``estimate output path``: the CLI's bag reading (open, one rosbags pass,
  column-wise decode, blocks) and writing (estimate encoding, copy, close) alone, for diagnosis.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("rbt_common", "rbt_bag", "rbt_sim_plant", "rbt_estimator", "rbt_tools"):
    if str(ROOT / "src" / _pkg) not in sys.path:
        sys.path.append(str(ROOT / "src" / _pkg))

RUNS = 5
DURATION_S = 60.0
CELL = ROOT / "src/rbt_common/config/cells/paper_tester.yaml"


def _median(f: Callable[[], Any], runs: int = RUNS) -> tuple[float, list[float]]:
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), ts


def _make_bag(tmp: Path) -> Path:
    import yaml
    from rbt_sim_plant.offline import simulate_cli

    doc = yaml.safe_load((ROOT / "src/rbt_sim_plant/scenarios/paper_100.yaml").read_text())
    doc["scenario"]["duration_s"] = DURATION_S
    doc["scenario"]["name"] = "paper_100_60s"
    scen = tmp / "paper_100_60s.yaml"
    scen.write_text(yaml.safe_dump(doc))
    bag = tmp / "in_bag"
    with contextlib.redirect_stdout(io.StringIO()):
        rc = simulate_cli.main(["--scenario", str(scen), "--out", str(bag), "--no-truth"])
    if rc != 0:
        raise RuntimeError(f"simulate exited {rc}")
    return bag


def _forget(estimate_cli: Any) -> None:
    """Close and forget the input bags `estimate` keeps for the rest of a run."""
    for key in list(estimate_cli._INPUTS):
        estimate_cli._drop_input(key)


def _rosbags_read(bag: Path) -> int:
    from rosbags.highlevel import AnyReader

    n = 0
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return n


def run() -> list[dict[str, object]]:
    from rbt_estimator.core.estimator import reestimate, run_batch
    from rbt_estimator.core.store import save_calibration
    from rbt_estimator.core.types import CalibrationRecord
    from rbt_estimator.offline import estimate_cli

    rows: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bag = _make_bag(tmp)
        n_msgs = _rosbags_read(bag)  # warm-up: rosbags' generated (de)serializers
        cal = tmp / "cal.json"
        save_calibration(CalibrationRecord(3.825, 0.002, 1000, 0.1, "integral-ls", True, "bench", 0, "bench", ""),
                         cal)
        out = tmp / "out_bag"
        args = [str(bag), "--out", str(out), "--cell", str(CELL), "--calibration", str(cal)]

        def estimate() -> None:
            shutil.rmtree(out, ignore_errors=True)
            _forget(estimate_cli)  # nothing read before: the run reads the bag itself
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
                rc = estimate_cli.main(args)
            if rc != 0:
                raise RuntimeError(f"estimate exited {rc}: {err.getvalue()}")

        estimate()  # warm-up
        # interleaved pairs: a machine shared with others drifts between blocks of runs
        ref_runs, cli_runs, ref_cpu, cli_cpu = [], [], [], []
        for _ in range(RUNS):
            for f, wall, cpu in ((lambda: _rosbags_read(bag), ref_runs, ref_cpu), (estimate, cli_runs, cli_cpu)):
                c0, w0 = time.process_time(), time.perf_counter()
                f()
                wall.append(time.perf_counter() - w0)
                cpu.append(time.process_time() - c0)
        t_ref, t_cli = statistics.median(ref_runs), statistics.median(cli_runs)
        ratio = statistics.median(c / r for c, r in zip(cli_runs, ref_runs, strict=True))
        ratio_cpu = statistics.median(c / r for c, r in zip(cli_cpu, ref_cpu, strict=True))

        config, _src = estimate_cli.resolve_cell(str(CELL), str(bag))
        _forget(estimate_cli)
        t_in, _ = _median(lambda: (_forget(estimate_cli), estimate_cli.read_inputs(str(bag))))
        blocks = estimate_cli.read_inputs(str(bag))
        n_samples = sum(len(b.omega_rad_s) for b in blocks if getattr(b, "sensor", None) == "roller")

        def core() -> Any:
            return reestimate(config, run_batch(config, blocks), 3.825, zero_phase=True)

        est = core()
        t_core, core_runs = _median(core)

        record = CalibrationRecord(3.825, 0.002, 1000, 0.1, "integral-ls", True, "bench", 0, "bench", "")

        def output() -> None:
            shutil.rmtree(out, ignore_errors=True)
            estimate_cli.write_output(str(bag), str(out), est, record, 10)

        t_out, _ = _median(output)

    def ms(ts: list[float]) -> str:
        return "[" + ", ".join(f"{1e3 * t:.0f}" for t in ts) + "] ms"

    what = f"{DURATION_S:g} s simulate bag, {n_msgs} messages, {n_samples} samples"
    rows.append({"name": "rosbags read + deserialize", "value": round(t_ref, 4), "unit": "s",
                 "note": f"median of {RUNS}, AnyReader + deserialize of every message; {what}; runs {ms(ref_runs)}"})
    rows.append({"name": "estimate end to end", "value": round(t_cli, 4), "unit": "s",
                 "note": f"median of {RUNS}, main() in process (--cell, --calibration): read, decode, core, "
                         f"encode, copy, close; {n_samples / t_cli / 1e6:.2f} M samples/s; runs {ms(cli_runs)}"})
    rows.append({"name": "estimate / rosbags", "value": round(ratio, 2), "unit": "x",
                 "note": f"wall time, median over {RUNS} interleaved pairs (ratio of the medians {t_cli / t_ref:.2f}); "
                         "target <= 2"})
    rows.append({"name": "estimate / rosbags, CPU time", "value": round(ratio_cpu, 2), "unit": "x",
                 "note": f"process CPU time of the same pairs (less sensitive to other load on the machine): "
                         f"rosbags {ms(ref_cpu)}, estimate {ms(cli_cpu)}"})
    rows.append({"name": "estimate core (run_batch + reestimate)", "value": round(n_samples / t_core / 1e6, 2),
                 "unit": "M samples/s", "note": f"median of {RUNS} on the bag's {len(blocks)} input blocks, no bag "
                                                f"I/O; target >= 1; runs {ms(core_runs)}"})
    rows.append({"name": "estimate input path", "value": round(t_in, 4), "unit": "s",
                 "note": f"median of {RUNS}: open, one rosbags pass over the sensor topics, column-wise "
                         "decode, blocks"})
    rows.append({"name": "estimate output path", "value": round(t_out, 4), "unit": "s",
                 "note": f"median of {RUNS}: open, estimates cut + encoded column-wise, every record copied, "
                         "close (metadata, fsync)"})
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
