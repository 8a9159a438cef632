"""foxglove_bridge on the real graph, seen through a Foxglove WebSocket client (what the Foxglove app does).

One graph serves the module: the simulated plant (``sim_plant``, wheel on the rollers, brake on
request), the estimator, the driver and the bridge, all started like ``ros2 run`` in the run's
private domain. A WebSocket client (``websockets``, subprotocol ``foxglove.sdk.v1``) receives the
channel list, subscribes, and decodes every payload with the schema the channel advertised (no
generated classes). What it decodes is compared with what an in-process ROS probe received from
the cell itself: the same blocks, and per sample the documented stamp (block stamp + k·period)
and value. Then a whole inspection test is run through the bridge's services (driver/start_test,
sim/start_brake), and the cell state, the test result and the μ–slip points of the test come
back over the WebSocket; the e-stop and reset services too; a late client gets the latched state.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[2]
CELL_YAML = REPO / "src/rbt_common/config/cells/paper_tester.yaml"
PLANT_YAML = REPO / "src/rbt_sim_plant/config/plant/paper_plant.yaml"
DRIVER_YAML = REPO / "src/rbt_driver/config/driver.yaml"
NS = "/rbt"
SENSOR_TOPICS = [f"{NS}/sensors/{s}" for s in ("roller_speed", "idler_speed", "load_cell", "wheel_present")]
SAMPLE_TOPICS = [f"{NS}/samples/{s}" for s in ("roller_speed", "idler_speed", "load_cell", "estimate")]
ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR little endian: an empty request (std_srvs/Trigger)


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@dataclass
class Graph:
    probe: Any
    cell: Any
    client: Any
    url: str
    procs: list[Any]
    load_cell: list[Any] = field(default_factory=list)
    roller: list[Any] = field(default_factory=list)
    estimates: list[Any] = field(default_factory=list)


def _connect(url: str, proc: Any, timeout_s: float) -> Any:
    """A client once the bridge listens (connection refused until then)."""
    from rbt_tools.foxglove_client import FoxgloveClient
    from rbt_tools.testing import HarnessError

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return FoxgloveClient(url)
        except OSError:
            if not proc.alive():
                raise HarnessError(f"foxglove_bridge exited {proc.returncode}:\n{proc.log()[-3000:]}") from None
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)  # polling interval of the bridge's start-up, not synchronisation


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory, workspace_built: Path, shm_guard: None) -> Iterator[Graph]:
    from rbt_driver.ros.cell_client import CellClient
    from rbt_tools.testing import GraphProbe, start_node

    from rbt_msgs.msg import BrakeEstimate, CellState, ForceSamples, SpeedSamples

    log_dir = tmp_path_factory.mktemp("foxglove-graph-logs")
    port = _free_port()
    procs = [
        start_node("rbt_sim_plant", "sim_plant", log_dir=log_dir, namespace=NS, params_file=CELL_YAML,
                   parameters={"plant_file": str(PLANT_YAML), "scenario": "paper_100", "duration_s": 0.0,
                               "motor_enabled_at_start": False, "use_scenario_brake": False, "seed": 3}),
        start_node("rbt_estimator", "estimator", log_dir=log_dir, namespace=NS, params_file=CELL_YAML),
        start_node("rbt_driver", "driver", ["--ros-args", "--params-file", str(CELL_YAML), "--params-file",
                                            str(DRIVER_YAML)], log_dir=log_dir, namespace=NS),
        start_node("rbt_tools", "foxglove_bridge", log_dir=log_dir, namespace=NS, parameters={"port": port}),
    ]
    probe = GraphProbe(name="foxglove_graph_probe")
    g = Graph(probe, CellClient(probe.node, probe.spin_once, NS), None, f"ws://127.0.0.1:{port}", procs)
    qos = 5000  # the probe must not lose blocks while the test process is busy
    probe.node.create_subscription(ForceSamples, f"{NS}/sensors/load_cell", g.load_cell.append, qos)
    probe.node.create_subscription(SpeedSamples, f"{NS}/sensors/roller_speed", g.roller.append, qos)
    probe.node.create_subscription(BrakeEstimate, f"{NS}/estimate", g.estimates.append, qos)
    try:
        g.cell.wait(lambda: bool(g.cell.states) and g.cell.states[-1].msg.wheel_present, 60.0,
                    "the driver seeing the wheel")
        probe.wait_for(lambda: len(g.estimates) > 0, 30.0, "estimates")
        if g.cell.state == CellState.FAULT:
            # a plant paused by a loaded machine at start-up trips the sensor timeout: clear it once
            # the sensors flow (as the driver's graph test does)
            n = len(g.load_cell)
            probe.wait_for(lambda: len(g.load_cell) > n + 30, 10.0, "sensor blocks")
            assert g.cell.reset().success
        g.cell.wait(lambda: g.cell.state == CellState.IDLE, 10.0, "IDLE")
        g.client = _connect(g.url, procs[3], 30.0)
        yield g
    finally:
        if g.client is not None:
            g.client.close()
        probe.close()
        for p in [procs[3], procs[2], procs[1], procs[0]]:  # bridge, then driver (it latches motor off)
            p.stop()
        for p in procs:
            assert p.returncode == 0, f"{p.executable} exited {p.returncode}:\n{p.log()[-3000:]}"


def _spin_until(g: Graph, predicate: Any, timeout_s: float, what: str) -> None:
    g.probe.wait_for(predicate, timeout_s, what)


def test_channel_list_schemas_and_live_sensor_samples(graph: Graph) -> None:
    c = graph.client
    assert c.server_info is not None and "services" in c.server_info["capabilities"]
    c.wait_for_topics([*SENSOR_TOPICS, f"{NS}/sim/truth", f"{NS}/estimate", f"{NS}/cell/state", *SAMPLE_TOPICS,
                       f"{NS}/test/points"], 30.0)
    topics = c.topics()
    ros_types = dict(graph.probe.node.get_topic_names_and_types())
    for t in (*SENSOR_TOPICS, f"{NS}/estimate", f"{NS}/cell/state"):
        assert topics[t]["encoding"] == "cdr" and topics[t]["schemaEncoding"] == "ros2msg"
        assert topics[t]["schemaName"] == ros_types[t][0]  # the ROS type, with its .msg text as schema
    assert topics[f"{NS}/samples/load_cell"]["schemaName"] == "rbt_msgs/msg/ForceSample"
    block_t, sample_t, roller_t = f"{NS}/sensors/load_cell", f"{NS}/samples/load_cell", f"{NS}/samples/roller_speed"
    c.subscribe(block_t, sample_t, roller_t)
    c.wait_for_messages(block_t, 30, 20.0)
    c.wait_for_messages(sample_t, 300, 20.0)
    c.wait_for_messages(roller_t, 300, 20.0)
    c.unsubscribe(block_t, sample_t, roller_t)
    blocks = [c.decoder(block_t)(m.payload) for m in c.received(block_t)]
    samples = [(m.log_time_ns, c.decoder(sample_t)(m.payload)) for m in c.received(sample_t)]
    rollers = [(m.log_time_ns, c.decoder(roller_t)(m.payload)) for m in c.received(roller_t)]
    last = max(s.index for _, s in samples)
    _spin_until(graph, lambda: bool(graph.load_cell) and graph.load_cell[-1].first_index > last, 10.0,
                "the probe's load-cell blocks")
    # what the cell published, per block and per sample (stamp rule of docs/interfaces.md, "Time")
    published = {int(b.first_index): b for b in graph.load_cell}
    for b in blocks:
        ref = published[int(b.first_index)]
        assert _ns(b.header.stamp) == _ns(ref.header.stamp) and list(b.force) == list(ref.force)
    per_sample: dict[int, tuple[int, float]] = {}
    for b in graph.load_cell:
        t0 = _ns(b.header.stamp)
        for k, f in enumerate(b.force):
            per_sample[int(b.first_index) + k] = (t0 + round(k * b.sample_period * 1e9), float(f))
    for log_ns, s in samples:
        assert (_ns(s.header.stamp), s.force) == per_sample[int(s.index)]
        assert log_ns == _ns(s.header.stamp)  # log time = the sample's own time: a 1 kHz series
        assert s.header.frame_id == "load_cell"
    idx = sorted(s.index for _, s in samples)
    assert idx[-1] - idx[0] >= 299  # at least 0.3 s of samples at 1 kHz
    _spin_until(graph, lambda: graph.roller[-1].first_index > max(s.index for _, s in rollers), 10.0, "roller blocks")
    speeds = {int(b.first_index) + k: float(w) for b in graph.roller for k, w in enumerate(b.angular_velocity)}
    assert all(speeds[int(s.index)] == s.angular_velocity for _, s in rollers)


def test_estimate_samples_are_the_estimators(graph: Graph) -> None:
    c = graph.client
    t = f"{NS}/samples/estimate"
    c.subscribe(t)
    c.wait_for_messages(t, 200, 20.0)
    c.unsubscribe(t)
    dec = c.decoder(t)
    samples = [dec(m.payload) for m in c.received(t)]
    last = max(s.index for s in samples)
    _spin_until(graph, lambda: graph.estimates[-1].first_index > last, 10.0, "the probe's estimates")
    ref: dict[int, tuple[int, Any, int]] = {}
    for e in graph.estimates:
        for k in range(len(e.slip)):
            ref[int(e.first_index) + k] = (_ns(e.header.stamp) + round(k * e.sample_period * 1e9), e, k)
    for s in samples:
        stamp, e, k = ref[int(s.index)]
        assert _ns(s.header.stamp) == stamp and s.status == e.sample_status[k]
        for name in ("slip", "mu", "mu_corrected", "mu_tire", "brake_force", "brake_force_corrected",
                     "roller_angular_acceleration", "roller_angular_velocity", "idler_angular_velocity"):
            assert _same(float(getattr(s, name)), float(getattr(e, name)[k])), name


def _state_msgs(c: Any) -> list[Any]:
    """The cell states the client received so far, decoded (also inside a wait_for predicate)."""
    dec = c.decoder(f"{NS}/cell/state")
    return [dec(m.payload) for m in c.received(f"{NS}/cell/state")]


def _trigger(c: Any, name: str) -> Any:
    return c.response_decoder(name)(c.call_service(name, ENCAPSULATION))


def test_an_inspection_test_through_the_bridge(graph: Graph) -> None:
    from rclpy.serialization import serialize_message

    from rbt_msgs.msg import CellState
    from rbt_msgs.srv import StartTest

    c, cell = graph.client, graph.cell
    for name in ("driver/start_test", "driver/stop", "driver/emergency_stop", "driver/reset", "driver/calibrate",
                 "sim/start_brake"):
        c.wait_for(lambda n=name: f"{NS}/{n}" in c.services(), 20.0, f"service {name}")
    state_t, points_t, result_t = f"{NS}/cell/state", f"{NS}/test/points", f"{NS}/test/result"
    c.subscribe(state_t, points_t, result_t)
    # the request as the app's Service Call panel sends it: CDR of the request type
    req = StartTest.Request(test_id="fox-1", mode=StartTest.Request.MODE_INSPECTION)
    resp = c.response_decoder(f"{NS}/driver/start_test")(
        c.call_service(f"{NS}/driver/start_test", bytes(serialize_message(req))))
    assert resp.accepted, resp.message
    c.wait_for(lambda: any(s.state == CellState.TESTING for s in _state_msgs(c)), 45.0,
               f"TESTING (states so far: {[(s.state, s.reason) for s in _state_msgs(c)]})")
    assert _trigger(c, f"{NS}/sim/start_brake").success
    c.wait_for(lambda: any(s.state == CellState.STOPPED for s in _state_msgs(c)), 30.0, "STOPPED")
    states = _state_msgs(c)
    testing = next(s for s in states if s.state == CellState.TESTING and s.test_id == "fox-1")
    stopped = next(s for s in states if s.state == CellState.STOPPED)
    assert stopped.reason.startswith("slip cut-off")
    c.wait_for(lambda: c.count(result_t) > 0, 10.0, "the test result")
    result = c.decoder(result_t)(c.received(result_t)[-1].payload)
    assert result.test_id == "fox-1" and result.cutoff_reason == stopped.reason

    t_start, t_end = _ns(testing.header.stamp), _ns(stopped.header.stamp)
    _spin_until(graph, lambda: _ns(graph.estimates[-1].header.stamp) > t_end, 10.0, "estimates past the test")
    # the test's points: estimate samples stamped in [TESTING, STOPPED) with finite slip and mu
    want_slip, want_mu = [], []
    for e in graph.estimates:
        t0 = _ns(e.header.stamp)
        for k in range(len(e.slip)):
            t = t0 + round(k * e.sample_period * 1e9)
            if t_start <= t < t_end and math.isfinite(e.slip[k]) and math.isfinite(e.mu[k]):
                want_slip.append(float(e.slip[k]))
                want_mu.append(float(e.mu[k]))
    dec = c.decoder(points_t)

    def final() -> Any:
        """The latest test/points of fox-1 once the test ended (estimates may still come in after)."""
        for m in reversed(c.received(points_t)):
            p = dec(m.payload)
            if p.test_id == "fox-1" and not p.testing:
                return p
        return None

    # the bridge got the same estimates as the probe: its points reach the whole test within a period
    c.wait_for(lambda: final() is not None and len(final().slip) == len(want_slip[::final().stride]), 10.0,
               "the complete test/points of fox-1")
    pts = final()
    assert len(want_slip) > 50  # a braking run of the paper's tester lasts well over 50 ms
    assert np.array_equal(pts.slip, np.asarray(want_slip)[::pts.stride])
    assert np.array_equal(pts.mu, np.asarray(want_mu)[::pts.stride])
    assert max(pts.slip) >= 0.27  # up to the slip cut-off (27 %)
    c.unsubscribe(state_t, points_t, result_t)
    cell.release_brake()


def test_emergency_stop_and_reset_through_the_bridge(graph: Graph) -> None:
    from rbt_msgs.msg import CellState

    c = graph.client
    c.clear(f"{NS}/cell/state")
    c.subscribe(f"{NS}/cell/state")
    res = _trigger(c, f"{NS}/driver/emergency_stop")
    assert res.success, res.message
    c.wait_for(lambda: any(s.state == CellState.EMERGENCY_STOP for s in _state_msgs(c)), 10.0,
               "EMERGENCY_STOP over the WebSocket")
    res = _trigger(c, f"{NS}/driver/reset")
    assert res.success, res.message
    c.wait_for(lambda: _state_msgs(c)[-1].state in (CellState.IDLE, CellState.STOPPED), 10.0,
               "IDLE or STOPPED after the reset")
    c.unsubscribe(f"{NS}/cell/state")
    # a request the bridge cannot forward fails with a reason instead of hanging
    from rbt_tools.foxglove_client import FoxgloveClientError

    with pytest.raises(FoxgloveClientError, match="encoding"):
        c.call_service(f"{NS}/driver/stop", b"{}", encoding="json")


def test_a_late_client_gets_the_latched_cell_state(graph: Graph) -> None:
    from rbt_tools.foxglove_client import FoxgloveClient

    graph.probe.spin_once()
    with FoxgloveClient(graph.url) as late:
        late.wait_for_topics([f"{NS}/cell/state"], 20.0)
        late.subscribe(f"{NS}/cell/state")
        late.wait_for_messages(f"{NS}/cell/state", 1, 10.0)  # re-sent by the bridge: no new transition needed
        got = late.decoder(f"{NS}/cell/state")(late.received(f"{NS}/cell/state")[-1].payload)
    # the probe sees the same latched topic: spin until it has this state, then it must be the latest
    _spin_until(graph, lambda: bool(graph.cell.states) and _ns(graph.cell.states[-1].msg.header.stamp)
                >= _ns(got.header.stamp), 5.0, "the probe's cell state")
    want = graph.cell.states[-1].msg
    assert (got.state, _ns(got.header.stamp), got.reason) == (want.state, _ns(want.header.stamp), want.reason)


def test_a_client_offering_the_older_subprotocol_name(graph: Graph) -> None:
    # foxglove.websocket.v1 (ws-protocol's name; older Foxglove Studio, Lichtblick, PlotJuggler):
    # the SDK refuses it, the bridge's relay admits it as the same protocol
    from rbt_tools.foxglove_client import FoxgloveClient

    with FoxgloveClient(graph.url, subprotocol="foxglove.websocket.v1") as old:
        assert old.subprotocol == "foxglove.websocket.v1"
        old.wait_for_topics([f"{NS}/samples/load_cell"], 20.0)
        old.subscribe(f"{NS}/samples/load_cell")
        old.wait_for_messages(f"{NS}/samples/load_cell", 50, 20.0)
        s = old.decoder(f"{NS}/samples/load_cell")(old.received(f"{NS}/samples/load_cell")[-1].payload)
    assert s.header.frame_id == "load_cell"


def test_the_layout_names_only_what_the_bridge_advertises(graph: Graph) -> None:
    import json

    from rbt_tools.foxglove_layout import layout_services, layout_topics, shipped_layout

    c = graph.client
    layout = json.loads(shipped_layout().read_text(encoding="utf-8"))
    c.wait_for_topics(sorted(layout_topics(layout)), 20.0)
    c.wait_for(lambda: layout_services(layout) <= set(c.services()), 20.0, "the layout's services")
