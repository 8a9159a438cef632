"""``foxglove_layout``: the Foxglove layout of a brake test, for one station namespace.

    foxglove_layout [--namespace /rbt] [--out FILE]

Writes (or prints) a layout JSON in the format the Foxglove app imports (*Layouts* → *Import from
file…*: ``configById``, ``layout``, ``globalVariables``, ``userNodes``, ``playbackConfig``). Panel
configurations are built with the Foxglove SDK's typed layout classes (``foxglove.layouts``), so
every key is one the app knows. The shipped file ``config/foxglove_test_layout.json`` of rbt_tools
is this output for ``/rbt`` (a test keeps them equal); regenerate it after a change here.

Panels: μ and corrected μ over time (per-sample ``samples/estimate``); the μ–slip points of the
current test (``test/points``, the latest message's arrays); roller and idler speed
(``samples/roller_speed``, ``samples/idler_speed``); slip; load-cell force; the cell state over
time and the latest ``cell/state`` and ``test/result``; buttons for the driver's services
(calibrate, start test, stop, emergency stop, reset). Live through ``foxglove_bridge`` and on a
bag written by ``per_sample`` the channels have the same names and fields.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

import foxglove.layouts as fl

__all__ = ["CELL_STATES", "build_layout", "layout_services", "layout_topics", "main", "shipped_layout"]

#: CellState constants (src/rbt_msgs/msg/CellState.msg) with a colour each
CELL_STATES: tuple[tuple[int, str, str], ...] = (
    (0, "IDLE", "#9e9e9e"), (1, "WAITING_FOR_WHEEL", "#90caf9"), (2, "SPINNING_UP", "#42a5f5"),
    (3, "READY", "#66bb6a"), (4, "CALIBRATING", "#ab47bc"), (5, "TESTING", "#ffa726"),
    (6, "STOPPED", "#607d8b"), (7, "FAULT", "#ef5350"), (8, "EMERGENCY_STOP", "#b71c1c"),
)
#: the driver's services and their request payloads (JSON, as the Service Call panel sends them)
DRIVER_BUTTONS: tuple[tuple[str, str, str, str], ...] = (
    ("calibrate", "Calibrate (no wheel)", "{}", "#ab47bc"),
    ("start_test", "Start test", '{"test_id": "", "mode": 1}', "#43a047"),
    ("stop", "Stop", "{}", "#607d8b"),
    ("emergency_stop", "EMERGENCY STOP", "{}", "#b71c1c"),
    ("reset", "Reset (after fault / e-stop)", "{}", "#fb8c00"),
)


#: SDK panel type -> the panel id prefix of the app's exported layouts, where the two differ
_EXPORTED_PANEL_IDS = {"ServiceCall": "CallService", "ThreeDee": "3D"}


def _panel(panel: fl.BasePanel, key: str) -> tuple[str, dict[str, Any]]:
    """(panel id, config) in the app's layout format, from an SDK panel."""
    d = json.loads(panel.to_json())
    config = dict(d.get("config") or {})
    if d.get("title"):
        config["foxglovePanelTitle"] = d["title"]
    kind = str(d["panelType"])
    return f"{_EXPORTED_PANEL_IDS.get(kind, kind)}!{key}", config


def _split(first: Any, second: Any, direction: str, percent: float) -> dict[str, Any]:
    return {"first": first, "second": second, "direction": direction, "splitPercentage": percent}


def _series(value: str, label: str, color: str, *, line: bool = True) -> fl.PlotSeries:
    return fl.PlotSeries(value=value, label=label, color=color, enabled=True, timestamp_method="headerStamp",
                         show_line=line, line_size=1.0)


