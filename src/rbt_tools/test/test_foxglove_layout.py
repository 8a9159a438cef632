"""The shipped Foxglove layout: it is the generator's output, loads, and names only served channels."""

from __future__ import annotations

import json
from pathlib import Path

from rbt_tools.core.bridge import derived_topics
from rbt_tools.foxglove_layout import (
    build_layout,
    dumps,
    layout_panel_ids,
    layout_services,
    layout_topics,
    main,
    shipped_layout,
)

#: topics of the station the layout may name besides the bridge's own channels: published by the
#: driver (docs/interfaces.md, Topics); the graph test checks them against what the bridge advertises
STATION_TOPICS = {"/rbt/cell/state", "/rbt/test/result"}
DRIVER_SERVICES = {f"/rbt/driver/{s}" for s in ("calibrate", "start_test", "stop", "emergency_stop", "reset")}


def test_shipped_file_is_the_generated_layout() -> None:
    # regenerate with: foxglove_layout --out src/rbt_tools/config/foxglove_test_layout.json
    assert shipped_layout().read_text(encoding="utf-8") == dumps(build_layout("/rbt"))


def test_layout_loads_and_every_panel_is_placed_once() -> None:
    layout = json.loads(shipped_layout().read_text(encoding="utf-8"))
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    placed = layout_panel_ids(layout)
    assert len(placed) == len(set(placed)) and set(placed) == set(layout["configById"])
    kinds = {pid.split("!", 1)[0] for pid in placed}
    # the panel ids of the app's exported layouts (the SDK's "ServiceCall" is "CallService" there)
    assert {"Plot", "StateTransitions", "RawMessages", "CallService"} == kinds
    for node in _splits(layout["layout"]):
        assert node["direction"] in ("row", "column") and 0.0 < node["splitPercentage"] < 100.0


def _splits(node: object) -> list[dict[str, object]]:
    if isinstance(node, str):
        return []
    assert isinstance(node, dict)
    return [node, *_splits(node["first"]), *_splits(node["second"])]


def test_layout_names_only_channels_the_bridge_serves() -> None:
    layout = json.loads(shipped_layout().read_text(encoding="utf-8"))
    topics = layout_topics(layout)
    assert topics <= set(derived_topics("/rbt")) | STATION_TOPICS, topics - set(derived_topics("/rbt"))
    # the requested views: mu and corrected mu, the mu-slip points, speeds, cell state
    paths = json.dumps(layout)
    for path in ("/rbt/samples/estimate.mu", "/rbt/samples/estimate.mu_corrected", "/rbt/test/points.slip[:]",
                 "/rbt/samples/roller_speed.angular_velocity", "/rbt/samples/idler_speed.angular_velocity",
                 "/rbt/cell/state.state"):
        assert f'"{path}"' in paths, path
    assert layout_services(layout) == DRIVER_SERVICES


def test_another_namespace(tmp_path: Path) -> None:
    out = tmp_path / "left.json"
    assert main(["--namespace", "/rbt/left", "--out", str(out)]) == 0
    layout = json.loads(out.read_text(encoding="utf-8"))
    assert layout_topics(layout) <= set(derived_topics("/rbt/left")) | {"/rbt/left/cell/state",
                                                                        "/rbt/left/test/result"}
    assert main(["--namespace", "rbt"]) == 2
