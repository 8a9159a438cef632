"""replay and the types of a bag's topics: installed message types and a service's event topic
(``pkg/srv/X_Event``) are published; a topic whose package is not installed here is skipped with a
warning naming topic and type, or, asked for with --topics, is a clear error (exit 1) - never a
traceback. In process, no graph: the replay has no subscriber to wait for."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rbt_bag.errors import BagError, UnknownTypeError  # noqa: E402
from rbt_bag.qos import qos_profile  # noqa: E402
from rbt_bag.testing import FORCE, make_force, serialize  # noqa: E402
from rbt_bag.writer import BagWriter  # noqa: E402
from rbt_estimator.ros import replay_node  # noqa: E402
from rbt_estimator.ros.replay_node import msg_class, publishable  # noqa: E402

MISSING = "vendor_pkg_not_installed/msg/Reading"
EVENT = "std_srvs/srv/SetBool_Event"  # std_srvs is a dependency of the workspace (driver services)
N = 20


def test_msg_class_resolves_messages_and_service_parts() -> None:
    from std_msgs.msg import String
    from std_srvs.srv import SetBool

    assert msg_class("std_msgs/msg/String") is String
    assert msg_class(EVENT) is SetBool.Event
    assert msg_class("std_srvs/srv/SetBool_Request") is SetBool.Request
    with pytest.raises(UnknownTypeError, match="package vendor_pkg_not_installed is not installed"):
        msg_class(MISSING)
    with pytest.raises(UnknownTypeError, match=r"std_msgs\.msg has no Strin"):
        msg_class("std_msgs/msg/Strin")
    with pytest.raises(UnknownTypeError, match="not a ROS 2 interface type"):
        msg_class("std_msgs/String")


def test_publishable_skips_or_refuses() -> None:
    topics = {"/f": FORCE, "/odd": MISSING, "/set_bool/_service_event": EVENT}
    classes, skipped = publishable(topics, list(topics), explicit=False)
    assert set(classes) == {"/f", "/set_bool/_service_event"}
    assert list(skipped) == ["/odd"] and MISSING in skipped["/odd"]
    with pytest.raises(BagError, match=f"cannot replay /odd \\({MISSING}"):
        publishable(topics, ["/f", "/odd"], explicit=True)
    with pytest.raises(BagError, match="no topic of the bag can be replayed: /odd"):
        publishable(topics, ["/odd"], explicit=False)


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    rng = random.Random(2)
    path = tmp_path / "b"
    q = [qos_profile("reliable", "volatile", "keep_last", 10)]
    with BagWriter(path) as w:
        w.add_topic("/rbt/sensors/load_cell", FORCE, q)
        w.add_topic("/vendor/reading", MISSING, q, msgdef="", schema_encoding="")  # rosbag2: no definition found
        w.add_topic("/set_bool/_service_event", EVENT, q, msgdef="bool data\n---\nbool success\nstring message\n")
        for i in range(N):
            t = 1_000_000_000 + i * 10_000_000
            w.write("/rbt/sensors/load_cell", serialize(make_force(i, rng), FORCE), t, t)
            w.write("/vendor/reading", b"\x00\x01\x00\x00\x01\x02\x03\x04", t + 1, t + 1)
            if i % 5 == 0:  # a service event as raw CDR (replay does not decode)
                w.write("/set_bool/_service_event", b"\x00\x01\x00\x00" + bytes(64), t + 2, t + 2)
    return path


def test_replay_skips_an_uninstalled_type_and_publishes_the_rest(bag: Path, capfd: pytest.CaptureFixture[str]) -> None:
    assert replay_node.main(["replay", str(bag), "--rate", "50", "--ack-timeout-s", "0.1"]) == 0
    out = capfd.readouterr()
    text = out.out + out.err
    assert "Traceback" not in text
    assert f"skipped topic /vendor/reading ({MISSING}" in text
    assert f"done: {N + N // 5} messages published" in text  # load cell + service events


def test_replay_of_an_uninstalled_type_asked_for_is_an_error(bag: Path, capfd: pytest.CaptureFixture[str]) -> None:
    assert replay_node.main(["replay", str(bag), "--topics", "/vendor/reading", "/rbt/sensors/load_cell"]) == 1
    out = capfd.readouterr()
    assert "Traceback" not in out.out + out.err
    assert f"cannot replay /vendor/reading ({MISSING}: package vendor_pkg_not_installed is not installed" in out.err