def build_layout(namespace: str = "/rbt") -> dict[str, Any]:
    """The test layout for the station in ``namespace``."""
    ns = namespace.rstrip("/")
    est, pts = f"{ns}/samples/estimate", f"{ns}/test/points"
    panels: dict[str, fl.BasePanel] = {
        "mu": fl.PlotPanel(title="μ = Fx/W over time (per sample)", config=fl.PlotConfig(
            paths=[_series(f"{est}.mu", "μ uncorrected", "#9e9e9e"),
                   _series(f"{est}.mu_corrected", "μ corrected (Jc·α removed)", "#1e88e5")],
            show_legend=True, legend_display="floating", y_axis_label="μ [-]", is_synced=True)),
        "mu_slip": fl.PlotPanel(title="μ–slip points of the current test", config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f"{pts}.mu[:]", label="μ uncorrected", color="#9e9e9e", enabled=True,
                                 show_line=False),
                   fl.PlotSeries(value=f"{pts}.mu_corrected[:]", label="μ corrected", color="#1e88e5",
                                 enabled=True, show_line=False)],
            x_axis_val="currentCustom", x_axis_path=fl.PlotXAxisPath(value=f"{pts}.slip[:]", enabled=True),
            x_axis_label="slip [-]", y_axis_label="μ = Fx/W [-]", show_legend=True, legend_display="floating")),
        "speeds": fl.PlotPanel(title="roller and idler speed (per sample)", config=fl.PlotConfig(
            paths=[_series(f"{ns}/samples/roller_speed.angular_velocity", "roller ω", "#e53935"),
                   _series(f"{ns}/samples/idler_speed.angular_velocity", "idler ω", "#43a047")],
            show_legend=True, legend_display="floating", y_axis_label="ω [rad/s]", is_synced=True)),
        "slip": fl.PlotPanel(title="slip (per sample)", config=fl.PlotConfig(
            paths=[_series(f"{est}.slip", "slip", "#8e24aa")],
            show_legend=True, legend_display="floating", y_axis_label="slip [-]", is_synced=True)),
        "force": fl.PlotPanel(title="load-cell force (per sample)", config=fl.PlotConfig(
            paths=[_series(f"{ns}/samples/load_cell.force", "load cell F", "#fb8c00")],
            show_legend=True, legend_display="floating", y_axis_label="F [N]", is_synced=True)),
        "state": fl.StateTransitionsPanel(title="cell state", config=fl.StateTransitionsConfig(
            paths=[fl.StateTransitionsSeries(
                value=f"{ns}/cell/state.state", label="state", enabled=True, timestamp_method="headerStamp",
                custom_states=fl.StateTransitionsDiscreteCustomStates(states=[
                    fl.StateTransitionsDiscreteCustomState(value=str(v), label=name, color=color)
                    for v, name, color in CELL_STATES]))],
            is_synced=True, show_points=True)),
        "cell_state": fl.RawMessagesPanel(title="latest cell state",
                                          config=fl.RawMessagesConfig(topic_path=f"{ns}/cell/state", expansion="all")),
        "result": fl.RawMessagesPanel(title="latest test result",
                                      config=fl.RawMessagesConfig(topic_path=f"{ns}/test/result", expansion="all")),
    }
    for name, text, payload, color in DRIVER_BUTTONS:
        panels[f"svc_{name}"] = fl.ServiceCallPanel(title=text, config=fl.ServiceCallConfig(
            service_name=f"{ns}/driver/{name}", request_payload=payload, button_text=text, button_color=color,
            layout="vertical", editing_mode=name == "start_test", timeout_seconds=15.0))
    ids: dict[str, str] = {}
    config_by_id: dict[str, dict[str, Any]] = {}
    for key, panel in panels.items():
        pid, cfg = _panel(panel, key)
        ids[key] = pid
        config_by_id[pid] = cfg
    buttons: Any = ids["svc_reset"]
    for name, *_ in reversed(DRIVER_BUTTONS[:-1]):
        buttons = _split(ids[f"svc_{name}"], buttons, "column", 100.0 / (1 + len(_chain(buttons))))
    left = _split(_split(ids["mu"], ids["speeds"], "column", 50.0), _split(ids["slip"], ids["force"], "column", 50.0),
                  "column", 60.0)
    right = _split(ids["mu_slip"], _split(ids["state"], _split(ids["cell_state"], ids["result"], "row", 50.0),
                                          "column", 35.0), "column", 55.0)
    return {
        "configById": config_by_id,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": _split(_split(left, right, "row", 58.0), buttons, "row", 84.0),
    }


def _chain(node: Any) -> list[str]:
    """Panel ids of a layout (sub)tree, left to right."""
    if isinstance(node, str):
        return [node]
    return [*_chain(node["first"]), *_chain(node["second"])]


_PATH_TOPIC = re.compile(r"^(/[A-Za-z0-9_/]*[A-Za-z0-9_])")


def _paths(value: Any) -> list[str]:
    """Every message path (a string starting with '/') in a panel configuration."""
    if isinstance(value, dict):
        return [p for k, v in value.items() if k != "serviceName" for p in _paths(v)]
    if isinstance(value, list):
        return [p for v in value for p in _paths(v)]
    return [value] if isinstance(value, str) and value.startswith("/") else []


def layout_topics(layout: dict[str, Any]) -> set[str]:
    """The topics a layout's message paths name (the part of each path before '.', '{' or '[')."""
    out: set[str] = set()
    for config in layout["configById"].values():
        for path in _paths(config):
            m = _PATH_TOPIC.match(path)
            if m:
                out.add(m.group(1))
    return out


def layout_services(layout: dict[str, Any]) -> set[str]:
    """The services a layout's Service Call panels name."""
    return {str(c["serviceName"]) for c in layout["configById"].values() if "serviceName" in c}


def layout_panel_ids(layout: dict[str, Any]) -> list[str]:
    """The panel ids of the layout tree."""
    return _chain(layout["layout"])


def shipped_layout() -> Path:
    """The layout file of this checkout (``src/rbt_tools/config/foxglove_test_layout.json``), or the
    installed copy (``share/rbt_tools/config/``)."""
    here = Path(__file__).resolve().parents[1] / "config" / "foxglove_test_layout.json"
    if here.is_file():
        return here
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("rbt_tools")) / "config" / "foxglove_test_layout.json"


def dumps(layout: dict[str, Any]) -> str:
    """The layout file's text (stable: indented, keys in insertion order, newline at the end)."""
    return json.dumps(layout, indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="foxglove_layout", description=__doc__.split("\n\n")[0])
    ap.add_argument("--namespace", default="/rbt", help="station namespace (default /rbt)")
    ap.add_argument("--out", type=Path, default=None, help="file to write (default: print)")
    args = ap.parse_args(argv)
    if not args.namespace.startswith("/"):
        print(f"foxglove_layout: --namespace {args.namespace!r} must be absolute (start with '/')", file=sys.stderr)
        return 2
    text = dumps(build_layout(args.namespace))
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
