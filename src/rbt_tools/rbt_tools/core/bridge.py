"""What the Foxglove bridge serves, without ROS: its configuration, channel names, service schemas.

``foxglove_bridge`` (rbt_tools/foxglove_bridge.py) is the thin node; this module holds the rules
it applies, so they are tested with plain pytest:

- :class:`BridgeConfig`: the node's parameters (validated, unit and range in the specs);
- :func:`served_topic`: which ROS topics of the graph it serves (those in its namespace);
- :func:`derived_topics`: the per-sample channels and ``test/points`` it adds;
- :func:`service_part_schemas`: the ``ros2msg`` schema texts of a service's request and response
  (the ``.srv`` halves, each followed by the definitions of the message types it uses, in the
  layout rosbag2 and Foxglove read: a line of 80 ``=``, ``MSG: pkg/Type``, the type's text).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from rbt_common.errors import ParameterError
from rbt_common.fields import spec, validate

from rbt_tools.core.per_sample import SAMPLE_TOPICS, TEST_POINTS_TOPIC, TEST_POINTS_TYPE

__all__ = [
    "EXCLUDED_SERVICE_TYPE_PREFIXES",
    "EXCLUDED_TOPICS",
    "LEGACY_SUBPROTOCOL",
    "SCHEMA_SEPARATOR",
    "SDK_SUBPROTOCOLS",
    "BridgeConfig",
    "derived_topics",
    "field_types",
    "relative_name",
    "served_service",
    "served_topic",
    "service_part_schemas",
    "split_srv",
    "subprotocol_request",
    "subprotocol_response",
]

#: WebSocket subprotocols: what foxglove-sdk servers accept, and the older name of the same protocol
#: (ws-protocol's ``foxglove.websocket.v1``, still offered alone by older Foxglove Studio,
#: Lichtblick and PlotJuggler releases and by clients written from that specification)
SDK_SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.sdk.v1.1")
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
#: separator of definitions in a ``ros2msg`` schema (rosbag2, Foxglove, rosbags agree)
SCHEMA_SEPARATOR = "=" * 80
#: graph-wide topics every node has; never served
EXCLUDED_TOPICS = frozenset({"/rosout", "/parameter_events"})
#: services every node has (parameters, type descriptions): not served
EXCLUDED_SERVICE_TYPE_PREFIXES = ("rcl_interfaces/srv/", "type_description_interfaces/srv/")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring",
})


@dataclass(frozen=True)
class BridgeConfig:
    """Parameters of ``foxglove_bridge`` (names as the ROS parameters)."""

    port: int = spec("-", "TCP port of the Foxglove WebSocket server (0: any free port, logged)", 0, 65535,
                     integer=True, default=8765)
    test_points_period_s: float = spec("s", "shortest interval between two test/points messages", 0.0, 60.0,
                                       default=0.2)
    max_test_points: int = spec("points", "most points a test/points message holds (beyond: thinned by 2)",
                                2, 1_000_000, integer=True, default=4000)
    client_backlog: int = spec("messages", "messages queued per client before its oldest are dropped (the SDK's "
                               "message_backlog_size; 10000 = 2.5 s of the per-sample channels)", 100, 10_000_000,
                               integer=True, default=10_000)
    address: str = "127.0.0.1"  # interface the server binds (default: this machine only)
    services: bool = True  # offer the station's ROS services to Foxglove clients
    legacy_subprotocol: bool = True  # also accept clients that offer only foxglove.websocket.v1

    def __post_init__(self) -> None:
        validate(self)
        if not isinstance(self.address, str) or not self.address.strip():
            raise ParameterError("address", self.address, "must be a host name or IP address (default 127.0.0.1)")


def _prefix(namespace: str) -> str:
    return namespace.rstrip("/") + "/"


def relative_name(name: str, namespace: str) -> str | None:
    """``name`` relative to ``namespace`` (``/rbt/estimate`` in ``/rbt``: ``estimate``); None outside it."""
    prefix = _prefix(namespace)
    return name[len(prefix):] if name.startswith(prefix) else None


def derived_topics(namespace: str) -> dict[str, str]:
    """The channels the bridge adds: absolute topic -> message type."""
    prefix = _prefix(namespace)
    out = {prefix + topic: msgtype for topic, msgtype in SAMPLE_TOPICS.values()}
    out[prefix + TEST_POINTS_TOPIC] = TEST_POINTS_TYPE
    return out


def served_topic(name: str, namespace: str) -> bool:
    """The bridge serves the ROS topics of its namespace (all topics in ``/``), not its own channels."""
    if name in EXCLUDED_TOPICS or name in derived_topics(namespace):
        return False
    return relative_name(name, namespace) is not None


def served_service(name: str, srvtype: str, namespace: str, own_node: str) -> bool:
    """Services of the namespace, except parameter/type-description services and the bridge's own."""
    if any(srvtype.startswith(p) for p in EXCLUDED_SERVICE_TYPE_PREFIXES):
        return False
    if name.startswith(own_node.rstrip("/") + "/"):
        return False
    return relative_name(name, namespace) is not None


