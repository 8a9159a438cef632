"""rbt_tools.params.descriptor: unit + description and the allowed range of a field spec."""

from __future__ import annotations

import pytest
from rbt_common.fields import FieldSpec


def test_float_and_integer_ranges() -> None:
    pytest.importorskip("rcl_interfaces.msg")
    from rbt_tools.params import descriptor

    d = descriptor(FieldSpec("m", "roller radius", 0.01, 2.0), read_only=True, note="(cell configuration)")
    assert d.description == "[m] roller radius (cell configuration)" and d.read_only
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.01, 2.0)
    assert len(d.integer_range) == 0
    i = descriptor(FieldSpec("-", "counts per revolution", 1, 1_000_000, integer=True))
    assert i.description == "[-] counts per revolution" and not i.read_only
    r = i.integer_range[0]
    assert (r.from_value, r.to_value, r.step) == (1, 1_000_000, 1) and len(i.floating_point_range) == 0
