"""The register map's value encodings (docs/device.md): 32-bit values high word first, two's
complement for signed ones, slots of 8 registers, the identity block. Reference values are the
encodings written out by hand from the definition, not produced by the code."""

from __future__ import annotations

import pytest
from rbt_common.plc_map import (
    MAGIC,
    MAP_VERSION,
    SLOT_REGS,
    Identity,
    Slot,
    Status,
    decode_slots,
    encode_slot,
    i32_from_regs,
    regs_from_i32,
    regs_from_u32,
    u32_from_regs,
)


@pytest.mark.parametrize(("value", "regs"), [
    (0, [0, 0]), (1, [0, 1]), (65536, [1, 0]), (-1, [0xFFFF, 0xFFFF]), (-65536, [0xFFFF, 0]),
    (2**31 - 1, [0x7FFF, 0xFFFF]), (-(2**31), [0x8000, 0]), (123456789, [0x075B, 0xCD15]),
])
def test_signed_32_bit_values_high_word_first(value: int, regs: list[int]) -> None:
    assert regs_from_i32(value) == regs
    assert i32_from_regs(*regs) == value


def test_unsigned_32_bit_values() -> None:
    assert regs_from_u32(1_000_000) == [0x000F, 0x4240]  # 1 kHz in mHz
    assert u32_from_regs(0xFFFF, 0xFFFF) == 2**32 - 1
    assert regs_from_u32(2**32 + 5) == [0, 5]  # wraps like the PLC's counter


def test_a_value_outside_int32_is_refused() -> None:
    with pytest.raises(ValueError, match="signed 32-bit"):
        regs_from_i32(2**31)


def test_slot_layout() -> None:
    # sample 70000 (tag 70000 - 65536 = 4464), status 0x0207, counts 5 and -2, ADC 8000 + 12345
    regs = encode_slot(70000, 0x0207, 5, -2, 20345)
    assert regs == [4464, 0x0207, 0, 5, 0xFFFF, 0xFFFE, 0, 20345]
    assert len(regs) == SLOT_REGS
    assert decode_slots(regs + regs) == [Slot(4464, 0x0207, 5, -2, 20345)] * 2
    # a PLC counter past int32 wraps: 2^31 reads as -2^31
    assert decode_slots(encode_slot(0, 0, 2**31, 0, 0))[0].roller_count == -(2**31)
    with pytest.raises(ValueError, match="whole number"):
        decode_slots(regs[:7])


def _identity(**changes: int) -> Identity:
    values = dict(map_version=MAP_VERSION, ring_slots=1024, slot_regs=8, ring_base=100, sample_rate_mhz=1_000_000,
                  roller_cpr=4096, idler_cpr=2048, boot_id=0xDEADBEEF, heartbeat_timeout_ms=80, owner_timeout_ms=1000)
    values.update(changes)
    return Identity(**values)  # type: ignore[arg-type]


def test_identity_registers() -> None:
    ident = _identity()
    regs = ident.to_registers()
    assert regs == [MAGIC[0], MAGIC[1], 1, 1024, 8, 100, 0x000F, 0x4240, 0, 4096, 0, 2048, 0xDEAD, 0xBEEF, 80, 1000]
    assert Identity.from_registers(regs) == ident
    assert ident.sample_rate_hz == 1000.0
    assert ident.problems() == []
    assert ident.slot_address(1025) == 100 + 1 * 8  # slot 1025 mod 1024


@pytest.mark.parametrize(("changes", "words"), [
    ({"map_version": 2}, "version 2"), ({"ring_slots": 1000}, "power of two"), ({"slot_regs": 6}, "slot size"),
    ({"ring_base": 10}, "ring base"), ({"ring_base": 60000}, "ring base"), ({"sample_rate_mhz": 0}, "sample rate"),
])
def test_identity_problems_are_named(changes: dict[str, int], words: str) -> None:
    problems = _identity(**changes).problems()
    assert any(words in p for p in problems), problems


def test_foreign_device_is_recognised_by_its_magic() -> None:
    regs = _identity().to_registers()
    regs[0] = 0
    assert "magic" in Identity.from_registers(regs).problems()[0]


def test_status_registers() -> None:
    regs = [0x0001, 0x0002, 0x0207, 2, 99, 3, 0x0070] + [0] * 9
    st = Status.from_registers(regs)
    assert (st.newest_seq, int(st.plc_state), st.trip_reason, st.heartbeat_echo, st.rejected_writes,
            int(st.inputs)) == (65538, 0x0207, 2, 99, 3, 0x0070)
    assert st.to_registers() == regs
