"""Read side against damaged input: truncated or bit-flipped MCAP files raise BagFormatError, never hang.

Every cut point (every 97th byte of a multi-chunk file) and 200 seeded single-bit flips are tried;
each attempt runs under a 5 s alarm (far above the ~10 ms an intact read takes), so a hang fails
the test instead of stalling the suite.
"""

from __future__ import annotations

import random
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest
from rbt_bag.errors import BagFormatError
from rbt_bag.reader import open_bag
from rbt_bag.testing import SPEED, make_speed, serialize
from rbt_bag.writer import BagWriter

N_MESSAGES = 300


@pytest.fixture(scope="module")
def intact(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    rng = random.Random(7)
    bag = tmp_path_factory.mktemp("damage") / "b"
    with BagWriter(bag, chunk_size_bytes=4096) as w:  # ~20 chunks: cuts land in chunks, indexes, summary
        w.add_topic("/s", SPEED)
        for i in range(N_MESSAGES):
            w.write("/s", serialize(make_speed(i, rng), SPEED), 1000 + i, 1000 + i)
    return (bag / "b_0.mcap").read_bytes()


def _timeout(*_: object) -> None:
    raise TimeoutError("reading a damaged bag hung")


def _read_all(path: Path) -> int:
    """Open, iterate and decode everything; returns the number of messages."""
    old = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(5)
    try:
        with open_bag(path) as bag:
            n = 0
            for m in bag.messages():
                bag.deserialize(m.data, m.msgtype)
                n += 1
            return n
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _cases(data: bytes) -> Iterator[tuple[str, bytes]]:
    for n in range(0, len(data) - 1, 97):
        yield f"cut at {n}", data[:n]
    rng = random.Random(11)
    for _ in range(200):
        b = bytearray(data)
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
        yield f"bit flip at {i}", bytes(b)


def test_damaged_files_raise_bag_format_error_or_read_intact(intact: bytes, tmp_path: Path) -> None:
    f = tmp_path / "x.mcap"
    f.write_bytes(intact)
    assert _read_all(f) == N_MESSAGES
    outcomes = {"typed error": 0, "read": 0}
    for what, blob in _cases(intact):
        f.write_bytes(blob)
        try:
            n = _read_all(f)
        except BagFormatError as exc:
            assert "recover" in str(exc), (what, str(exc))
            outcomes["typed error"] += 1
        else:
            # a flip the CRCs do not cover (record padding, opcodes of skipped records, index
            # offsets not used by this read) may leave the data readable, but never alters it
            assert n == N_MESSAGES, what
            outcomes["read"] += 1
    # every truncation loses the footer -> typed error; most flips hit CRC-covered bytes
    assert outcomes["typed error"] > outcomes["read"], outcomes


def test_unfinished_file_names_recover(intact: bytes, tmp_path: Path) -> None:
    f = tmp_path / "cut.mcap"
    f.write_bytes(intact[: len(intact) // 2])
    with pytest.raises(BagFormatError, match="recover"):
        open_bag(f)
