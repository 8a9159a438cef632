"""``foxglove_bridge``: the station's topics and services, live, to the Foxglove app (Foxglove SDK).

    ros2 run rbt_tools foxglove_bridge --ros-args -r __ns:=/rbt [-p port:=8765] [-p address:=127.0.0.1]

A Foxglove WebSocket server (``foxglove-sdk``) on ``ws://ADDRESS:PORT`` (default 127.0.0.1:8765,
this machine only). In the Foxglove app: *Open connection* → *Foxglove WebSocket* → that URL.

- **Topics**: every ROS topic of the node's namespace, discovered continuously (late publishers
  too), as a ``cdr`` channel with its ``ros2msg`` schema (the type's ``.msg`` text and its
  dependencies, as in the cell's bags). Raw subscriptions, held only while a client subscribes to
  the channel or to a channel derived from it (``estimate`` and ``cell/state`` always: they feed
  ``test/points``): the bytes are forwarded untouched, with the bridge's receive time as log time.
  Transient-local topics (``cell/state``, ``test/result``, ``calibration``, ...) reach a late
  client: a new subscription gets the publisher's history, an existing one re-sends its latest
  message 0.1 s after the client subscribed (other clients subscribed then see it twice).
- **Per-sample channels** (always advertised): ``samples/roller_speed``, ``samples/idler_speed``
  (``rbt_msgs/msg/SpeedSample``), ``samples/load_cell`` (``ForceSample``) and ``samples/estimate``
  (``EstimateSample``: slip, μ, corrected μ, μ_tire, forces, acceleration, filtered speeds,
  status): one message per sample, stamped (header and log time) with the sample's own time, so
  a plot shows the 1 kHz series. Cut from the blocks only while a client subscribes to them.
- **``test/points``** (``rbt_msgs/msg/TestPoints``): the μ–slip points of the current test,
  republished at most every ``test_points_period_s`` (rules in ``rbt_tools.core.per_sample``).
- **Services** (parameter ``services``, default true): every service of the namespace except the
  parameter and type-description services: the driver's ``driver/calibrate``, ``driver/start_test``,
  ``driver/stop``, ``driver/emergency_stop``, ``driver/reset``, the estimator's and the
  simulator's. Requests and responses are CDR (the app's Service Call panel); a call is forwarded
  to the ROS service and answered with its response, or fails with the reason (no server, timeout
  after 10 s).

Parameters (read-only): ``port`` (0: any free port, logged), ``address``, ``test_points_period_s``,
``max_test_points``, ``client_backlog`` (messages queued per client; the oldest go beyond it),
``services``, ``legacy_subprotocol`` (true: clients that offer only the protocol's older name
``foxglove.websocket.v1``, which the SDK refuses, are admitted through a byte relay in front of
the SDK's server, ``rbt_tools.ws_proxy``; the SDK's server then listens on 127.0.0.1 only).
Exit 2 on an invalid parameter, 1 when the port cannot be bound; SIGINT/SIGTERM stop the server
and exit 0.
"""

from __future__ import annotations

import collections
import importlib
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import foxglove
from foxglove import Channel, MessageSchema, Schema, Service, ServiceRequest, ServiceSchema
from foxglove.websocket import Capability, ChannelView, Client, ServerListener
from rbt_bag.errors import BagError
from rbt_bag.recording import choose_qos
from rbt_bag.types import msg_definition
from rbt_common.errors import BlockError, ConfigError
from rbt_common.fields import spec_of
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from rbt_tools.core.bridge import (
    BridgeConfig,
    derived_topics,
    relative_name,
    served_service,
    served_topic,
    service_part_schemas,
)
from rbt_tools.core.per_sample import (
    SAMPLE_TOPICS,
    TEST_POINTS_TOPIC,
    TestPointsTracker,
    encode_test_points,
    estimate_samples,
)
from rbt_tools.node_runner import run_node
from rbt_tools.params import descriptor
from rbt_tools.per_sample_msgs import BLOCK_TYPES, estimate_block, expand
from rbt_tools.stamps import stamp_ns
from rbt_tools.ws_proxy import SubprotocolRelay

#: how often the graph is searched for new topics and services [s]
DISCOVERY_PERIOD_S = 0.5
#: delay of the re-sent latched messages after a subscription [s]: the SDK calls on_subscribe
#: before the client's subscription is registered, so a message logged in the callback can be lost
RESEND_PERIOD_S = 0.1
#: smallest queue of a subscription: a transient-local publisher's history arrives at once, and a
#: bridge starved of CPU for a while (a loaded machine) must not lose blocks (1000 = 10 s of blocks)
SUBSCRIPTION_DEPTH = 1000
#: longest wait for a ROS service's response [s]
SERVICE_TIMEOUT_S = 10.0


