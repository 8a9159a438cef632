"""``recover``: rebuild a valid bag from a damaged one (after SIGKILL, power loss, full disk).

    ros2 run rbt_driver recover DAMAGED_BAG_OR_MCAP --out BAG [--force]

Reads every record that reached the disk intact (chunk CRCs checked), stops at the first damaged
one, and writes a new finished bag (metadata.yaml version 8, summary, indexes). The damaged input
is left untouched. Prints what was recovered and how many bytes were lost. An input without a
single complete message (random bytes, an empty file, a file cut inside its first chunk) is
nothing to recover: no bag is written and the exit code is 1. The new bag is written next to
``--out`` and moved into place when complete; an existing ``--out`` is refused unless
``--force`` (which replaces a previous bag as a whole). Exit codes: 0 success, 1 bag error
(unreadable input, nothing to recover, output exists without ``--force`` or cannot be written),
2 usage error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rbt_bag.errors import BagError
from rbt_bag.recover import RecoveryReport, recover
from rbt_common.errors import OutputError
from rbt_common.outputs import staged_output


class NothingRecoveredError(Exception):
    """The input holds no complete message: there is no bag to write."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="recover", description=__doc__.split("\n\n")[0])
    p.add_argument("damaged", type=Path, metavar="DAMAGED_BAG_OR_MCAP",
                   help="damaged bag directory or .mcap file (read only)")
    p.add_argument("--out", type=Path, required=True, metavar="BAG",
                   help="new bag directory (an existing one is refused unless --force)")
    p.add_argument("--force", action="store_true", help="replace an existing bag --out as a whole")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    return p


def _why_nothing(report: RecoveryReport) -> str:
    reasons = [f"{f.path.name}: {f.stop_reason or 'no message records'}" for f in report.files]
    return "; ".join(reasons) if reasons else "no file"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with staged_output(args.out, force=args.force, kind="bag", inputs=[args.damaged]) as out:
            report = recover(args.damaged, out)
            if report.messages == 0:  # raised inside: the empty bag is never moved into place
                raise NothingRecoveredError(f"{args.damaged}: nothing to recover, no complete message "
                                            f"({_why_nothing(report)}); no bag written")
    except (BagError, OutputError, NothingRecoveredError) as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 1
    report.out = args.out
    if not args.quiet:
        print(report.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
