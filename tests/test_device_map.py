"""docs/device.md is the register map's contract: its tables and rbt_common.plc_map (used by the
device node and the PLC emulator) name the same addresses, sizes, bits and codes."""

from __future__ import annotations

import re
from pathlib import Path

from rbt_common.plc_map import REG, SLOT_REGS, CommandBits, PlcState, SampleStatus, TripReason

from rbt_common import plc_map

DOC = Path(__file__).resolve().parents[1] / "docs" / "device.md"


def _section(title: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    start = text.index(f"### {title}")
    end = text.find("\n### ", start + 1)
    end2 = text.find("\n## ", start + 1)
    ends = [e for e in (end, end2) if e > 0]
    return text[start:min(ends)]


def _rows(title: str) -> dict[str, tuple[int, int]]:
    """name -> (first address or offset, register count) of a register table."""
    out = {}
    for m in re.finditer(r"^\| \+?(\d+)(?:–\+?(\d+))? \| `(\w+)` \|", _section(title), flags=re.MULTILINE):
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) else a
        out[m.group(3)] = (a, b - a + 1)
    return out


def test_identity_status_and_command_addresses() -> None:
    rows = {**_rows("Identity (read-only)"), **_rows("Status (read-only)"), **_rows("Command (written by the owner)")}
    assert rows, "no register rows found in docs/device.md"
    expected = {name: getattr(REG, name) for name in dir(REG) if name.isupper()}
    assert {k: v[0] for k, v in rows.items()} == expected
    # 32-bit values take two registers
    for name in ("MAGIC", "SAMPLE_RATE_MHZ", "ROLLER_CPR", "IDLER_CPR", "BOOT_ID", "NEWEST_SEQ"):
        assert rows[name][1] == 2, name
    assert plc_map.HEADER_REGS == 32 and plc_map.COMMAND_REGS == 3


def test_ring_slot_layout() -> None:
    rows = _rows("Ring buffer (read-only)")
    assert rows == {"SEQ_TAG": (0, 1), "STATUS": (1, 1), "ROLLER_COUNT": (2, 2), "IDLER_COUNT": (4, 2),
                    "LOAD_CELL_RAW": (6, 2)}
    assert sum(n for _, n in rows.values()) == SLOT_REGS
    # the layout the code writes: tag, status, three int32
    assert plc_map.encode_slot(1, 2, 3, 4, 5) == [1, 2, 0, 3, 0, 4, 0, 5]


def _bits(text: str) -> dict[str, int]:
    return {name: int(bit) for bit, name in re.findall(r"(?:bit )?(\d+) ([A-Z_]{4,})", text)}


def test_bit_and_code_definitions() -> None:
    status = _section("Status (read-only)")
    plc_row = next(line for line in status.splitlines() if "`PLC_STATE`" in line)
    assert _bits(plc_row) == {f.name: f.value.bit_length() - 1 for f in PlcState}
    command = next(line for line in _section("Command (written by the owner)").splitlines() if "`COMMAND`" in line)
    assert _bits(command) == {f.name: f.value.bit_length() - 1 for f in CommandBits}
    ring = _section("Ring buffer (read-only)")
    per_sample = ring[ring.index("Per-sample status bits"):]
    assert _bits(per_sample.replace("\n", " ")) == {f.name: f.value.bit_length() - 1 for f in SampleStatus}
    trip = next(line for line in status.splitlines() if "`TRIP_REASON`" in line)
    codes = dict(re.findall(r"(\d+) ([a-z][a-z -/]+?)(?:,|\s\|)", trip))
    assert sorted(int(c) for c in codes) == [r.value for r in TripReason]


def test_magic_and_version() -> None:
    ident = _section("Identity (read-only)")
    assert "`0x5242 0x5431`" in ident and plc_map.MAGIC == (0x5242, 0x5431)
    assert re.search(rf"Map version {plc_map.MAP_VERSION}\.", DOC.read_text(encoding="utf-8"))
