"""Per-station custom-metadata keys (rbt_common.stations): KEY[NAMESPACE] over the shared KEY."""

from __future__ import annotations

from rbt_common.stations import station_key, station_metadata


def test_station_key_form() -> None:
    assert station_key("rbt.cell_yaml", "/rbt/left") == "rbt.cell_yaml[/rbt/left]"
    assert station_key("rbt.cell_yaml", "/rbt/left/") == "rbt.cell_yaml[/rbt/left]"  # a trailing slash is the same


def test_a_station_sees_its_own_record_over_the_shared_one() -> None:
    custom = {"rbt.cell_yaml": "shared", "rbt.cell_yaml[/rbt/left]": "left", "rbt.plant_yaml[/rbt/right]": "right",
              "rbt.seed": "1"}
    left = station_metadata(custom, "/rbt/left")
    right = station_metadata(custom, "/rbt/right")
    assert left == {"rbt.cell_yaml": "left", "rbt.seed": "1"}  # own cell; the right's plant is not its
    assert right == {"rbt.cell_yaml": "shared", "rbt.plant_yaml": "right", "rbt.seed": "1"}
    # a one-station bag: the plain keys as they are
    assert station_metadata({"rbt.cell_yaml": "c"}, "/rbt") == {"rbt.cell_yaml": "c"}