def split_srv(text: str) -> tuple[str, str]:
    """The request and response halves of a ``.srv`` file (split at the line ``---``)."""
    lines = text.splitlines(keepends=True)
    for k, line in enumerate(lines):
        if line.strip() == "---":
            return "".join(lines[:k]), "".join(lines[k + 1:])
    raise ValueError("a .srv text needs a line '---' between request and response")


_FIELD = re.compile(r"^\s*([A-Za-z][\w/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+[A-Za-z]\w*(\s|$)")


def field_types(text: str, package: str) -> list[str]:
    """Message types (``pkg/msg/Type``) the fields of a ``.msg``-style text use, in order, each once."""
    out: dict[str, None] = {}
    for raw in text.splitlines():
        line = raw.split("#", 1)[0]
        if not line.strip():
            continue
        m = _FIELD.match(line)
        if m is None or "=" in line:
            continue  # not a field line, or a constant (``type NAME = value``)
        base = m.group(1)
        if base in _PRIMITIVES:
            continue
        pkg, _, name = base.rpartition("/")
        out[f"{pkg or package}/msg/{name}"] = None
    return list(out)


def _sections(definition: str, msgtype: str) -> list[tuple[str, str]]:
    """(``pkg/Type``, text) of every type in a full ``ros2msg`` definition of ``msgtype``."""
    parts = definition.split(SCHEMA_SEPARATOR + "\n")
    pkg, _, name = msgtype.split("/")
    out = [(f"{pkg}/{name}", parts[0])]
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        out.append((head.removeprefix("MSG: ").strip(), body))
    return out


def service_part_schemas(srv_text: str, srvtype: str,
                         msg_definition: Callable[[str], str]) -> tuple[str, str]:
    """(request, response) ``ros2msg`` schema texts of service type ``pkg/srv/Name``.

    ``msg_definition(pkg/msg/Type)`` gives the full definition of a message type with its
    dependencies (``rbt_bag.types.msg_definition``).
    """
    package = srvtype.split("/", 1)[0]
    out: list[str] = []
    for half in split_srv(srv_text):
        sections: dict[str, str] = {}
        for dep in field_types(half, package):
            for name, body in _sections(msg_definition(dep), dep):
                sections.setdefault(name, body)
        text = half if (not half or half.endswith("\n")) else half + "\n"
        out.append(text + "".join(f"{SCHEMA_SEPARATOR}\nMSG: {name}\n{body}" for name, body in sections.items()))
    return out[0], out[1]


_PROTOCOL_HEADER = re.compile(rb"^(sec-websocket-protocol[ \t]*:[ \t]*)([^\r\n]*)\r?$", re.IGNORECASE | re.MULTILINE)


def subprotocol_request(head: bytes) -> tuple[bytes, bool]:
    """An HTTP upgrade request with ``foxglove.websocket.v1`` offered in place of the SDK's name.

    Returns (the head to forward, whether it was rewritten). A client that offers an SDK
    subprotocol, or none of the two, is forwarded unchanged (the SDK answers or refuses it). The
    two names denote the same protocol; the handshake's accept key does not depend on it.
    """
    m = _PROTOCOL_HEADER.search(head)
    if m is None:
        return head, False
    offered = [p.strip() for p in m.group(2).decode("latin-1").split(",")]
    if any(p in SDK_SUBPROTOCOLS for p in offered) or LEGACY_SUBPROTOCOL not in offered:
        return head, False
    value = ", ".join(SDK_SUBPROTOCOLS[0] if p == LEGACY_SUBPROTOCOL else p for p in offered)
    return head[:m.start(2)] + value.encode("latin-1") + head[m.end(2):], True


def subprotocol_response(head: bytes, rewritten: bool) -> bytes:
    """The server's handshake response, naming the subprotocol the client asked for."""
    if not rewritten:
        return head
    m = _PROTOCOL_HEADER.search(head)
    if m is None or m.group(2).strip().decode("latin-1") != SDK_SUBPROTOCOLS[0]:
        return head
    return head[:m.start(2)] + LEGACY_SUBPROTOCOL.encode("latin-1") + head[m.end(2):]