def message_class(msgtype: str) -> Any:
    """The Python class of ``pkg/msg/Type`` or ``pkg/srv/Type``."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _offered(profile: Any) -> dict[str, int]:
    """An rclpy QoSProfile of a publisher -> the partial rosbag2 profile ``choose_qos`` reads."""
    return {"history": int(profile.history.value), "depth": int(profile.depth),
            "reliability": int(profile.reliability.value), "durability": int(profile.durability.value)}


def message_schema(msgtype: str) -> Schema:
    """The ``ros2msg`` schema of a message type (the text the cell's bags store)."""
    return Schema(name=msgtype, encoding="ros2msg", data=msg_definition(msgtype).encode("utf-8"))


def srv_file(srvtype: str) -> Path:
    """The installed ``.srv`` file of ``pkg/srv/Name``."""
    from ament_index_python.packages import get_package_share_directory

    pkg, _, name = srvtype.split("/")
    return Path(get_package_share_directory(pkg)) / "srv" / f"{name}.srv"


def service_schema(srvtype: str) -> ServiceSchema:
    """The Foxglove schema of a ROS service type: CDR request and response with ``ros2msg`` texts."""
    request, response = service_part_schemas(srv_file(srvtype).read_text(encoding="utf-8"), srvtype,
                                             msg_definition)
    return ServiceSchema(
        name=srvtype,
        request=MessageSchema(encoding="cdr", schema=Schema(name=f"{srvtype}_Request", encoding="ros2msg",
                                                            data=request.encode("utf-8"))),
        response=MessageSchema(encoding="cdr", schema=Schema(name=f"{srvtype}_Response", encoding="ros2msg",
                                                             data=response.encode("utf-8"))))


@dataclass
class _Served:
    """A ROS topic the bridge serves: its channel, what is derived from it, its (optional) subscription."""

    topic: str
    msgtype: str
    cls: Any
    qos: QoSProfile
    latched: bool
    channel: Channel
    derived: list[Channel]
    block: str | None  # the block topic (relative) it is, if any
    state: bool  # the cell state
    always: bool  # subscribed whether or not a client wants it
    sub: Any = None


class _Listener(ServerListener):
    """Server callbacks (on the SDK's threads): note new subscriptions for the latched re-send."""

    def __init__(self) -> None:
        self.subscribed: collections.deque[int] = collections.deque()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.subscribed.append(channel.id)


class _ServiceForward:
    """A Foxglove service handler that calls the ROS service and returns its CDR response."""

    def __init__(self, node: Node, name: str, srvtype: str) -> None:
        self.name = name
        self.cls = message_class(srvtype)
        self.client = node.create_client(self.cls, name)
        # an empty request (std_srvs/Trigger) has only rosidl's placeholder byte: build it ourselves
        self.empty_request = not self.cls.Request.get_fields_and_field_types()

    def __call__(self, request: ServiceRequest) -> bytes:
        if request.encoding != "cdr":
            raise ValueError(f"{self.name}: request encoding {request.encoding!r}; this server takes 'cdr'")
        msg = self.cls.Request() if self.empty_request else deserialize_message(request.payload, self.cls.Request)
        if not self.client.service_is_ready():
            raise RuntimeError(f"{self.name}: no ROS server for this service right now")
        future = self.client.call_async(msg)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(SERVICE_TIMEOUT_S):
            self.client.remove_pending_request(future)
            raise TimeoutError(f"{self.name}: no response within {SERVICE_TIMEOUT_S:g} s")
        response = future.result()
        if response is None:
            raise RuntimeError(f"{self.name}: the call failed: {future.exception()}")
        return bytes(serialize_message(response))


class FoxgloveBridge(Node):
    def __init__(self) -> None:
        super().__init__("foxglove_bridge")
        self.config = self._read_config()
        ns = self.get_namespace()
        self._ns = ns
        self._ros_clock = self.get_clock()
        self._fox = foxglove.Context()
        self._listener = _Listener()
        caps = [Capability.Services] if self.config.services else []
        relay = self.config.legacy_subprotocol
        # with the relay, the SDK's server listens on this machine only and the relay on the public port
        self.server = foxglove.start_server(
            name=f"rbt {ns}", host="127.0.0.1" if relay else self.config.address,
            port=0 if relay else self.config.port, capabilities=caps,
            supported_encodings=["cdr"] if self.config.services else None, server_listener=self._listener,
            context=self._fox, message_backlog_size=self.config.client_backlog)
        self.relay: SubprotocolRelay | None = None
        if relay:
            try:
                self.relay = SubprotocolRelay(self.config.address, self.config.port, self.server.port,
                                              on_error=self.get_logger().debug)
            except OSError:
                self.server.stop()
                raise
        self.port = self.relay.port if self.relay is not None else self.server.port
        self._channels: dict[str, Channel] = {}
        self._subs: dict[str, _Served | None] = {}
        self._latched: dict[int, tuple[Channel, bytes, int]] = {}  # channel id -> latest message
        self._forwards: dict[str, _ServiceForward] = {}
        self._warned: set[str] = set()
        prefix = ns.rstrip("/") + "/"
        for topic, msgtype in derived_topics(ns).items():
            self._channels[topic] = Channel(topic, schema=message_schema(msgtype), message_encoding="cdr",
                                            context=self._fox)
        self._sample_channels = {rel: self._channels[prefix + out] for rel, (out, _t) in SAMPLE_TOPICS.items()}
        self._points_channel = self._channels[prefix + TEST_POINTS_TOPIC]
        self._points = TestPointsTracker(self.config.max_test_points, round(self.config.test_points_period_s * 1e9))
        self._classes = {rel: message_class(t) for rel, t in BLOCK_TYPES.items()}
        self._cell_state_cls = message_class("rbt_msgs/msg/CellState")
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self.create_timer(RESEND_PERIOD_S, self._on_tick)
        self.create_timer(max(self.config.test_points_period_s, 0.05), self._publish_points)
        self.get_logger().info(f"Foxglove WebSocket server on ws://{self.config.address}:{self.port} "
                               f"serving {prefix}* (+ {', '.join(sorted(derived_topics(ns)))})")
        self._discover()

    def _read_config(self) -> BridgeConfig:
        defaults = BridgeConfig()
        values: dict[str, Any] = {}
        for name in ("port", "test_points_period_s", "max_test_points", "client_backlog"):
            s = spec_of(BridgeConfig, name)
            default = getattr(defaults, name)
            values[name] = self.declare_parameter(name, default, descriptor(s, read_only=True)).value
        values["address"] = self.declare_parameter("address", defaults.address, ParameterDescriptor(
            description="interface the WebSocket server binds (127.0.0.1: this machine only; 0.0.0.0: all)",
            read_only=True)).value
        values["services"] = self.declare_parameter("services", defaults.services, ParameterDescriptor(
            description="offer the namespace's ROS services to Foxglove clients", read_only=True)).value
        values["legacy_subprotocol"] = self.declare_parameter(
            "legacy_subprotocol", defaults.legacy_subprotocol, ParameterDescriptor(
                description="also admit clients offering only foxglove.websocket.v1 (a relay in front of the SDK's "
                            "server, which takes foxglove.sdk.v1 only)", read_only=True)).value
        return BridgeConfig(**values)

    # -------------------------------------------------------------------------------- discovery
    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def _discover(self) -> None:
        if not self.context.ok():
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not served_topic(topic, self._ns):
                continue
            pubs = [p for p in self.get_publishers_info_by_topic(topic)
                    if (p.node_name, p.node_namespace) != (self.get_name(), self.get_namespace())]
            if pubs:
                self._subscribe(topic, types[0], pubs)
        if self.config.services:
            self._discover_services()

    def _subscribe(self, topic: str, msgtype: str, pubs: list[Any]) -> None:
        """Advertise ``topic``; its raw subscription (QoS: what every publisher offers) comes with demand."""
        choice = choose_qos([_offered(p.qos_profile) for p in pubs], min_depth=SUBSCRIPTION_DEPTH)
        try:
            cls = message_class(msgtype)
            channel = Channel(topic, schema=message_schema(msgtype), message_encoding="cdr", context=self._fox)
        except (ImportError, AttributeError, ValueError, KeyError, BagError) as exc:
            self._warn_once(topic, f"cannot serve {topic} ({msgtype}): {exc}")
            self._subs[topic] = None  # not again
            return
        latched = choice.durability == "transient_local"
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=choice.depth,
            reliability=(ReliabilityPolicy.RELIABLE if choice.reliability == "reliable"
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        rel = relative_name(topic, self._ns)
        block = rel if rel in SAMPLE_TOPICS and msgtype == BLOCK_TYPES[rel] else None
        state = rel == "cell/state" and msgtype == "rbt_msgs/msg/CellState"
        # the estimate and the cell state feed test/points: always subscribed; the rest on demand
        derived = [self._sample_channels[block]] if block is not None else []
        if block == "estimate" or state:
            derived.append(self._points_channel)
        served = _Served(topic, msgtype, cls, qos, latched, channel, derived, block, state,
                         always=block == "estimate" or state)
        self._channels[topic] = channel
        self._subs[topic] = served
        self.get_logger().info(f"serving {topic} [{msgtype}] {choice.reliability}/{choice.durability}"
                               + ("" if served.always else " (subscribed while a client wants it)"))
        self._reconcile()

    def _reconcile(self) -> None:
        """Hold a ROS subscription exactly for the topics a client (or test/points) needs now."""
        for served in self._subs.values():
            if served is None:
                continue
            want = served.always or served.channel.has_sinks() or any(c.has_sinks() for c in served.derived)
            if want and served.sub is None:
                served.sub = self.create_subscription(served.cls, served.topic, self._callback(served), served.qos,
                                                      raw=True)
            elif not want and served.sub is not None:
                self.destroy_subscription(served.sub)
                served.sub = None
                self._latched.pop(served.channel.id(), None)  # may be stale once unsubscribed

    def _callback(self, served: _Served) -> Any:
        clock, latest, cid, channel, log = self._ros_clock, self._latched, served.channel.id(), served.channel, \
            served.channel.log
        latched, block, state = served.latched, served.block, served.state

        def callback(data: bytes) -> None:
            now = clock.now().nanoseconds
            log(data, log_time=now)
            if latched:
                latest[cid] = (channel, data, now)
            if block is not None:
                self._on_block(block, data)
            elif state:
                self._on_state(data)

        return callback

    def _discover_services(self) -> None:
        present: dict[str, str] = {}
        for name, types in self.get_service_names_and_types():
            if types and served_service(name, types[0], self._ns, self.get_fully_qualified_name()):
                present[name] = types[0]
        for name in [n for n in self._forwards if n not in present]:
            self.server.remove_services([name])
            self.destroy_client(self._forwards.pop(name).client)
        for name, srvtype in present.items():
            if name in self._forwards:
                continue
            try:
                forward = _ServiceForward(self, name, srvtype)
                self.server.add_services([Service(name=name, schema=service_schema(srvtype), handler=forward)])
            except (ImportError, AttributeError, OSError, ValueError, KeyError, BagError, RuntimeError) as exc:
                self._warn_once(name, f"cannot offer service {name} ({srvtype}): {exc}")
                continue
            self._forwards[name] = forward
            self.get_logger().info(f"offering service {name} [{srvtype}]")

    # ------------------------------------------------------------------------------ messages
    def _on_tick(self) -> None:
        self._reconcile()
        self._resend_latched()

    def _resend_latched(self) -> None:
        """Log the latest message of latched channels again after a client subscribed to them."""
        ids: set[int] = set()
        while self._listener.subscribed:
            ids.add(self._listener.subscribed.popleft())
        for cid in ids:
            got = self._latched.get(cid)
            if got is not None:
                channel, data, log_ns = got
                channel.log(data, log_time=log_ns)

    def _on_state(self, data: bytes) -> None:
        msg = deserialize_message(data, self._cell_state_cls)
        self._points.on_state(stamp_ns(msg.header.stamp), int(msg.state), str(msg.test_id))
        self._publish_points()

    def _on_block(self, rel: str, data: bytes) -> None:
        channel = self._sample_channels[rel]
        if rel != "estimate" and not channel.has_sinks():
            return
        try:
            msg = deserialize_message(data, self._classes[rel])
            if rel == "estimate":
                block = estimate_block(msg)
                self._points.on_estimate(block)
                self._publish_points()
                if not channel.has_sinks():
                    return
                stamps, datas = estimate_samples(block, str(msg.header.frame_id))
            else:
                stamps, datas = expand(rel, msg)
        except BlockError as exc:
            self._warn_once(f"block:{rel}", f"{rel}: a malformed block is not cut into samples: {exc}")
            return
        log = channel.log
        for stamp, sample in zip(stamps.tolist(), datas, strict=True):
            log(sample, log_time=stamp)

    def _publish_points(self) -> None:
        now = self._ros_clock.now().nanoseconds
        points = self._points.take(now)
        if points is None:
            return
        data = encode_test_points(points)
        self._points_channel.log(data, log_time=now)
        self._latched[self._points_channel.id()] = (self._points_channel, data, now)

    def stop(self) -> None:
        if self.relay is not None:
            self.relay.stop()
        self.server.stop()


def main(args: list[str] | None = None) -> int:
    return run_node("foxglove_bridge", FoxgloveBridge, args=args, on_exit=lambda n: n.stop(),
                    config_errors=(ConfigError,), startup_errors=(RuntimeError, OSError))


if __name__ == "__main__":
    raise SystemExit(main())
