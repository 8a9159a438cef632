"""foxglove_bridge's start-up: invalid parameters exit 2, a port it cannot bind exits 1 (processes, like ros2 run)."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

pytestmark = pytest.mark.graph


def _run(node_logs: Path, name: str, parameters: dict[str, object]) -> tuple[int | None, str]:
    from rbt_tools.testing import start_node

    proc = start_node("rbt_tools", "foxglove_bridge", log_dir=node_logs, namespace="/rbt", parameters=parameters,
                      name=name)
    try:
        rc = proc.wait(60.0)
    finally:
        proc.stop()
    return rc, proc.log()


@pytest.mark.parametrize(("params", "says"), [
    ({"port": 70000}, "port"),  # outside the descriptor's range 0..65535
    ({"address": " "}, "address"),  # BridgeConfig: a host name or address is needed
    ({"max_test_points": 1}, "max_test_points"),
])
def test_invalid_parameters_exit_2(workspace_built: Path, node_logs: Path, params: dict[str, object],
                                   says: str) -> None:
    rc, log = _run(node_logs, f"bad_{says}", params)
    assert rc == 2, log[-2000:]
    assert "invalid parameters" in log and says in log


def test_a_port_in_use_exits_1(workspace_built: Path, node_logs: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        rc, log = _run(node_logs, "busy", {"port": port})
    assert rc == 1, log[-2000:]
    assert "Address already in use" in log
