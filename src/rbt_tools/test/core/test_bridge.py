"""What the Foxglove bridge serves (rbt_tools.core.bridge), ROS-free."""

from __future__ import annotations

import pytest
from rbt_bag.reader import build_typestore
from rbt_bag.types import msg_definition
from rbt_common.errors import ParameterError
from rbt_tools.core.bridge import (
    SCHEMA_SEPARATOR,
    BridgeConfig,
    derived_topics,
    field_types,
    relative_name,
    served_service,
    served_topic,
    service_part_schemas,
    split_srv,
    subprotocol_request,
    subprotocol_response,
)


def test_config_defaults_and_ranges() -> None:
    c = BridgeConfig()
    assert (c.port, c.address, c.services) == (8765, "127.0.0.1", True)  # localhost by default
    with pytest.raises(ParameterError, match=r"port = 65536: must be an integer in \[0, 65535\]"):
        BridgeConfig(port=65536)
    with pytest.raises(ParameterError, match="max_test_points = 1"):
        BridgeConfig(max_test_points=1)
    with pytest.raises(ParameterError, match=r"test_points_period_s = -0\.1"):
        BridgeConfig(test_points_period_s=-0.1)
    with pytest.raises(ParameterError, match="address"):
        BridgeConfig(address=" ")
    with pytest.raises(ParameterError, match="services"):
        BridgeConfig(services=1)  # type: ignore[arg-type]


def test_served_topics_are_the_namespace_s_without_the_bridge_s_own() -> None:
    assert served_topic("/rbt/sensors/load_cell", "/rbt")
    assert served_topic("/rbt/cell/state", "/rbt/")
    assert not served_topic("/rbtx/sensors/load_cell", "/rbt")  # a prefix is not a namespace
    assert not served_topic("/other/estimate", "/rbt")
    assert not served_topic("/rbt/samples/load_cell", "/rbt")  # its own channel, if someone replays it
    assert not served_topic("/rosout", "/") and served_topic("/clock", "/")
    assert relative_name("/rbt/left/estimate", "/rbt/left") == "estimate"
    assert relative_name("/rbt/estimate", "/rbt/left") is None
    assert set(derived_topics("/rbt/left")) == {
        "/rbt/left/samples/roller_speed", "/rbt/left/samples/idler_speed", "/rbt/left/samples/load_cell",
        "/rbt/left/samples/estimate", "/rbt/left/test/points"}


def test_served_services() -> None:
    me = "/rbt/foxglove_bridge"
    assert served_service("/rbt/driver/emergency_stop", "std_srvs/srv/Trigger", "/rbt", me)
    assert served_service("/rbt/driver/start_test", "rbt_msgs/srv/StartTest", "/rbt", me)
    assert not served_service("/rbt/driver/get_parameters", "rcl_interfaces/srv/GetParameters", "/rbt", me)
    assert not served_service("/rbt/driver/get_type_description",
                              "type_description_interfaces/srv/GetTypeDescription", "/rbt", me)
    assert not served_service("/rbt/foxglove_bridge/x", "std_srvs/srv/Trigger", "/rbt", me)
    assert not served_service("/lane2/driver/stop", "std_srvs/srv/Trigger", "/rbt", me)


def test_split_srv_and_field_types() -> None:
    req, resp = split_srv("# c\nstring a\n---\nbool ok  # x\n")
    assert (req, resp) == ("# c\nstring a\n", "bool ok  # x\n")
    with pytest.raises(ValueError, match="---"):
        split_srv("string a\n")
    text = ("uint8 MODE_A = 0\nstring<=8 name\nfloat64[3] v\nInertiaCalibration cal  # same package\n"
            "builtin_interfaces/Time[] stamps\nstd_msgs/Header h\nbuiltin_interfaces/Time t2\n# Header x\n")
    assert field_types(text, "rbt_msgs") == ["rbt_msgs/msg/InertiaCalibration", "builtin_interfaces/msg/Time",
                                             "std_msgs/msg/Header"]


def test_service_schemas_carry_every_nested_definition_once() -> None:
    # Calibrate's response nests InertiaCalibration, which nests builtin_interfaces/Time
    srv = "float64 duration\n---\nbool success\nstring message\nrbt_msgs/InertiaCalibration calibration\n"
    req, resp = service_part_schemas(srv, "rbt_msgs/srv/Calibrate", msg_definition)
    assert req == "float64 duration\n"
    heads = [line for line in resp.splitlines() if line.startswith("MSG: ")]
    assert heads == ["MSG: rbt_msgs/InertiaCalibration", "MSG: builtin_interfaces/Time"]
    assert resp.count(SCHEMA_SEPARATOR) == 2
    # an independent parser (rosbags, as the bag reader uses it) builds the type from the text alone
    # (rosbags names every type pkg/msg/Name)
    store, problem = build_typestore("rbt_msgs/msg/Calibrate_Response", "ros2msg", resp)
    assert problem == "" and store is not None
    fields = dict(store.fielddefs["rbt_msgs/msg/Calibrate_Response"][1])
    assert set(fields) == {"success", "message", "calibration"}
    # an empty request (std_srvs/Trigger) stays empty
    assert service_part_schemas("---\nbool success\nstring message\n", "std_srvs/srv/Trigger",
                                msg_definition)[0] == ""


def _upgrade(protocols: str | None) -> bytes:
    lines = ["GET / HTTP/1.1", "Host: 127.0.0.1:8765", "Upgrade: websocket", "Connection: Upgrade",
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13"]
    if protocols is not None:
        lines.insert(4, f"Sec-WebSocket-Protocol: {protocols}")
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def test_the_older_subprotocol_name_is_admitted() -> None:
    head, rewritten = subprotocol_request(_upgrade("foxglove.websocket.v1"))
    assert rewritten and b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n" in head
    assert head.replace(b"foxglove.sdk.v1", b"foxglove.websocket.v1") == _upgrade("foxglove.websocket.v1")
    # the server's answer names the protocol the client asked for; the accept key is untouched
    answer = (b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
              b"Sec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n\r\n")
    assert subprotocol_response(answer, True) == answer.replace(b": foxglove.sdk.v1", b": foxglove.websocket.v1")
    assert subprotocol_response(answer, False) == answer


@pytest.mark.parametrize("offered", ["foxglove.sdk.v1", "foxglove.websocket.v1, foxglove.sdk.v1", "other.v1", None])
def test_other_handshakes_pass_unchanged(offered: str | None) -> None:
    # an SDK name offered (the SDK picks it), an unknown one or none (the SDK refuses): not touched
    assert subprotocol_request(_upgrade(offered)) == (_upgrade(offered), False)
