"""Benchmark runner: runs every registered benchmark module and prints one table.

    scripts/bench.sh [--only NAME ...] [--json FILE]

Each module ``benchmarks/bench_<topic>.py`` exposes ``run() -> list[dict]`` with rows
``{"name", "value", "unit", "note"}``. Figures are medians of several runs where the module says
so; ratios are preferred to absolute times because machines are noisy.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent


def discover() -> list[str]:
    return sorted(p.stem for p in HERE.glob("bench_*.py"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="*", default=None, help="module names (e.g. bench_graph)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    rows: list[dict[str, object]] = []
    failed = False
    for name in discover():
        if args.only and name not in args.only:
            continue
        t0 = time.monotonic()
        try:
            module = importlib.import_module(name)
            for row in module.run():
                rows.append({"bench": name, **row})
        except Exception:
            failed = True
            rows.append(
                {"bench": name, "name": "ERROR", "value": "", "unit": "", "note": traceback.format_exc(limit=2)}
            )
        print(f"[bench] {name} done in {time.monotonic() - t0:.1f} s", file=sys.stderr)
    widths = [
        max(
            len(str(r.get(k, "")))
            for r in [*rows, {"bench": "bench", "name": "name", "value": "value", "unit": "unit"}]
        )
        for k in ("bench", "name", "value", "unit")
    ]
    header = ("bench", "name", "value", "unit", "note")
    print("  ".join(h.ljust(w) for h, w in zip(header[:4], widths, strict=True)) + "  note")
    print("  ".join("-" * w for w in widths) + "  ----")
    for r in rows:
        value = r.get("value", "")
        if isinstance(value, float):
            value = f"{value:.4g}"
        cells = [str(r.get("bench", "")), str(r.get("name", "")), str(value), str(r.get("unit", ""))]
        print("  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + "  " + str(r.get("note", "")))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=str))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
