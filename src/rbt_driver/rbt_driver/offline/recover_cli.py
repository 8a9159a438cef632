"""``recover``: rebuild a valid bag from a damaged one (after SIGKILL, power loss, full disk).

    ros2 run rbt_driver recover DAMAGED_BAG_OR_MCAP --out BAG

Reads every record that reached the disk intact (chunk CRCs checked), stops at the first damaged
one, and writes a new finished bag (metadata.yaml version 8, summary, indexes). The damaged input
is left untouched. Prints what was recovered and how many bytes were lost. Exit codes: 0 success,
1 bag error (unreadable input, output exists or cannot be written), 2 usage error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rbt_bag.errors import BagError
from rbt_bag.recover import recover


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="recover", description=__doc__.split("\n\n")[0])
    p.add_argument("damaged", type=Path, metavar="DAMAGED_BAG_OR_MCAP",
                   help="damaged bag directory or .mcap file (read only)")
    p.add_argument("--out", type=Path, required=True, metavar="BAG", help="new bag directory (must not exist)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        report = recover(args.damaged, args.out)
    except BagError as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(report.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
